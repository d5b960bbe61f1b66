"""The generated reference pages (docs/hooks.py) cover what the code defines, the site builds
strictly, and every section of the docs that the code cites exists."""

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from helpers import docs_hooks

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"


hooks = docs_hooks()


# --- CLI ---------------------------------------------------------------------------------------
def _all_parsers(parser):
    yield parser
    for _, _, child in hooks._subparsers(parser):
        yield from _all_parsers(child)


def test_cli_page_has_every_command_and_every_flag_of_its_help():
    """Each (sub)command's section lists the flags its own --help prints (read from the help
    text, not from the parser's internals)."""
    from quadgen.sims.cli import build_parser

    page = hooks.cli_markdown()
    sections = dict(re.findall(r"^#+ `(quadgen[^`]*)`\n(.*?)(?=^#+ `quadgen|\Z)", page, re.S | re.M))
    progs = [p.prog for p in _all_parsers(build_parser())]
    assert {"quadgen simulate montecarlo", "quadgen simulate all", "quadgen export fmu", "quadgen build"} <= set(progs)
    assert sorted(sections) == sorted(progs)
    for p in _all_parsers(build_parser()):
        options = p.format_help().split("\noptions:\n", 1)[1]
        flags = set(re.findall(r"^ {2}(?:-\w[^,\n]*, )?(--[a-z][a-z0-9-]*)", options, re.M))
        assert flags, p.prog
        missing = [f for f in flags if f"`{f}" not in sections[p.prog] and f", {f}" not in sections[p.prog]]
        assert not missing, f"{p.prog}: {missing} not on the CLI page"


# --- parameters --------------------------------------------------------------------------------
def test_parameter_page_has_every_key_with_its_unit_and_every_option():
    from quadgen.model.parameters import FILE_KEYS, NUMERIC_PARAMETERS, OPTION_CHOICES

    page = hooks.parameters_markdown()
    for spec in NUMERIC_PARAMETERS:
        section = page.split(f"### `[{spec.section}]`", 1)[1].split("\n### ", 1)[0]
        row = re.search(rf"^\| `{re.escape(spec.key)}` \|(.*)$", section, re.M)
        assert row, f"{spec.section}.{spec.key} not in its table"
        assert (f"`{spec.unit}`" if spec.unit else "[-]") in row.group(1), row.group(0)
    options = page.split("### Options", 1)[1]
    for key in FILE_KEYS:
        section, name = key.split(".")
        if section in ("model", "codegen"):
            assert f"`{key}`" in options, key
    for key, choices in OPTION_CHOICES.items():
        line = next(line for line in options.splitlines() if line.startswith(f"| `{key}`"))
        assert all(str(c).lower() in line for c in choices), line
    assert "`wind = [wx, wy, wz]`" in page


# --- C API -------------------------------------------------------------------------------------
def test_c_api_page_documents_every_function_of_the_header():
    """Every function of the plant's header and of the host batches' header has its section."""
    header = (ROOT / "generated" / "quadrotor.h").read_text()
    batch = (ROOT / "generated" / "quadrotor_batch.h").read_text()
    declared = re.findall(r"^int (\w+)\(", header, re.M)
    batches = re.findall(r"^int (\w+)\(", batch, re.M)
    assert len(declared) >= 11 and batches == ["quadrotor_simulate_batch", "quadrotor_simulate_feedback"]
    page = hooks.c_api_markdown(header, quaternion=header, batch=batch)
    for name in declared + batches:
        assert re.search(rf"^#### .*\b{name}\b", page, re.M), f"{name} has no section"
    assert page.index("### Batches for hosts: `quadrotor_batch.h`") < page.index("#### quadrotor_simulate_batch")
    assert "#define QUADROTOR_BATCH_DONE (-1)" in page
    # the header's own documentation is carried over, not retyped
    assert "x_next may be the same array as x." in page
    assert "typedef struct {" in page and "#define QUADROTOR_STATE_Z" in page


def test_c_api_page_adds_what_only_the_quaternion_header_declares():
    header = (ROOT / "generated" / "quadrotor.h").read_text()
    extra = header.replace(
        "#ifdef __cplusplus\n}",
        "/* euler: the ZYX angles.  Returns QUADROTOR_OK. */\n"
        "int quadrotor_euler(const quadrotor_real x[QUADROTOR_NX], quadrotor_real eta[3]);\n\n"
        "#ifdef __cplusplus\n}",
        1,
    )
    page = hooks.c_api_markdown(header, quaternion=extra)
    assert "### Only in the quaternion form" in page and "#### quadrotor_euler" in page
    assert "### Only in the quaternion form" not in hooks.c_api_markdown(header, quaternion=header)


@pytest.mark.slow
def test_quaternion_header_declares_euler():
    """The aero preset's header (rendered by codegen, about 3 s) has P_euler, the function the
    C API page lists as the quaternion form's own."""
    assert "int quadrotor_euler(" in hooks.quaternion_header()


def test_markers_are_expanded_and_unknown_ones_refused():
    empty = "<!-- quadgen:parameters begin -->\n<!-- quadgen:parameters end -->"
    page = hooks.expand_markers(f"# Parameters\n\n{empty}\n\nafter\n")
    assert "### `[body]`" in page and page.endswith("<!-- quadgen:parameters end -->\n\nafter\n")
    assert hooks.expand_markers(page) == page  # a current block stays as it is
    assert hooks.without_generated_blocks(page).count("### `[body]`") == 0
    with pytest.raises(KeyError, match="unknown marker"):
        hooks.expand_markers("<!-- quadgen:nothing begin -->\n<!-- quadgen:nothing end -->\n")


def test_generated_blocks_are_committed_and_current():
    """The generated blocks are in the pages as committed (so that they read in full on GitHub),
    and equal what the code gives now."""
    pages = {str(p.relative_to(DOCS)) for p in hooks.generated_pages()}
    assert {"reference/cli.md", "reference/parameters.md", "reference/c-api.md", "explanation/equations.md"} <= pages
    for page in hooks.generated_pages():
        text = page.read_text(encoding="utf-8")
        assert hooks.expand_markers(text) == text, (
            f"docs/{page.relative_to(DOCS)} is stale: run `python docs/hooks.py` and commit the page"
        )


def test_figure_links_point_to_the_site_copy():
    md = "![a](../../sims/figures/tilt.png) ![b](../sims/figures/x.png)"
    assert hooks.rewrite_figure_links(md, "explanation/studies.md") == (
        "![a](../assets/figures/tilt.png) ![b](../sims/figures/x.png)"
    )  # the second is not the repository's sims/


# --- the site builds ---------------------------------------------------------------------------
@pytest.mark.slow
def test_site_builds_strictly_with_generated_pages(tmp_path):
    mkdocs = shutil.which("mkdocs", path=str(Path(sys.executable).parent)) or shutil.which("mkdocs")
    assert mkdocs, "the docs site needs mkdocs: pip install mkdocs-material 'mkdocstrings[python]'"
    site = tmp_path / "site"
    result = subprocess.run(
        [mkdocs, "build", "--strict", "--site-dir", str(site)], cwd=ROOT, capture_output=True, text=True, timeout=600
    )
    assert result.returncode == 0, result.stderr[-4000:]
    python_api = (site / "reference" / "python-api" / "index.html").read_text()
    for name in ("load_parameters", "build_functions", "solve_hover", "CModel", "simulate_batch"):
        assert 'id="quadgen.' in python_api and name in python_api, name
    assert python_api.count('class="doc doc-heading"') >= 20, "mkdocstrings rendered (almost) nothing"
    cli = (site / "reference" / "cli" / "index.html").read_text()
    assert "quadgen simulate montecarlo" in cli and "--scheduler" in cli
    assert "quadrotor_step_p" in (site / "reference" / "c-api" / "index.html").read_text()
    assert (site / "assets" / "figures" / "tilt.png").is_file()
    assert not (site / "hooks.py").exists()


# --- citations of the docs in code -------------------------------------------------------------
CITED_FOLDERS = ("model", "codegen", "sims", "tests")
# docs/NAME.md, optionally "," or ":", then one or more quoted section titles ("A", "B"), or an
# unquoted capitalised title closed by ")": (docs/conventions.md, Aerodynamic effects).
CITATION = re.compile(r'docs/(?P<file>[\w/-]+\.md)(?P<rest>[,:]?\s*(?:"[^"]+"(?:\s*,\s*"[^"]+")*|[A-Z][\w -]*\)))?')


def _flatten(text: str) -> str:
    """Source text with comment and docstring line breaks joined: '# ', '* ' and '//' at the
    start of a continuation line go, so that a title split over two lines reads as one."""
    return re.sub(r"\s*\n\s*(?:#+|\*|//)?\s*", " ", text)


def citations(text: str) -> list[tuple[str, str | None]]:
    found = []
    for m in CITATION.finditer(_flatten(text)):
        rest = m["rest"] or ""
        titles = re.findall(r'"([^"]+)"', rest) or ([rest.strip(" ,:)")] if rest.strip(" ,:") else [])
        found += [(m["file"], t) for t in titles] or [(m["file"], None)]
    return found


def headings(path: Path) -> list[str]:
    text = re.sub(r"^```.*?^```", "", path.read_text(encoding="utf-8"), flags=re.S | re.M)
    return [h.strip() for h in re.findall(r"^#{1,6} (.+)$", text, re.M)]


def section_exists(title: str, titles: list[str]) -> bool:
    """A cited title names a heading exactly, or without the heading's parenthesised tail
    ("Aerodynamic effects" for "Aerodynamic effects (`[aero]`)")."""
    return any(h == title or h.startswith(title + " (") for h in titles)


def code_citations() -> list[tuple[str, str, str | None]]:
    out = []
    for folder in CITED_FOLDERS:
        for path in sorted((ROOT / folder).rglob("*")):
            # the tests of the docs themselves hold sample citations, not citations
            if path.suffix in (".py", ".j2", ".toml", ".c", ".h") and not path.name.startswith("test_docs"):
                for file, title in citations(path.read_text(encoding="utf-8", errors="replace")):
                    out.append((str(path.relative_to(ROOT)), file, title))
    return out


def test_citation_finder_reads_the_forms_in_use():
    text = (
        'x (docs/conventions.md "Quaternion\n    attitude") and docs/conventions.md, "A", "B"\n'
        '# (docs/conventions.md "Rotor angular\n# momentum") (docs/conventions.md, Aerodynamic effects)\n'
        'see docs/conventions.md; and docs/other.md: "C"'
    )
    assert citations(text) == [
        ("conventions.md", "Quaternion attitude"),
        ("conventions.md", "A"),
        ("conventions.md", "B"),
        ("conventions.md", "Rotor angular momentum"),
        ("conventions.md", "Aerodynamic effects"),
        ("conventions.md", None),
        ("other.md", "C"),
    ]
    titles = ["Aerodynamic effects (`[aero]`)", "State vector"]
    assert section_exists("Aerodynamic effects", titles) and section_exists("State vector", titles)
    assert not section_exists("State", titles) and not section_exists("State and inputs", titles)


def test_code_cites_the_docs():
    found = code_citations()
    assert len([c for c in found if c[2]]) >= 30, "fewer cited sections than the code has: the finder is broken"


def test_every_cited_section_of_the_docs_exists():
    missing = []
    for where, file, title in code_citations():
        path = DOCS / file
        if not path.is_file():
            missing.append(f"{where}: docs/{file} (no such file)")
        elif title is not None and not section_exists(title, headings(path)):
            missing.append(f'{where}: docs/{file} "{title}"')
    assert not missing, "citations of sections that do not exist:\n" + "\n".join(sorted(set(missing)))
