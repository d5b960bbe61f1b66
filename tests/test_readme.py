"""The README's Python example runs and gives what its comments say."""

import re
from pathlib import Path

import pytest

from quadgen.model import load_parameters
from conftest import z16_of_the_paper

README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_python_example_runs():
    block = re.search(r"```python\n(.*?)```", README.read_text(), re.S).group(1)
    namespace: dict = {}
    exec(compile(block, "README.md", "exec"), namespace)  # noqa: S102 - the project's own docs
    assert namespace["run"].state("z")[-1] == pytest.approx(z16_of_the_paper(load_parameters()), abs=1e-6)
    assert namespace["lin"].Ad.shape == (12, 12)


def test_readme_quick_start_is_two_commands():
    text = README.read_text()
    quick = re.search(r"## Quick start\n\n```sh\n(.*?)```", text, re.S).group(1).strip().splitlines()
    assert len(quick) == 2
    assert 'pip install ".[test]"' in quick[0] and quick[0].endswith("quadgen build")
    assert quick[1] == "python -m pytest -q"
    assert "python -m pytest -q" in (README.parent / ".ci" / "run").read_text()
