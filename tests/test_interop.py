"""quadgen models in other tools: python-control systems, MATLAB .mat and .npz files, the
the how-to guide's examples of them (docs/how-to/matlab-python-control.md)."""

import re
import sys
from pathlib import Path

import control
import numpy as np
import pytest
import scipy.io
import scipy.linalg

from quadgen.codegen.linearize import linearize
from quadgen.codegen.trim import solve_hover
from quadgen.model.errors import QuadgenError
from quadgen.sims.cli import main
from quadgen.sims.lqr_hover import design
from quadgen.sims.study_configs import LqrConfig

EPS = np.finfo(float).eps
HOW_TO = Path(__file__).resolve().parents[1] / "docs" / "how-to" / "matlab-python-control.md"


@pytest.fixture(scope="module")
def voltage_lin(functions_factory):
    fns = functions_factory(rotation="exact", inputs="voltage", frame="plus", inductance=True)
    return fns, linearize(fns, solve_hover(fns), dt=0.01)


def study_weights(model, config: LqrConfig):
    """Q and R as the LQR study builds them (sims/lqr_hover.py run), from the study's defaults."""
    weights = np.ones(model.nx)
    for i, name in enumerate(model.state_names):
        if name in ("x", "y", "z"):
            weights[i] = config.position_weight
        elif name in ("phi", "theta", "psi"):
            weights[i] = config.angle_weight
        elif name.endswith("_dot"):
            weights[i] = config.velocity_weight
        else:
            weights[i] = 1e-6
    return np.diag(weights), config.input_weight * np.eye(model.nu)


def gain_tolerance(B, P, R, K) -> float:
    """Both sides solve the same Riccati equation with the same scipy routine (method="scipy"),
    so they differ at most in forming K from (R + B'PB) K = B'P A: a linear solve whose
    rounding error is bounded by n eps cond(R + B'PB) |K| (n = number of states)."""
    M = R + B.T @ P @ B
    return B.shape[0] * EPS * np.linalg.cond(M) * np.max(np.abs(K))


@pytest.mark.parametrize("inputs", ["speed", "voltage"])
def test_dlqr_on_to_control_equals_the_study_design(functions_factory, paper_params, inputs):
    config = LqrConfig(params=paper_params)
    fns = functions_factory(rotation="paper", inputs=inputs, frame="plus", inductance=False)
    lin = linearize(fns, solve_hover(fns), dt=config.control_period)
    sysd = lin.to_control(discrete=True)
    assert sysd.isdtime(strict=True) and sysd.dt == config.control_period
    Q, R = study_weights(fns.model, config)
    K, P, _ = control.dlqr(sysd, Q, R, method="scipy")
    K_study = design(lin.Ad, lin.Bd, Q, R)
    # Measured: identical bit for bit with python-control 0.10.2 (the same solver, the same formula).
    assert np.max(np.abs(K - K_study)) <= gain_tolerance(lin.Bd, P, R, K_study)
    assert np.max(np.abs(np.linalg.eigvals(lin.Ad - lin.Bd @ K))) < 1


def test_continuous_lqr_on_to_control_equals_scipy(voltage_lin, paper_params):
    fns, lin = voltage_lin
    sysc = lin.to_control()
    assert sysc.isctime(strict=True)
    Q, R = study_weights(fns.model, LqrConfig(params=paper_params))
    K, P, _ = control.lqr(sysc, Q, R, method="scipy")
    P_ref = scipy.linalg.solve_continuous_are(lin.A, lin.B, Q, R)
    K_ref = np.linalg.solve(R, lin.B.T @ P_ref)  # K = R^-1 B' P; same rounding argument with M = R
    assert np.max(np.abs(K - K_ref)) <= lin.A.shape[0] * EPS * np.linalg.cond(R) * np.max(np.abs(K_ref))
    assert np.max(np.linalg.eigvals(lin.A - lin.B @ K).real) < 0


def test_to_control_names_units_and_timebases(voltage_lin):
    fns, lin = voltage_lin
    names, inputs = list(fns.model.state_names), list(fns.model.input_names)
    for sys_ in (lin.to_control(), lin.to_control(discrete=True), lin.to_control(dt=0.002, name="quad")):
        assert sys_.state_labels == names and sys_.output_labels == names and sys_.input_labels == inputs
        np.testing.assert_array_equal(sys_.C, np.eye(len(names)))
        np.testing.assert_array_equal(sys_.D, np.zeros((len(names), len(inputs))))
    assert lin.state_units == tuple(s.unit for s in fns.model.states) and lin.state_units[4] == "m"
    assert lin.input_units == ("V",) * 4 and "i_1" in names
    sysc = lin.to_control()
    np.testing.assert_array_equal(sysc.A, lin.A)
    np.testing.assert_array_equal(lin.to_control(discrete=True).A, lin.Ad)
    # Signals can be found by name, and the system indexed by output and input names.
    assert sysc.find_state("z") == names.index("z")
    sub = sysc["z_dot", "V_1"]
    assert sub.D.shape == (1, 1) and sub.C[0, names.index("z_dot")] == 1.0
    # to_control(dt=...) is the ZOH at that dt: against python-control's own sampling.  Both use
    # scipy's expm-based ZOH of the same block; the relative accuracy of expm is a few eps times
    # the number of squarings (~log2 |M dt| <= 10 here), so 100 eps of the largest entry.
    sampled = control.sample_system(sysc, 0.002, method="zoh")
    mine = lin.to_control(dt=0.002, name="quad")
    assert mine.dt == 0.002 and mine.name == "quad"
    for a, b in ((mine.A, sampled.A), (mine.B, sampled.B)):
        assert np.max(np.abs(a - b)) <= 100 * EPS * np.max(np.abs(b))


def test_to_control_errors(voltage_lin, functions_factory, monkeypatch):
    fns = functions_factory(rotation="paper", inputs="speed", frame="plus")
    continuous = linearize(fns, solve_hover(fns))
    with pytest.raises(
        QuadgenError, match=r"^to_control\(discrete=True\): this model has no Ad, Bd; linearise with dt"
    ):
        continuous.to_control(discrete=True)
    with pytest.raises(QuadgenError, match=r"^to_control\(dt=-0.1\): must be a finite number > 0 \[s\]$"):
        continuous.to_control(dt=-0.1)
    monkeypatch.setitem(sys.modules, "control", None)  # import control now raises ImportError
    with pytest.raises(
        QuadgenError,
        match=r"^to_control: needs python-control, from the control extra: "
        r"pip install 'quadgen\[control\]'$",
    ):
        voltage_lin[1].to_control()


def _cell_strings(cell) -> list[str]:
    """The strings of a MATLAB cell array of char as scipy.io.loadmat returns it."""
    assert cell.dtype == object  # a cell array, not a char matrix
    return [str(item.item()) for item in cell.ravel()]


def test_mat_file_carries_names_and_units_as_cells(tmp_path, capsys, paper_params):
    path = tmp_path / "out" / "lin.mat"
    assert main(["linearize", "--dt", "0.01", "--save", str(path)]) == 0
    capsys.readouterr()
    S = scipy.io.loadmat(path)
    assert S["state_names"].shape == (12, 1) and S["input_names"].shape == (4, 1)
    assert _cell_strings(S["state_names"])[:6] == ["x", "x_dot", "y", "y_dot", "z", "z_dot"]
    assert _cell_strings(S["input_names"]) == [f"Omega_{i}" for i in range(1, 5)]
    assert _cell_strings(S["state_units"])[:2] == ["m", "m/s"] and _cell_strings(S["input_units"]) == ["rad/s"] * 4
    assert S["dt"].item() == 0.01 and S["Ad"].shape == (12, 12) and S["Bd"].shape == (12, 4)
    # The matrices are those of the Python API, bit for bit.
    from quadgen.codegen.functions import build_functions
    from quadgen.model import build_model

    fns = build_functions(build_model(paper_params))
    lin = linearize(fns, solve_hover(fns), dt=0.01)
    for key in ("A", "B", "Ad", "Bd"):
        np.testing.assert_array_equal(S[key], getattr(lin, key))


def test_npz_file_carries_names_and_units(tmp_path, voltage_lin):
    fns, lin = voltage_lin
    lin.save(tmp_path / "lin.npz")
    saved = np.load(tmp_path / "lin.npz")  # no allow_pickle needed: str arrays, not objects
    assert list(saved["state_names"]) == list(lin.state_names) and list(saved["input_units"]) == ["V"] * 4
    assert list(saved["state_units"]) == list(lin.state_units)
    np.testing.assert_array_equal(saved["Bd"], lin.Bd)


def _how_to_page() -> str:
    return HOW_TO.read_text()


def test_interop_how_to_covers_every_tool():
    """The how-to names the python-control, MATLAB and CasADi entry points, and the docs site
    has the FMU how-to beside it."""
    text = _how_to_page()
    for needle in ("to_control", "StateName", "step_p", "jacobian_params", "quadrotor_step_p"):
        assert needle in text, needle
    assert "tunable" in (HOW_TO.parent / "fmu.md").read_text()


def test_how_to_casadi_example_runs(tmp_path, monkeypatch, paper_params):
    """The page's CasADi Python block runs against a fresh build, and its step_p example gives
    what a model regenerated with the changed mass gives (to rounding of one RK4 step)."""
    from quadgen.codegen.functions import build_functions
    from quadgen.model import build_model

    assert main(["build", "--out", str(tmp_path / "generated")]) == 0
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    casadi_section = _how_to_page().split("## CasADi", 1)[1]
    blocks = re.findall(r"```python\n(.*?)```", casadi_section, re.S)
    assert blocks
    for block in blocks:
        exec(compile(block, str(HOW_TO), "exec"), namespace)
    heavier = build_functions(build_model(paper_params.replace(m=0.7)))
    want = np.array(heavier.step(namespace["x"], namespace["u"], namespace["dt"])).ravel()
    got = np.array(namespace["x_next"]).ravel()
    # One RK4 step of the same equations in two graphs: a few hundred operations, each within
    # eps of the state's scale (|x| + dt |xdot|, here |x| + 1).
    assert np.max(np.abs(got - want)) <= heavier.step.n_instructions() * EPS * (np.max(np.abs(want)) + 1)
    nominal = np.array(
        build_functions(build_model(paper_params)).step(namespace["x"], namespace["u"], namespace["dt"])
    ).ravel()
    z_dot = heavier.model.state_index("z_dot")
    assert abs(got[z_dot] - nominal[z_dot]) > 0.01  # the mass reached the step: 0.048 against 0.095 m/s
    assert f"{got[z_dot]:.4f} m/s" in _how_to_page()  # the value the example's comment states
