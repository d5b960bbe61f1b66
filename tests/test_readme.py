"""The README's Python example runs and gives what its comments say."""

import re
from pathlib import Path

import pytest

from quadgen.model import load_parameters
from helpers import z16_of_the_paper

README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_python_example_runs():
    block = re.search(r"```python\n(.*?)```", README.read_text(), re.S).group(1)
    namespace: dict = {}
    exec(compile(block, "README.md", "exec"), namespace)  # noqa: S102 - the project's own docs
    assert namespace["run"].state("z")[-1] == pytest.approx(z16_of_the_paper(load_parameters()), abs=1e-6)
    assert namespace["lin"].Ad.shape == (12, 12)


def test_readme_quaternion_example_runs_and_gives_its_comments():
    """The second block (the quaternion form), after the first: the aero preset's 10 m/s trim
    is pitched 21 deg (tests/test_aero_trim.py has its closed form), the error state has 12
    entries, and the Euler angles read off q are the ones set."""
    import numpy as np

    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), re.S)
    namespace: dict = {}
    for block in blocks[:2]:
        exec(compile(block, "README.md", "exec"), namespace)  # noqa: S102 - the project's own docs
    assert namespace["e"].shape == (12,) and namespace["fns"].model.params.options.rotation == "quaternion"
    assert np.degrees(namespace["trim"].euler_angles[1]) == pytest.approx(21.0, abs=0.05)
    np.testing.assert_allclose(np.array(namespace["euler_function"](namespace["fns"].model)(namespace["x0"])).ravel(),
                               [0.1, 0.4, 0.0], atol=1e-15)


def test_readme_quick_start_is_two_commands():
    text = README.read_text()
    quick = re.search(r"## Quick start\n\n```sh\n(.*?)```", text, re.S).group(1).strip().splitlines()
    assert len(quick) == 2
    assert 'pip install ".[test]"' in quick[0] and quick[0].endswith("quadgen build")
    assert quick[1] == "python -m pytest -q"
    assert "python -m pytest -q" in (README.parent / ".ci" / "run").read_text()
