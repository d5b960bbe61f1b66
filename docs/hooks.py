"""MkDocs hooks of the quadgen site: the reference pages are generated here, from the code.

``mkdocs.yml`` names this file under ``hooks:``.  A page holds a marker line such as
``<!-- quadgen:cli -->``; :func:`on_page_markdown` replaces it with the Markdown that the
function of :data:`GENERATORS` returns, so the page cannot drift from the code:

- ``cli``: the argparse parser of ``quadgen`` (``quadgen.sims.cli.build_parser``), every
  subcommand and sub-subcommand;
- ``parameters``: the parameter-file schema (``quadgen.model.parameters``: NUMERIC_PARAMETERS,
  the option dataclasses and OPTION_CHOICES) with the default preset's values;
- ``c-api``: the documented declarations of the committed header ``generated/quadrotor.h``
  (the default preset, which a test keeps equal to the template's rendering byte for byte),
  and those that only the quaternion form declares, from the header that
  ``generate_c`` renders for the ``aero`` preset;
- ``equations``: the derived equations, as ``quadgen show`` prints them.

The functions are plain and importable (tests/test_docs_reference.py calls them).  The hook
also gives the site the committed figures (``sims/figures/*.png``), which the pages link as
``../sims/figures/NAME.png`` (a path that works on GitHub too), and lets mkdocstrings find the
``quadgen`` namespace package, whose subpackages live in ``model/``, ``codegen/`` and ``sims/``.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import os
import posixpath
import re
import shutil
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
FIGURES = ROOT / "sims" / "figures"
FIGURES_URI = "assets/figures"
HEADER = ROOT / "generated" / "quadrotor.h"
# The folder that mkdocs.yml gives mkdocstrings as its search path: quadgen/ with the three
# subpackages linked in (build/ is ignored by git).
API_PATH = ROOT / "build" / "api-src"
SUBPACKAGES = ("model", "codegen", "sims")

MARKER = re.compile(r"^<!-- quadgen:([a-z-]+) -->$", re.M)


def _cell(text: str) -> str:
    """Text for a Markdown table cell."""
    return " ".join(str(text).split()).replace("|", "\\|")


def _code(text: str) -> str:
    return f"`{text}`" if text else ""


# --- CLI ---------------------------------------------------------------------------------------
def _subparsers(parser: argparse.ArgumentParser):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            helps = {a.dest: a.help for a in action._choices_actions}
            for name, sub in action.choices.items():
                yield name, helps.get(name, ""), sub


def _option_rows(parser: argparse.ArgumentParser) -> list[str]:
    formatter = parser._get_formatter()
    rows = []
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction) or action.help == argparse.SUPPRESS:
            continue
        flags = ", ".join(action.option_strings) or action.dest
        if action.choices is not None:
            argument = " \\| ".join(str(c) for c in action.choices)
        elif action.nargs == 0:
            argument = ""
        else:
            metavar = action.metavar or action.dest.upper()
            argument = " ".join(metavar) if isinstance(metavar, tuple) else str(metavar)
            if isinstance(action.nargs, int) and action.nargs > 1 and not isinstance(metavar, tuple):
                argument = " ".join([argument] * action.nargs)
        help_text = formatter._expand_help(action) if action.help else ""
        rows.append(f"| {_code(flags)} | {_code(argument) if argument else ''} | {_cell(help_text)} |")
    return rows


def cli_markdown(parser: argparse.ArgumentParser | None = None) -> str:
    """The reference of every ``quadgen`` command: usage, help and options, from the parser."""
    if parser is None:
        from quadgen.sims.cli import build_parser

        parser = build_parser()
    out: list[str] = []

    def walk(p: argparse.ArgumentParser, help_text: str, depth: int) -> None:
        out.append(f"{'#' * min(depth, 4)} `{p.prog}`")
        out.append("")
        if help_text:
            text = re.sub(r"``([^`]+)``", r"`\1`", help_text)
            out.append(text[0].upper() + text[1:] + ("" if text.endswith(".") else "."))
            out.append("")
        out.append("```text")
        out.append(p.format_usage().strip())
        out.append("```")
        out.append("")
        rows = _option_rows(p)
        if rows:
            out.extend(["| option | argument | meaning |", "| --- | --- | --- |", *rows, ""])
        children = list(_subparsers(p))
        if children:
            out.append("Subcommands: " + ", ".join(f"`{name}`" for name, _, _ in children) + ".")
            out.append("")
        for _, child_help, child in children:
            walk(child, child_help or "", depth + 1)

    walk(parser, parser.description or "", 2)
    return "\n".join(out).rstrip() + "\n"


# --- parameter files ---------------------------------------------------------------------------
def parameters_markdown() -> str:
    """The parameter-file schema: every key with its SI unit, meaning, source, rule, default and
    the values of the two shipped presets (SI); then the options with their choices and defaults."""
    from quadgen.model import parameters as P

    presets = {name: P.load_parameters(name) for name in ("paper", "aero")}
    out: list[str] = []
    sections: dict[str, list] = {}
    for spec in P.NUMERIC_PARAMETERS:
        sections.setdefault(spec.section, []).append(spec)
    for section, specs in sections.items():
        out += [
            f"### `[{section}]`",
            "",
            "| key | SI unit | meaning | source | rule | when absent | `paper` preset | `aero` preset |",
            "| --- | --- | --- | --- | --- | --- | --- | --- |",
        ]
        for spec in specs:
            rule = "any finite" if spec.signed else "> 0" if spec.positive else ">= 0"
            if spec.default_formula:
                absent = f"computed: {_code(spec.default_formula)}"
            elif spec.default is None:
                absent = "required"
            else:
                absent = f"{spec.default:g}"
            unit = _code(spec.unit) if spec.unit else "[-]"
            out.append(
                f"| `{spec.key}` | {unit} | {_cell(spec.description)} | {_cell(spec.source)} | {rule} | "
                f"{absent} | {presets['paper'][spec.key]:.6g} | {presets['aero'][spec.key]:.6g} |"
            )
        if section == "aero":
            keys = ", ".join(f"`{k}`" for k in P.WIND_KEYS)
            out += [
                "",
                f"`{P.WIND} = [wx, wy, wz]` is the file's form of the wind: an array of three velocities "
                f"[m/s], read into {keys}. A file gives either `{P.WIND}` or those keys, not both.",
            ]
        out.append("")
    out += ["### Options (`[model]`, `[codegen]`)", "", "| key | choices | default |", "| --- | --- | --- |"]
    for section, cls in (("model", P.ModelOptions), ("codegen", P.CodegenOptions)):
        for f in dataclasses.fields(cls):
            key = f"{section}.{f.name}"
            choices = P.OPTION_CHOICES.get(key)
            shown = (
                " \\| ".join(_code(P.toml_literal(c)) for c in choices)
                if choices
                else {
                    "codegen.prefix": "a C identifier that is not a C keyword",
                    "codegen.substeps": "an integer >= 1",
                }.get(key, "")
            )
            out.append(f"| `{key}` | {shown} | `{P.toml_literal(f.default)}` |")
    return "\n".join(out).rstrip() + "\n"


# --- C API -------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Declaration:
    """One documented block of a header: its comment and the code that follows it."""

    comment: str
    code: str

    @property
    def functions(self) -> tuple[str, ...]:
        return tuple(re.findall(r"^\s*int\s+(\w+)\s*\(", self.code, re.M))

    @property
    def summary(self) -> str:
        if not self.comment:
            return ""
        text = re.sub(r"^/\*+\s*|\s*\*/$", "", self.comment.splitlines()[0]).strip()
        return text.split(": ", 1)[1] if re.match(r"^\w+: ", text) else text


def header_declarations(text: str) -> list[Declaration]:
    """The header's paragraphs (separated by blank lines), each split into its leading comment
    (empty where there is none) and its code (empty for a comment that stands alone).  The file's banner and the
    include guard and ``extern "C"`` lines are left out."""
    blocks: list[Declaration] = []
    for paragraph in re.split(r"\n\s*\n", text)[1:]:
        lines = paragraph.strip("\n").splitlines()
        comment: list[str] = []
        if lines and lines[0].lstrip().startswith("/*"):
            end = next(i for i, line in enumerate(lines) if "*/" in line)
            comment, lines = lines[: end + 1], lines[end + 1 :]
        code = [line for line in lines if not re.match(r"#(ifn?def|endif|define \w+_H$)|extern \"C\"|}$", line.strip())]
        if code or comment:
            blocks.append(Declaration("\n".join(comment), "\n".join(code)))
    return blocks


def _render_block(block: Declaration) -> list[str]:
    return ["```c", *(part for part in (block.comment, block.code) if part), "```", ""]


def quaternion_header() -> str:
    """The header that ``quadgen build --params aero`` writes (the quaternion form), rendered
    by codegen's own ``generate_c`` without compiling anything."""
    from quadgen.codegen.c_code import generate_c
    from quadgen.codegen.functions import build_functions
    from quadgen.codegen.linearize import linearize
    from quadgen.codegen.trim import solve_hover
    from quadgen.model import build_model, load_parameters

    functions = build_functions(build_model(load_parameters("aero")))
    trim = solve_hover(functions)
    return generate_c(functions, trim, linearize(functions, trim)).header


def c_api_markdown(header: str | None = None, quaternion: str | None = None) -> str:
    """The C API: every documented function of ``generated/quadrotor.h`` with its comment, the
    types, constants and layouts, and the functions only the quaternion form's header has."""
    header = HEADER.read_text() if header is None else header
    blocks = header_declarations(header)
    functions = [b for b in blocks if b.functions]
    others = [b for b in blocks if not b.functions]
    out = ["### Functions", "", "| function | what it does |", "| --- | --- |"]
    for block in functions:
        names = ", ".join(f"`{n}`" for n in block.functions)
        out.append(f"| {names} | {_cell(block.summary)} |")
    out.append("")
    for block in functions:
        out += [f"#### {', '.join(block.functions)}", "", *_render_block(block)]
    out += ["### Types, constants and layouts", ""]
    for block in others:
        out += _render_block(block)
    quaternion = quaternion_header() if quaternion is None else quaternion
    known = {n for b in functions for n in b.functions}
    extra = [b for b in header_declarations(quaternion) if b.functions and not set(b.functions) <= known]
    if extra:
        out += [
            "### Only in the quaternion form",
            "",
            'Declared by the header of `rotation = "quaternion"` (here the one of the `aero` preset, 13 states):',
            "",
        ]
        for block in extra:
            out += [f"#### {', '.join(block.functions)}", "", *_render_block(block)]
    return "\n".join(out).rstrip() + "\n"


# --- equations ---------------------------------------------------------------------------------
def equations_markdown() -> str:
    """The derived equations of the default preset and of its quaternion form, as ``quadgen show``
    prints them (``quadgen.model.display.equations_text``)."""
    from quadgen.model import build_model, load_parameters
    from quadgen.model.display import equations_text

    params = load_parameters()
    out = []
    for title, p in (
        ("Default preset (`paper` form, speed inputs, '+' frame)", params),
        ("The same vehicle in the `exact` form", params.replace(rotation="exact")),
        ("The same vehicle in the `quaternion` form", params.replace(rotation="quaternion")),
    ):
        out += [f"### {title}", "", "```text", equations_text(build_model(p)), "```", ""]
    return "\n".join(out).rstrip() + "\n"


GENERATORS = {
    "cli": cli_markdown,
    "parameters": parameters_markdown,
    "c-api": c_api_markdown,
    "equations": equations_markdown,
}


def expand_markers(markdown: str) -> str:
    """The page with each ``<!-- quadgen:NAME -->`` line replaced by its generated Markdown."""

    def replace(match: re.Match) -> str:
        name = match.group(1)
        if name not in GENERATORS:
            raise KeyError(f"unknown marker <!-- quadgen:{name} -->; known: {', '.join(GENERATORS)}")
        return GENERATORS[name]()

    return MARKER.sub(replace, markdown)


# --- figures and links outside docs/ -----------------------------------------------------------
FIGURE_LINK = re.compile(r"(\]\()((?:\.\./)+)sims/figures/([^)\s]+\.png)")


def rewrite_figure_links(markdown: str, page_uri: str) -> str:
    """``../sims/figures/NAME.png`` (relative to the page's file in docs/, as GitHub reads it)
    becomes the site's copy under assets/figures/, relative to the page."""
    page_dir = posixpath.dirname(page_uri)

    def replace(match: re.Match) -> str:
        ups, name = match.group(2), match.group(3)
        if posixpath.normpath(posixpath.join("docs", page_dir, ups, "sims")) != "sims":
            return match.group(0)  # not the repository's sims/ folder: leave it for MkDocs to report
        return match.group(1) + posixpath.relpath(f"{FIGURES_URI}/{name}", page_dir or ".")

    return FIGURE_LINK.sub(replace, markdown)


def link_api_sources() -> Path:
    """API_PATH/quadgen/{model,codegen,sims}: links (or copies, where links are not possible) of
    the repository's folders, so that mkdocstrings finds ``quadgen.model`` and the others."""
    package = API_PATH / "quadgen"
    if package.exists():
        shutil.rmtree(package)
    package.mkdir(parents=True)
    for name in SUBPACKAGES:
        try:
            os.symlink(ROOT / name, package / name, target_is_directory=True)
        except OSError:
            shutil.copytree(ROOT / name, package / name, ignore=shutil.ignore_patterns("__pycache__"))
    return API_PATH


# --- MkDocs events -----------------------------------------------------------------------------
# The docstrings give units in brackets (``t_end [s]``, STYLE of the project), which Markdown may
# read as a reference link ``[0, t_end] [s]``; autorefs then reports a cross-reference to ``s``.
# Those (and only those: a bracketed SI unit) are not links, so they are not warnings.
UNIT_REFERENCE = re.compile(r"Could not find cross-reference target '(s|m|kg|rad|rad/s|m/s|N|N m|V|A|Hz|-)'$")


class _UnitBrackets(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        return not UNIT_REFERENCE.search(record.getMessage())


def on_config(config, **kwargs):
    link_api_sources()
    logging.getLogger("mkdocs.plugins.mkdocs_autorefs._internal.plugin").addFilter(_UnitBrackets())
    return config


def on_files(files, config, **kwargs):
    from mkdocs.structure.files import File

    for png in sorted(FIGURES.glob("*.png")):
        files.append(File.generated(config, f"{FIGURES_URI}/{png.name}", abs_src_path=str(png)))
    return files


def on_page_markdown(markdown, page, config, files, **kwargs):
    return rewrite_figure_links(expand_markers(markdown), page.file.src_uri)
