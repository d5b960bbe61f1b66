"""Every code block of the documentation site (docs/**/*.md) runs, or is checked, or is exempt by its
language tag for a stated reason.

- ``sh`` blocks run with bash (``set -euo pipefail``) and ``python`` blocks with this interpreter,
  in the order of their page, in one fresh folder per page that holds a copy of docs/examples/.
  A block after the line ``<!-- docs-test: run in the repository -->`` runs in the repository.
  ``quadgen`` and ``python`` are this environment's.
- A ``text`` block right after a ``sh`` or ``python`` block is that block's output: each of its
  lines must appear in what the block printed.
- ``toml`` blocks are parameter-file fragments: laid over the default preset, they must load.
- ``c`` blocks are snippet includes of docs/examples/*.c, which test_embedding_example_* compiles
  with -Werror and runs.
"""

import re
import shutil
import subprocess
import sys
import tomllib
import warnings
from pathlib import Path

import pytest

from helpers import docs_hooks, tool_environment, z16_of_the_paper
from quadgen.codegen.c_runtime import WARNING_FLAGS

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
EXAMPLES = DOCS / "examples"

RUN = ("sh", "python")
CHECKED = ("toml", "c")
# Tags a test does not run, and why.
EXEMPT = {
    "text": "program output (compared with the block before it, where that is a sh or python block), "
    "diagrams and equations: not code",
    "matlab": "MATLAB code: there is no MATLAB on the build machine",
    "rl-python": "trains PPO with stable-baselines3 and torch (the rl extra, which the tests do not install): "
    "minutes of training; the page states its measured result",
    "sh-install": "creates a virtual environment and installs quadgen from the network; the README's "
    "quick start, which .ci/run runs, is the same command",
}
IN_REPOSITORY = "<!-- docs-test: run in the repository -->"

FENCE = re.compile(r"^(?P<indent> *)```(?P<lang>[^\s`]*)[^\n]*\n(?P<body>.*?)^(?P=indent)```[ \t]*$", re.M | re.S)
SNIPPET = re.compile(r'^--8<-- "([^"]+)"$')


def pages() -> list[Path]:
    return sorted(DOCS.rglob("*.md"))


def blocks(path: Path) -> list[dict]:
    """The fenced blocks of a page in order: language, body, whether the run-in-repository line
    precedes it, and the text between it and the previous block.  The blocks generated from the
    code (docs/hooks.py) are not the page's own: tests/test_docs_reference.py checks them."""
    text = docs_hooks().without_generated_blocks(path.read_text(encoding="utf-8"))
    out, end = [], 0
    for m in FENCE.finditer(text):
        before = text[end : m.start()]
        body = "\n".join(line[len(m["indent"]) :] for line in m["body"].splitlines())
        out.append(
            dict(
                lang=m["lang"],
                body=body,
                before=before,
                in_repo=before.strip().endswith(IN_REPOSITORY),
                line=text.count("\n", 0, m.start()) + 1,
            )
        )
        end = m.end()
    return out


def page_id(path: Path) -> str:
    return str(path.relative_to(DOCS))


def runnable_pages() -> list:
    """The pages with blocks to run, each its own xdist group: they share nothing but the run's
    compile cache, and together (minutes) they would hold one worker while the other idles."""
    return [
        pytest.param(p, id=page_id(p), marks=(pytest.mark.slow, pytest.mark.xdist_group(f"docs-{page_id(p)}")))
        for p in pages()
        if any(b["lang"] in RUN for b in blocks(p))
    ]


# --- the rules themselves ------------------------------------------------------------------------
def test_block_finder_sees_fences_indented_and_tagged(tmp_path):
    sample = "a\n```sh\nquadgen trim\n```\n- item\n\n  ```text\n  out\n  ```\n<!-- docs-test: run in the repository -->\n```python\nx = 1\n```\n"
    path = tmp_path / "docs-test-sample.md"
    path.write_text(sample)
    found = blocks(path)
    assert [(b["lang"], b["body"], b["in_repo"]) for b in found] == [
        ("sh", "quadgen trim", False),
        ("text", "out", False),
        ("python", "x = 1", True),
    ]


@pytest.mark.parametrize("path", pages(), ids=page_id)
def test_every_block_has_a_known_language(path):
    unknown = [(b["line"], b["lang"] or "(none)") for b in blocks(path) if b["lang"] not in (*RUN, *CHECKED, *EXEMPT)]
    assert not unknown, (
        f"{page_id(path)}: blocks whose language is neither run ({RUN}), checked ({CHECKED}) nor "
        f"exempt ({sorted(EXEMPT)}): {unknown}"
    )


def test_the_site_has_blocks_of_each_kind():
    langs = {b["lang"] for p in pages() for b in blocks(p)}
    assert {"sh", "python", "toml", "c", "text", "matlab"} <= langs


@pytest.mark.parametrize("path", [p for p in pages() if any(b["lang"] == "toml" for b in blocks(p))], ids=page_id)
def test_toml_blocks_are_parameter_files_that_load(path):
    """Laid over the default preset, each fragment loads; the one warning a fragment may give is the
    effectiveness rank of a partial rotor set (an example of one [[rotor]] table: fewer than four)."""
    from quadgen.model.errors import QuadgenWarning
    from quadgen.model.parameters import parse_parameters, preset_path

    for block in (b for b in blocks(path) if b["lang"] == "toml"):
        table = tomllib.loads(preset_path().read_text())
        for section, values in tomllib.loads(block["body"]).items():
            if isinstance(values, list):  # [[rotor]] tables replace the preset's frame and l
                table[section] = values
                del table["model"]["frame"], table["body"]["l"]
                table["model"]["rotation"] = "exact"
            else:
                table.setdefault(section, {}).update(values)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            parse_parameters(table, f"{page_id(path)}:{block['line']}")
        partial = 0 < len(table.get("rotor", [])) < 4
        for warning in caught:
            assert issubclass(warning.category, QuadgenWarning) and partial, str(warning.message)
            assert "effectiveness rank" in str(warning.message), str(warning.message)


def test_c_blocks_include_the_compiled_examples():
    includes = []
    for path in pages():
        for block in (b for b in blocks(path) if b["lang"] == "c"):
            match = SNIPPET.match(block["body"].strip())
            assert match, f"{page_id(path)}:{block['line']}: a c block must be a snippet include of docs/examples/*.c"
            includes.append(DOCS / match.group(1))
    assert includes and all(p.is_file() and p.parent == EXAMPLES for p in includes), includes
    assert {p.name for p in includes} == {p.name for p in EXAMPLES.glob("*.c")}, "every example is shown on a page"


# --- running the pages ---------------------------------------------------------------------------
def run_block(block: dict, folder: Path) -> subprocess.CompletedProcess:
    cwd = ROOT if block["in_repo"] else folder
    if block["lang"] == "sh":
        command = ["bash", "-c", "set -euo pipefail\n" + block["body"]]
    else:
        script = folder / f"block_{block['line']}.py"
        script.write_text(block["body"] + "\n")
        command = [sys.executable, str(script)]
    return subprocess.run(
        command,
        cwd=cwd,
        env=tool_environment(MPLBACKEND="Agg", PYTEST_ADDOPTS="-p no:cacheprovider"),
        capture_output=True,
        text=True,
        timeout=600,
    )


@pytest.mark.parametrize("path", runnable_pages())
def test_page_blocks_run(path, tmp_path):
    shutil.copytree(EXAMPLES, tmp_path, dirs_exist_ok=True)
    found = blocks(path)
    previous = None
    for block in found:
        if block["lang"] == "text" and previous is not None and not block["before"].strip():
            output = previous.stdout + previous.stderr
            missing = [line for line in block["body"].splitlines() if line.strip() and line.strip() not in output]
            assert not missing, f"{page_id(path)}:{block['line']}: not in the output of the block before: {missing}"
        previous = None
        if block["lang"] in RUN:
            result = run_block(block, tmp_path)
            assert result.returncode == 0, (
                f"{page_id(path)}:{block['line']} ({block['lang']}) exited with "
                f"{result.returncode}:\n{block['body']}\n--- stdout\n{result.stdout[-3000:]}"
                f"\n--- stderr\n{result.stderr[-3000:]}"
            )
            previous = result


def test_a_failing_block_fails(tmp_path):
    """The runner reports a failing command (the pages' tests could not fail otherwise)."""
    assert run_block(dict(lang="sh", body="true\nfalse\ntrue", in_repo=False, line=1), tmp_path).returncode != 0
    assert run_block(dict(lang="python", body="raise SystemExit(3)", in_repo=False, line=2), tmp_path).returncode == 3
    assert run_block(dict(lang="sh", body="quadgen --version", in_repo=False, line=3), tmp_path).returncode == 0


# --- the embedding example -----------------------------------------------------------------------
def _compile_and_run_embed(tmp_path) -> str:
    compiler = shutil.which("cc") or shutil.which("gcc")
    assert compiler, "the embedding example needs a C compiler (cc): apt-get install gcc"
    exe = tmp_path / "embed"
    flags = list(WARNING_FLAGS)  # the generated code's own
    subprocess.run(
        [
            compiler,
            *flags,
            f"-I{ROOT / 'generated'}",
            str(EXAMPLES / "embed.c"),
            str(ROOT / "generated" / "quadrotor.c"),
            "-lm",
            "-o",
            str(exe),
        ],
        check=True,
    )
    return subprocess.run([str(exe)], check=True, capture_output=True, text=True).stdout


def test_embedding_example_compiles_strictly_and_climbs_as_the_closed_form(tmp_path):
    """docs/examples/embed.c against generated/: from the hover trim, every rotor at 1.05 times its
    hover speed gives the thrust 1.05^2 m g (thrust is b Omega^2), so the vehicle climbs level at
    a = (1.05^2 - 1) g; RK4 is exact for a constant acceleration: z(1 s) = a / 2, z_dot = a."""
    from quadgen.model import load_parameters

    out = _compile_and_run_embed(tmp_path)
    m = re.fullmatch(r"t = 1\.000 s: z = (\S+) m, z_dot = (\S+) m/s, phi = (\S+) rad\n", out)
    assert m, out
    a = (1.05**2 - 1) * load_parameters()["g"]
    assert float(m.group(1)) == pytest.approx(a / 2, abs=1e-6)  # printed with 6 decimals
    assert float(m.group(2)) == pytest.approx(a, abs=1e-6)
    assert float(m.group(3)) == 0.0


def test_embedding_example_checks_the_status_of_every_step():
    source = (EXAMPLES / "embed.c").read_text()
    assert '#include "quadrotor.h"' in source
    # One file for the embedded user: the example, its page and its test compile quadrotor.c
    # alone, never the host batches' quadrotor_batch.c.
    page = (ROOT / "docs" / "how-to" / "embed-c.md").read_text()
    for text in (source, page):
        line = re.search(r"embed\.c generated/\S+\.c -lm", text)
        assert line and line.group(0) == "embed.c generated/quadrotor.c -lm", text
    assert "quadrotor_batch" not in source
    assert re.search(r"status = quadrotor_step\(", source) and "status != QUADROTOR_OK" in source
    assert "quadrotor_trim_x" in source and "quadrotor_trim_u" in source


def test_python_api_examples_give_what_their_comments_say():
    """docs/reference/python-api.md: the first example's z(16 s) is the closed form of the
    paper's 19.8 N study, its Ad is 12 x 12; the second (the quaternion form, after the first):
    the aero preset's 10 m/s trim is pitched 21 deg (tests/test_aero_trim.py has its closed
    form), the error state has 12 entries, and the Euler angles read off q are the ones set."""
    import numpy as np

    from quadgen.model import load_parameters

    page = DOCS / "reference" / "python-api.md"
    namespace: dict = {}
    python = [b for b in blocks(page) if b["lang"] == "python"]
    assert len(python) == 2
    for block in python:
        exec(compile(block["body"], str(page), "exec"), namespace)
    first_run = namespace["run"]
    assert first_run.state("z")[-1] == pytest.approx(z16_of_the_paper(load_parameters()), abs=1e-6)
    assert namespace["lin"].Ad.shape == (12, 12)
    fns = namespace["fns"]
    assert namespace["e"].shape == (12,) and fns.model.params.options.rotation == "quaternion"
    assert np.degrees(namespace["trim"].euler_angles[1]) == pytest.approx(21.0, abs=0.05)
    euler = np.array(namespace["euler_function"](fns.model)(namespace["x0"])).ravel()
    np.testing.assert_allclose(euler, [0.1, 0.4, 0.0], atol=1e-15)
