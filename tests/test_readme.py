"""The README's examples run and give what the README says, each checked against something
independent of the code that produced it; its quick start is the two commands CI runs."""

import filecmp
import math
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from helpers import tool_environment
from quadgen.codegen.c_runtime import WARNING_FLAGS
from quadgen.model import load_parameters

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
TEST_COMMAND = "python -m pytest -n auto --dist loadgroup"


def block(lang: str, index: int = 0) -> str:
    return re.findall(rf"^```{lang}\n(.*?)^```", README.read_text(), re.S | re.M)[index]


def test_readme_quick_start_is_two_commands():
    quick = re.search(r"## Quick start\n\n```sh\n(.*?)```", README.read_text(), re.S).group(1).strip().splitlines()
    assert len(quick) == 2
    assert quick[0] == 'python3 -m venv .venv && . .venv/bin/activate && pip install ".[test]" && quadgen build'
    assert quick[1] == TEST_COMMAND


def test_ci_runs_the_readme_test_command():
    run = (ROOT / ".ci" / "run").read_text()
    assert re.search(rf"^{re.escape(TEST_COMMAND)}\s*$", run, re.M), f".ci/run does not run `{TEST_COMMAND}`"


def test_readme_is_short():
    assert len(README.read_text().splitlines()) <= 200


def test_readme_python_example_gives_the_closed_forms_of_hover():
    """Hover: 4 b Omega^2 = m g, so Omega = sqrt(m g / (4 b)); d(z_ddot)/d(Omega_i) = 2 b Omega / m
    at level attitude (z_ddot = b sum Omega_i^2 / m - g), by hand from eq. (11)."""
    namespace: dict = {}
    exec(compile(block("python"), "README.md", "exec"), namespace)
    p = load_parameters()
    b = p["CT"] * p["rho"] * p["D"] ** 4 / (2 * math.pi) ** 2  # eq. (16), n in rev/s, per (rad/s)^2
    omega = math.sqrt(p["m"] * p["g"] / (4 * b))
    np.testing.assert_allclose(namespace["trim"].u, [omega] * 4, rtol=1e-12)
    lin = namespace["lin"]
    np.testing.assert_allclose(lin.B[lin.state_names.index("z_dot")], [2 * b * omega / p["m"]] * 4, rtol=1e-12)
    assert lin.Ad.shape == (12, 12)
    assert f"{omega:.2f}" in block("python") and f"{2 * b * omega / p['m']:.4f}" in block("python")


@pytest.mark.slow
def test_readme_regenerate_example_builds_the_committed_model(tmp_path):
    """quadgen params > my_vehicle.toml; quadgen build ...: the same C and CasADi functions as the
    committed generated/ (built from the preset itself), except for the lines naming the source."""
    subprocess.run(
        ["bash", "-euo", "pipefail", "-c", block("sh", 1)],
        cwd=tmp_path,
        env=tool_environment(),
        check=True,
        capture_output=True,
    )
    built = tmp_path / "my_build"
    committed = ROOT / "generated"
    assert sorted(p.name for p in built.iterdir()) == sorted(p.name for p in committed.iterdir())
    for name in ("dynamics.casadi", "step.casadi", "jacobian.casadi"):
        assert filecmp.cmp(built / name, committed / name, shallow=False), name

    def without_source(text: str) -> list[str]:
        return [line for line in text.splitlines() if "preset:paper" not in line and "my_vehicle.toml" not in line]

    for name in ("quadrotor.h", "quadrotor.c"):
        assert without_source((built / name).read_text()) == without_source((committed / name).read_text()), name


def test_readme_c_example_hovers_and_compiles_strictly(tmp_path):
    """At the hover trim the state does not move (z stays 0 to rounding) and every status is OK."""
    compiler = shutil.which("cc") or shutil.which("gcc")
    assert compiler, "the README's C example needs a C compiler (cc): apt-get install gcc"
    source = tmp_path / "hover.c"
    source.write_text(block("c"))
    command = re.search(r"`(cc -std=c99 [^`]+)`", README.read_text()).group(1).split()
    assert command[: 1 + len(WARNING_FLAGS)] == ["cc", *WARNING_FLAGS]
    command = [compiler, *command[1:]] + ["-o", str(tmp_path / "hover")]
    command = [
        f"-I{ROOT / 'generated'}"
        if a == "-Igenerated"
        else str(ROOT / a)
        if a.startswith("generated/")
        else str(source)
        if a == "hover.c"
        else a
        for a in command
    ]
    subprocess.run(command, check=True)
    out = subprocess.run([str(tmp_path / "hover")], check=True, capture_output=True, text=True).stdout
    assert out.strip() == "status 0, z = 0.000000 m after 1000 steps"
    assert out.strip() in README.read_text()
