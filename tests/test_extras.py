"""The optional dependencies (issue 19): the core install is six packages; studies, FMU, Dask and
python-control are extras, and a command that needs a missing one says which, in one line."""

import json
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from quadgen.model.errors import QuadgenWarning
from quadgen.model.extras import EXTRA_OF, MissingExtraError, require
from quadgen.sims.cli import main

PYPROJECT = Path(__file__).resolve().parents[1] / "pyproject.toml"
CORE = {"casadi", "sympy", "numpy", "scipy", "pint", "jinja2"}
EXTRAS = {"studies", "fmu", "dask", "control", "ulog", "gym"}
MISSING_LINE = r"quadgen: error: {purpose}: needs {package}, from the {extra} extra: pip install 'quadgen\[{extra}\]'"


def _name(requirement: str) -> str:
    """The distribution name of a requirement string ("dask[distributed]>=2024.1" -> "dask")."""
    return re.match(r"[A-Za-z0-9._-]+", requirement).group(0).lower()


def _expand(extras: dict, extra: str) -> set[str]:
    """The distributions of one extra, with its self-references (quadgen[a,b]) resolved."""
    out = set()
    for req in extras[extra]:
        m = re.fullmatch(r"quadgen\[([a-z,]+)\]", req)
        if m:
            for ref in m.group(1).split(","):
                assert ref in extras, f"{extra} refers to quadgen[{ref}], which is not an extra"
                out |= _expand(extras, ref)
        else:
            out.add(_name(req))
    return out


@pytest.fixture(scope="module")
def project():
    return tomllib.loads(PYPROJECT.read_text())["project"]


def test_core_dependencies_are_the_six(project):
    assert {_name(r) for r in project["dependencies"]} == CORE
    assert len(project["dependencies"]) == len(CORE)


def test_extras_exist_all_is_their_union_and_test_has_everything(project):
    extras = project["optional-dependencies"]
    assert EXTRAS | {"all", "docs", "test", "dev", "rl"} == set(extras)
    assert _expand(extras, "all") == set().union(*(_expand(extras, e) for e in EXTRAS))
    assert {"matplotlib", "tqdm", "fmpy", "dask", "control", "pyulog", "gymnasium"} == _expand(extras, "all")
    # the PPO example's extra (torch comes with stable-baselines3): in no other extra
    assert _expand(extras, "rl") == {"gymnasium", "stable-baselines3"}
    assert "stable-baselines3" not in _expand(extras, "dev")
    assert {"mkdocs", "mkdocs-material", "mkdocstrings"} == _expand(extras, "docs")
    test = _expand(extras, "test")
    # rotorpy: the peer implementation tests/test_rotorpy.py compares quadgen export rotorpy with
    assert _expand(extras, "all") | _expand(extras, "docs") | {"pytest", "pytest-xdist", "rotorpy"} == test
    assert "ruff" not in test and "ruff" in _expand(extras, "dev")
    assert not CORE & _expand(extras, "dev")  # no extra repeats a core package


def test_the_code_table_agrees_with_pyproject(project):
    """EXTRA_OF (the modules require() knows) names extras that install those modules."""
    extras = project["optional-dependencies"]
    assert {extra for extra, _ in EXTRA_OF.values()} == EXTRAS
    for module, (extra, _) in EXTRA_OF.items():
        assert module.split(".")[0] in {_name(r) for r in extras[extra]}, (module, extra)


def _missing(monkeypatch, *modules):
    """Make ``import name`` fail as if each module (and its package's submodules) were not installed."""
    for name in modules:
        top = name.split(".")[0]
        for key in [k for k in sys.modules if k == top or k.startswith(top + ".")] + [top, name]:
            monkeypatch.setitem(sys.modules, key, None)


def _one_line_refusal(capsys, argv, purpose, package, extra):
    assert main(argv) == 2
    captured = capsys.readouterr()
    assert captured.out == ""  # refused before any work
    lines = captured.err.splitlines()
    assert len(lines) == 1, captured.err
    assert re.fullmatch(
        MISSING_LINE.format(purpose=re.escape(purpose), package=re.escape(package), extra=extra), lines[0]
    ), lines[0]
    assert "Traceback" not in captured.err


@pytest.mark.parametrize("study", ["paper", "montecarlo", "all"])
def test_simulate_without_matplotlib(study, tmp_path, capsys, monkeypatch):
    _missing(monkeypatch, "matplotlib")
    out = tmp_path / "figures"
    _one_line_refusal(capsys, ["simulate", study, "--out", str(out)], "simulate", "matplotlib", "studies")
    assert not out.exists() or not any(out.rglob("*.png"))


def test_simulate_without_matplotlib_runs_with_no_figures(tmp_path, capsys, monkeypatch):
    """--no-figures draws nothing, so the studies extra is not needed: the study runs and reports."""
    _missing(monkeypatch, "matplotlib")
    out = tmp_path / "figures"
    assert main(["simulate", "tilt", "--time", "1", "--no-figures", "--json", "--out", str(out)]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["figures"] == [] and all(r["hold_max_error"] < 1e-9 for r in data["runs"])
    assert not out.exists()
    assert sys.modules.get("matplotlib") is None  # still the stand-in: nothing imported it


def test_export_fmu_without_fmpy(tmp_path, capsys, monkeypatch):
    _missing(monkeypatch, "fmpy")
    out = tmp_path / "q.fmu"
    _one_line_refusal(capsys, ["export", "fmu", "--out", str(out)], "export fmu", "fmpy", "fmu")
    assert not out.exists()


@pytest.mark.parametrize(
    "options, purpose",
    [
        (["--executor", "dask"], "simulate montecarlo --executor dask"),
        (["--scheduler", "tcp://127.0.0.1:1"], "simulate montecarlo --scheduler"),
        (["--executor", "dask", "--scheduler", "tcp://127.0.0.1:1"], "simulate montecarlo --scheduler"),
    ],
)
def test_montecarlo_on_dask_without_dask(options, purpose, tmp_path, capsys, monkeypatch):
    _missing(monkeypatch, "dask.distributed", "distributed")
    _one_line_refusal(
        capsys,
        ["simulate", "montecarlo", "--samples", "8", "--out", str(tmp_path), *options],
        purpose,
        "dask[distributed]",
        "dask",
    )


def test_montecarlo_auto_without_dask_runs_here(monkeypatch):
    """--executor auto (the default) from 64 samples would use Dask; without the extra it runs in
    this process and says so, so that `simulate all` needs only the studies extra."""
    from quadgen.model.parameters import load_parameters
    from quadgen.sims.distributed import choose_executor
    from quadgen.sims.study_configs import MonteCarloConfig

    config = MonteCarloConfig(load_parameters(None), samples=1000)
    assert choose_executor(config) == "dask"
    _missing(monkeypatch, "dask.distributed", "distributed")
    with pytest.warns(
        QuadgenWarning,
        match=r"^simulate montecarlo: needs dask\[distributed\], from the dask extra: "
        r"pip install 'quadgen\[dask\]'; --executor auto runs the 1000 samples "
        r"in this process instead$",
    ):
        assert choose_executor(config) == "local"


@pytest.fixture(scope="module")
def hover_linear_model():
    from quadgen.codegen.functions import build_functions
    from quadgen.codegen.linearize import linearize
    from quadgen.codegen.trim import solve_hover
    from quadgen.model import build_model, load_parameters

    functions = build_functions(build_model(load_parameters(None)))
    return linearize(functions, solve_hover(functions))


def test_to_control_without_python_control(hover_linear_model, monkeypatch):
    """No command needs python-control; the Python API's to_control does."""
    _missing(monkeypatch, "control")
    with pytest.raises(MissingExtraError) as refused:
        hover_linear_model.to_control()
    assert (
        str(refused.value) == "to_control: needs python-control, from the control extra: pip install 'quadgen[control]'"
    )
    assert refused.value.extra == "control"


def test_core_commands_without_any_extra(tmp_path, capsys, monkeypatch):
    _missing(monkeypatch, "matplotlib", "control", "fmpy", "dask", "distributed")
    assert main(["trim"]) == 0
    assert capsys.readouterr().out.startswith("Hover trim")
    assert main(["linearize", "--dt", "0.01", "--save", str(tmp_path / "lin.npz")]) == 0
    assert "controllability rank: 12 of 12" in capsys.readouterr().out
    assert main(["check-paper", "--json"]) == 0
    assert capsys.readouterr().out.startswith("[")


def test_require_names_a_broken_install(monkeypatch):
    """An extra that is installed but does not import is named too, with the first line of why."""
    import importlib

    def broken(name, *args):
        raise ImportError("libfoo.so: cannot open shared object file\nmore detail")

    monkeypatch.setattr(importlib, "import_module", broken)
    with pytest.raises(
        MissingExtraError,
        match=r"^export fmu: needs fmpy, from the fmu extra: pip install "
        r"'quadgen\[fmu\]' \(import failed: libfoo.so: cannot open shared "
        r"object file\)$",
    ):
        require("fmpy", "export fmu")


CORE_IMPORTS = (
    "import quadgen.model, quadgen.codegen.functions, quadgen.codegen.trim, quadgen.codegen.linearize, "
    "quadgen.codegen.build, quadgen.codegen.fmu, quadgen.sims.benchmark, quadgen.sims.montecarlo"
)


def test_core_imports_pull_in_no_extra():
    """The modules of the core commands (bench included) import no extra.  Bare ``dask`` is not
    in the list: pint imports dask.base for its own optional dask-array support when dask is
    installed; quadgen's use is dask.distributed."""
    probe = (
        f"{CORE_IMPORTS}; import sys; "
        "print(sorted(m for m in ('matplotlib', 'control', 'fmpy', 'dask.distributed', 'distributed', 'tqdm') "
        "if m in sys.modules))"
    )
    proc = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    assert proc.stdout.strip() == "[]"


def test_core_works_where_no_extra_is_installed(tmp_path):
    """In a fresh interpreter where the four extras cannot be found at all (every finder is
    filtered, so ``importlib.util.find_spec`` says None, as for an uninstalled package), the core
    imports and ``quadgen trim`` work, and ``simulate`` refuses in one line."""
    probe = (
        "import sys\n"
        "HIDDEN = ('matplotlib', 'control', 'fmpy', 'dask', 'distributed', 'tqdm')\n"
        "class Hide:\n"
        "    def __init__(self, finder):\n"
        "        self.finder = finder\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name.split('.')[0] in HIDDEN:\n"
        "            return None\n"
        "        return self.finder.find_spec(name, path, target)\n"
        "sys.meta_path[:] = [Hide(f) for f in sys.meta_path]\n"
        f"{CORE_IMPORTS}\n"
        "from quadgen.sims.cli import main\n"
        "print(main(['trim']), main(['simulate', 'paper', '--out', sys.argv[1]]))\n"
        "print(sorted(m for m in HIDDEN if m in sys.modules))\n"
    )
    proc = subprocess.run([sys.executable, "-c", probe, str(tmp_path / "figures")], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout.splitlines()
    assert out[0].startswith("Hover trim") and out[-2:] == ["0 2", "[]"], proc.stdout
    assert proc.stderr == (
        "quadgen: error: simulate: needs matplotlib, from the studies extra: pip install 'quadgen[studies]'\n"
    )


# sims/gym/ is installed as quadgen.gym (pyproject's package-dir): part of the sims layer
LAYERS = {"model": set(), "codegen": {"model"}, "sims": {"model", "codegen", "gym"}}


@pytest.mark.parametrize("layer", sorted(LAYERS))
def test_a_layer_imports_no_layer_above_it(layer):
    """ARCHITECTURE.md's layers, read from the source: model/ imports nothing of quadgen above it,
    codegen/ only model/ (so what C means, :mod:`quadgen.codegen.options`, stays out of model/)."""
    import ast

    root = Path(__file__).resolve().parents[1] / layer
    found = {}
    for path in sorted(root.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else []
            if isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            for name in names:
                parts = name.split(".")
                if parts[0] == "quadgen" and len(parts) > 1 and parts[1] not in LAYERS[layer] | {layer}:
                    found.setdefault(str(path.relative_to(root.parent)), []).append(name)
    assert found == {}


def test_gym_without_gymnasium(monkeypatch):
    """quadgen.gym needs the gym extra; without gymnasium, importing it says so in one line."""
    import importlib

    _missing(monkeypatch, "gymnasium")
    for key in [k for k in sys.modules if k == "quadgen.gym" or k.startswith("quadgen.gym.")]:
        monkeypatch.delitem(sys.modules, key)
    with pytest.raises(MissingExtraError) as refused:
        importlib.import_module("quadgen.gym")
    assert str(refused.value) == "quadgen.gym: needs gymnasium, from the gym extra: pip install 'quadgen[gym]'"
