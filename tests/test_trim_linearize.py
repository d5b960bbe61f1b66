"""Hover trim and linearisation against hand-derived closed forms and independent methods."""

import json
import math
import warnings

import numpy as np
import pytest
import scipy.io
import scipy.linalg
import scipy.signal

from helpers import ALL_CONFIGURATIONS, sweep
from quadgen.codegen.linearize import (
    controllable_dimension,
    linearize,
    not_stabilizable_reason,
    rk4_amplification,
    rk4_max_stable_dt,
    uncontrollable_eigenvalues,
)
from quadgen.codegen.trim import RESIDUAL_TOLERANCE, InfeasibleHover, limit_violation, solve_hover, solve_trim
from quadgen.model.errors import QuadgenWarning
from quadgen.model.parameters import preset_path
from quadgen.sims.cli import main


@pytest.mark.parametrize("config", sweep(ALL_CONFIGURATIONS))
def test_trim_residual_every_configuration(functions_factory, config):
    fns = functions_factory(**config)
    trim = solve_hover(fns, position=(1.0, -2.0, 3.0), yaw=0.7)
    assert trim.residual <= RESIDUAL_TOLERANCE
    m = fns.model
    assert trim.x[m.state_index("z")] == 3.0
    if config["rotation"] == "quaternion":  # the yaw quaternion (cos(psi/2), 0, 0, sin(psi/2)), by hand
        np.testing.assert_allclose(
            trim.x[[m.state_index(n) for n in ("qw", "qx", "qy", "qz")]],
            [math.cos(0.35), 0.0, 0.0, math.sin(0.35)],
            rtol=0,
            atol=2 * np.finfo(float).eps,
        )
    else:
        assert trim.x[m.state_index("psi")] == 0.7
    p = m.params
    omega_h = math.sqrt(p["m"] * p["g"] / (4 * p.b))  # each rotor carries a quarter of the weight
    for r in trim.rotors:
        assert r.speed == pytest.approx(omega_h, rel=1e-12)
        assert r.thrust == pytest.approx(p["m"] * p["g"] / 4, rel=1e-12)


@pytest.mark.parametrize("config", sweep([c for c in ALL_CONFIGURATIONS if c["rotation"] == "exact"]))
def test_trim_converges_from_a_perturbed_guess(functions_factory, config):
    fns = functions_factory(**config)
    exact = solve_hover(fns)
    rng = np.random.default_rng(1)
    x0 = exact.x * (1 + 0.2 * rng.uniform(-1, 1, exact.x.size)) + 0.05 * (exact.x == 0)
    u0 = exact.u * (1 + 0.2 * rng.uniform(-1, 1, exact.u.size)) + 0.01 * (exact.u == 0)
    again = solve_hover(fns, initial_guess=(x0, u0))
    assert again.residual <= RESIDUAL_TOLERANCE and again.iterations > 1
    np.testing.assert_allclose(again.u, exact.u, rtol=1e-10, atol=1e-12)


def test_voltage_trim_report_against_motor_equations(functions_factory, paper_params):
    trim = solve_hover(functions_factory(rotation="paper", inputs="voltage", frame="plus", inductance=False))
    p = paper_params
    for r in trim.rotors:
        assert r.current == pytest.approx((r.voltage - p["Ke"] * r.speed) / p["R"], rel=1e-12)
        assert p["Kt"] * r.current == pytest.approx(p.d * r.speed**2, rel=1e-12)  # torque balance
        assert r.electrical_power == pytest.approx(r.voltage * r.current, rel=1e-12)
        assert r.speed_rpm == pytest.approx(r.speed * 60 / (2 * math.pi), rel=1e-14)


def test_max_thrust_is_the_steady_speed_at_v_nom(functions_factory, paper_params):
    """Independent check: integrate the motor at V_nom from rest until it settles."""
    from quadgen.sims.simulate import Segment, simulate

    fns = functions_factory(rotation="paper", inputs="voltage", frame="plus", inductance=True)
    trim = solve_hover(fns)
    p = paper_params
    x0 = np.zeros(fns.model.nx)
    run = simulate(fns, x0, [Segment(0.0, (p["V_nom"],) * 4)], 0.2, dt=0.01)
    settled = run.state("Omega_1")[-1]
    # 0.2 s is ~40 mechanical time constants (tau ~ 1/743 s at that speed): settled to rounding.
    assert settled == pytest.approx(trim.max_speed, rel=1e-9)
    assert trim.max_thrust == pytest.approx(4 * p.b * settled**2, rel=1e-8)
    assert trim.thrust_to_weight == pytest.approx(trim.max_thrust / (p["m"] * p["g"]), rel=1e-14)


def _params_file(tmp_path, **replacements):
    text = preset_path().read_text()
    for old, new in replacements.items():
        assert old in text
        text = text.replace(old, new, 1)
    path = tmp_path / "vehicle.toml"
    path.write_text(text)
    return path


def test_infeasible_hover_names_the_needed_voltage(tmp_path, capsys, paper_params):
    path = _params_file(tmp_path, **{"m = 0.53": "m = 2.0"})
    assert main(["trim", "--params", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    p = paper_params
    omega = math.sqrt(2.0 * p["g"] / (4 * p.b))
    needed = p["R"] * p.d * omega**2 / p["Kt"] + p["Ke"] * omega  # steady-state motor voltage
    assert err.count("\n") == 0 and str(path) in err
    assert f"hover needs {needed:.4g} V" in err and "motor.V_nom = 12 V" in err


def test_infeasible_hover_above_no_load_speed(tmp_path, capsys):
    path = _params_file(
        tmp_path, **{'no_load_speed = "15900 rpm"': "no_load_speed = 250.0", "V_nom = 12.0": "V_nom = 40.0"}
    )
    assert main(["trim", "--params", str(path)]) == 2
    warning, err = capsys.readouterr().err.strip().splitlines()
    assert warning.startswith("quadgen: warning:") and "far from V_nom/Ke" in warning
    assert "motor.no_load_speed = 250 rad/s" in err and "hover needs rotor 1 at 284.93 rad/s" in err


def test_trim_exists_beyond_the_limits_and_the_check_is_separate(paper_params):
    from quadgen.codegen.functions import build_functions
    from quadgen.model import build_model

    params = paper_params.replace(m=2.0, inputs="voltage")
    fns = build_functions(build_model(params))
    trim = solve_trim(fns)  # the equilibrium exists; only the actuators cannot hold it
    p = params
    omega = math.sqrt(2.0 * p["g"] / (4 * p.b))
    needed = p["R"] * p.d * omega**2 / p["Kt"] + p["Ke"] * omega
    assert trim.residual <= RESIDUAL_TOLERANCE and trim.u == pytest.approx([needed] * 4, rel=1e-12)
    assert trim.thrust_to_weight < 1
    reason = limit_violation(p, trim)
    assert reason.startswith(f"hover needs {needed:.4g} V on motor 1") and "motor.V_nom = 12 V" in reason
    with pytest.raises(InfeasibleHover, match=reason.replace("(", r"\(").replace(")", r"\)")):
        solve_hover(fns)
    assert limit_violation(paper_params, solve_hover(build_functions(build_model(paper_params)))) is None


def test_trim_json(capsys):
    assert main(["trim", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("state_names", "input_names", "x", "u", "max_thrust", "thrust_to_weight", "rotors", "residual"):
        assert key in out
    assert out["state_names"][4] == "z" and len(out["x"]) == 12


# --- linearisation -----------------------------------------------------------------------------
def test_speed_mode_jacobians_against_hand_derivation(functions_factory, paper_params):
    fns = functions_factory(rotation="paper", inputs="speed", frame="plus")
    lin = linearize(fns, solve_hover(fns))
    m, p = fns.model, paper_params
    omega_h = math.sqrt(p["m"] * p["g"] / (4 * p.b))
    S, U = m.state_index, m.input_index
    for i in range(1, 5):  # z'' = b sum Omega^2 / m - g
        assert lin.B[S("z_dot"), U(f"Omega_{i}")] == pytest.approx(2 * p.b * omega_h / p["m"], rel=1e-12)
    assert lin.A[S("x_dot"), S("theta")] == pytest.approx(p["g"], rel=1e-12)  # at psi = 0
    assert lin.A[S("y_dot"), S("phi")] == pytest.approx(-p["g"], rel=1e-12)
    assert lin.B[S("phi_dot"), U("Omega_4")] == pytest.approx(2 * p.b * p["l"] * omega_h / p["Ix"], rel=1e-12)
    assert lin.B[S("theta_dot"), U("Omega_1")] == pytest.approx(-2 * p.b * p["l"] * omega_h / p["Iy"], rel=1e-12)
    # Yaw: CW rotor 1 spun faster reacts counter-clockwise on the body (+z).
    assert lin.B[S("psi_dot"), U("Omega_1")] == pytest.approx(2 * p.d * omega_h / p["Iz"], rel=1e-12)
    kinematic = {
        (S(a), S(b))
        for a, b in [
            ("x", "x_dot"),
            ("y", "y_dot"),
            ("z", "z_dot"),
            ("phi", "phi_dot"),
            ("theta", "theta_dot"),
            ("psi", "psi_dot"),
        ]
    }
    for i, j in kinematic:
        assert lin.A[i, j] == 1.0
    assert lin.controllability_rank == 12 and np.all(lin.eigenvalues == 0)


def test_voltage_mode_jacobians_against_hand_derivation(functions_factory, paper_params):
    fns = functions_factory(rotation="exact", inputs="voltage", frame="plus", inductance=True)
    lin = linearize(fns, solve_hover(fns))
    m, p = fns.model, paper_params
    S, U = m.state_index, m.input_index
    omega_h = math.sqrt(p["m"] * p["g"] / (4 * p.b))
    J = p.J_rot
    assert lin.A[S("Omega_2"), S("Omega_2")] == pytest.approx(-2 * p.d * omega_h / J, rel=1e-12)
    assert lin.A[S("Omega_2"), S("i_2")] == pytest.approx(p["Kt"] / J, rel=1e-12)
    assert lin.A[S("i_3"), S("i_3")] == pytest.approx(-p["R"] / p["L"], rel=1e-12)
    assert lin.A[S("i_3"), S("Omega_3")] == pytest.approx(-p["Ke"] / p["L"], rel=1e-12)
    assert lin.B[S("i_4"), U("V_4")] == pytest.approx(1 / p["L"], rel=1e-12)
    assert lin.A[S("z_dot"), S("Omega_1")] == pytest.approx(2 * p.b * omega_h / p["m"], rel=1e-12)
    assert lin.controllability_rank == 20
    # Each motor is a 2x2 block [[-2 d W/J, Kt/J], [-Ke/L, -R/L]]: its eigenvalues, four times.
    block = np.array([[-2 * p.d * omega_h / J, p["Kt"] / J], [-p["Ke"] / p["L"], -p["R"] / p["L"]]])
    want = np.sort(np.linalg.eigvals(block).real)
    got = np.sort(lin.eigenvalues.real[lin.eigenvalues.real < 0])
    np.testing.assert_allclose(got, np.repeat(want, 4), rtol=1e-9)


@pytest.mark.parametrize("config", sweep([c for c in ALL_CONFIGURATIONS if c["rotation"] == "paper"]))
def test_paper_and_exact_linearisations_agree_at_hover(functions_factory, config):
    other = dict(config, rotation="exact")
    a, b = functions_factory(**config), functions_factory(**other)
    la, lb = linearize(a, solve_hover(a)), linearize(b, solve_hover(b))
    np.testing.assert_allclose(la.A, lb.A, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(la.B, lb.B, rtol=1e-13, atol=1e-13)
    x, u = la.x.copy(), la.u.copy()
    x[a.model.state_index("phi")], x[a.model.state_index("theta_dot")] = 0.4, 0.8
    x[a.model.state_index("psi_dot")] = -0.5
    assert np.max(np.abs(np.array(a.dynamics(x, u)) - np.array(b.dynamics(x, u)))) > 1e-2


def test_zoh_against_scipy_signal(functions_factory):
    fns = functions_factory(rotation="paper", inputs="voltage", frame="x", inductance=False)
    lin = linearize(fns, solve_hover(fns), dt=0.002)
    n, m = lin.B.shape
    Ad, Bd, *_ = scipy.signal.cont2discrete((lin.A, lin.B, np.eye(n), np.zeros((n, m))), 0.002, method="zoh")
    np.testing.assert_allclose(lin.Ad, Ad, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(lin.Bd, Bd, rtol=1e-12, atol=1e-14)


def test_rk4_stability_limit():
    # Real axis: RK4's boundary is the real root of R(z) = -1 ... |R| = 1 at z = -2.785293563...
    lam = np.array([-100.0 + 0j])
    dt = rk4_max_stable_dt(lam, 1e-9)
    assert dt * 100 == pytest.approx(2.785293563405282, rel=1e-12)
    # Imaginary axis: |R(iy)| = 1 at y = 2 sqrt(2).
    assert rk4_max_stable_dt(np.array([5j]), 1e-9) * 5 == pytest.approx(2 * math.sqrt(2), rel=1e-12)
    assert rk4_max_stable_dt(np.array([0j, 3 + 0j]), 1e-9) == math.inf
    z = complex(-1, 2) / abs(complex(-1, 2)) * rk4_max_stable_dt(np.array([complex(-1, 2)]), 1e-9) * abs(complex(-1, 2))
    assert abs(rk4_amplification(z)) == pytest.approx(1.0, abs=1e-12)


def test_rk4_step_limit_is_where_the_linear_model_diverges(functions_factory):
    fns = functions_factory(rotation="paper", inputs="voltage", frame="plus", inductance=True)
    lin = linearize(fns, solve_hover(fns))
    for factor, bounded in ((0.98, True), (1.02, False)):
        h = factor * lin.max_stable_dt
        step = np.eye(lin.A.shape[0])
        Ah = lin.A * h
        term = np.eye(lin.A.shape[0])
        for k in range(1, 5):
            term = term @ Ah / k
            step = step + term
        radius = max(abs(e) for e in np.linalg.eigvals(step) if abs(e) != 1.0)
        assert (radius <= 1.0) == bounded


def test_controllability_detects_an_uncontrollable_mode():
    A = np.diag([-1.0, -2.0, -3.0])
    B = np.array([[1.0], [1.0], [0.0]])
    assert controllable_dimension(A, B) == 2
    assert controllable_dimension(A, np.ones((3, 1))) == 3


def _pbh_uncontrollable(A, B) -> list[complex]:
    """The eigenvalues lambda of A where [lambda I - A, B] loses rank (the Popov-Belevitch-Hautus
    test): the uncontrollable ones, by an independent criterion."""
    n = A.shape[0]
    out = []
    for lam in np.linalg.eigvals(A):
        s = np.linalg.svd(np.hstack([lam * np.eye(n) - A, B]), compute_uv=False)
        if s[-1] < 1e-9 * s[0]:
            out.append(lam)
    return out


def test_uncontrollable_eigenvalues_are_those_of_the_pbh_test_and_decide_stabilizability():
    """A stable mode that no input reaches leaves the pair stabilisable; an integrator does not
    (a double integrator's 0 is reported as 0, not as its +-1e-8 j rounding).  Rotated by a random
    orthogonal T, so that the modes are not the coordinates."""
    rng = np.random.default_rng(3)
    T = np.linalg.qr(rng.standard_normal((4, 4)))[0]
    B = T @ np.array([[1.0], [0.0], [0.0], [0.0]])
    stable = T @ np.diag([-1.0, -2.0, -3.0, -4.0]) @ T.T
    eig = uncontrollable_eigenvalues(stable, B)
    np.testing.assert_allclose(np.sort(eig.real), [-4.0, -3.0, -2.0], rtol=1e-12)
    np.testing.assert_allclose(np.sort(eig.real), np.sort(np.real(_pbh_uncontrollable(stable, B))), rtol=1e-9)
    assert not_stabilizable_reason(stable, B) is None
    # a double integrator that B does not reach (the first state is driven, the chain 3 <- 4 not),
    # and a triple one, each in 50 random rotations: the eigenvalue 0's rounding splits it
    # (+-1.5e-8 for the double), on either side of the imaginary axis
    chain = np.zeros((4, 4))
    chain[0, 0], chain[1, 1], chain[2, 3] = -1.0, -5.0, 1.0
    triple = np.zeros((4, 4))
    triple[0, 0], triple[1, 2], triple[2, 3] = -1.0, 1.0, 1.0
    for seed in range(50):
        T = np.linalg.qr(np.random.default_rng(seed).standard_normal((4, 4)))[0]
        B = T @ np.array([[1.0], [0.0], [0.0], [0.0]])
        A = T @ chain @ T.T
        assert len(uncontrollable_eigenvalues(A, B)) == 3
        assert not_stabilizable_reason(A, B) == (
            "no feedback can stabilise it: 2 modes that no input reaches at eigenvalue 0 (controllability rank 1 of 4)"
        )
        # the PBH test at 0: [0 I - A, B] loses rank
        s = np.linalg.svd(np.hstack([-A, B]), compute_uv=False)
        assert s[-1] < 1e-12 * s[0]
        assert not_stabilizable_reason(T @ triple @ T.T, B) == (
            "no feedback can stabilise it: 3 modes that no input reaches at eigenvalue 0 (controllability rank 1 of 4)"
        )


def test_the_omnicopter_with_motor_commands_is_stabilisable_though_not_controllable():
    """Its hover stops four rotors; with motor commands each stopped rotor's speed lag is a mode
    no input moves (the command's slope is 0 at rest), at -1/tau (by hand).  Stable: the LQR exists."""
    from quadgen.codegen.functions import build_functions
    from quadgen.model.parameters import load_parameters
    from quadgen.model.quadrotor import build_model

    p = load_parameters("omnicopter").replace(inputs="motor_command")
    fns = build_functions(build_model(p))
    trim = solve_hover(fns)
    lin = linearize(fns, trim, dt=0.01)
    stopped = [r for r in trim.rotors if r.speed == 0.0]
    assert len(stopped) == 4 and lin.controllability_rank == lin.A.shape[0] - 4
    np.testing.assert_allclose(uncontrollable_eigenvalues(lin.A, lin.B), [-1.0 / p["tau"]] * 4, rtol=1e-9)
    assert not_stabilizable_reason(lin.A, lin.B) is None


def test_lqr_stabilises_the_linear_model(functions_factory):
    import control

    fns = functions_factory(rotation="exact", inputs="speed", frame="plus")
    lin = linearize(fns, solve_hover(fns), dt=0.01)
    Q, R = np.eye(12), 1e-4 * np.eye(4)
    K, *_ = control.lqr(lin.A, lin.B, Q, R)
    assert np.max(np.linalg.eigvals(lin.A - lin.B @ K).real) < 0
    P = scipy.linalg.solve_discrete_are(lin.Ad, lin.Bd, Q, R)
    Kd = np.linalg.solve(R + lin.Bd.T @ P @ lin.Bd, lin.Bd.T @ P @ lin.Ad)
    assert np.max(np.abs(np.linalg.eigvals(lin.Ad - lin.Bd @ Kd))) < 1


def test_linearize_cli_json_and_save(tmp_path, capsys):
    npz, mat = tmp_path / "lin.npz", tmp_path / "lin.mat"
    assert main(["linearize", "--dt", "0.01", "--json", "--save", str(npz)]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in (
        "state_names",
        "input_names",
        "x",
        "u",
        "A",
        "B",
        "eigenvalues",
        "controllability_rank",
        "max_stable_dt",
        "dt",
        "Ad",
        "Bd",
    ):
        assert key in out
    assert np.array(out["A"]).shape == (12, 12) and np.array(out["Bd"]).shape == (12, 4)
    saved = np.load(npz)
    np.testing.assert_array_equal(saved["A"], np.array(out["A"]))
    assert list(saved["state_names"]) == out["state_names"]
    assert main(["linearize", "--save", str(mat)]) == 0
    capsys.readouterr()
    loaded = scipy.io.loadmat(mat)
    np.testing.assert_array_equal(loaded["B"], np.array(out["B"]))


def test_linearize_warns_when_dt_exceeds_rk4_limit(tmp_path, capsys, paper_params):
    path = tmp_path / "v.toml"
    path.write_text(preset_path().read_text().replace('inputs = "speed"', 'inputs = "voltage"'))
    assert main(["linearize", "--params", str(path), "--dt", "0.01", "--json"]) == 0
    captured = capsys.readouterr()
    # Hand: the fastest mode is each motor's, lambda = 2 d Omega_h / J + Kt Ke / (R J); RK4's
    # real-axis limit is 2.785293563405282 / lambda.
    p = paper_params
    omega_h = math.sqrt(p["m"] * p["g"] / (4 * p.b))
    lam = 2 * p.d * omega_h / p.J_rot + p["Kt"] * p["Ke"] / (p["R"] * p.J_rot)
    limit = 2.785293563405282 / lam
    assert json.loads(captured.out)["max_stable_dt"] == pytest.approx(limit, rel=1e-10)
    assert f"exceeds the largest stable RK4 step {limit:.4g}" in captured.err


def test_cli_trim_prints_the_quaternion_in_that_form(tmp_path, capsys):
    """The quaternion form's trim text has the attitude state: at yaw 30 deg the yaw quaternion
    (cos 15 deg, 0, 0, sin 15 deg), by hand; the Euler forms print no quaternion."""
    from quadgen.model.presets import preset_path
    from quadgen.sims.cli import main

    path = tmp_path / "q.toml"
    path.write_text(preset_path().read_text().replace('rotation = "paper"', 'rotation = "quaternion"', 1))
    assert main(["trim", "--params", str(path), "--yaw", "30"]) == 0
    out = capsys.readouterr().out
    expect = f"attitude quaternion: qw = {math.cos(math.radians(15)):.9g}, qx = 0, qy = 0, qz = {math.sin(math.radians(15)):.9g}"
    assert expect in out
    assert main(["trim", "--yaw", "30"]) == 0 and "quaternion" not in capsys.readouterr().out


@pytest.mark.slow
def test_cli_trim_prints_the_attitude_of_a_hover_in_wind_without_rounding_noise(tmp_path, capsys):
    """The aero preset in a 3 m/s wind along x hovers pitched into it: the text gives roll, pitch
    and yaw (it gave only the quaternion; the pitch was in --json alone), the pitch equal to the
    JSON's, and the roll and yaw of a wind along x print as 0, not as 1e-29 deg of rounding."""
    from quadgen.model.presets import preset_path
    from quadgen.sims.cli import main

    text = preset_path("aero").read_text()
    assert "wind = [0.0, 0.0, 0.0]" in text
    path = tmp_path / "wind.toml"
    path.write_text(text.replace("wind = [0.0, 0.0, 0.0]", "wind = [3.0, 0.0, 0.0]", 1))
    args = ["trim", "--params", str(path)]
    assert main([*args, "--json"]) == 0
    roll, pitch, yaw = json.loads(capsys.readouterr().out)["euler_deg"]
    assert abs(pitch) > 1 and abs(roll) < 1e-9 and abs(yaw) < 1e-9
    assert main(args) == 0
    line = next(ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("  attitude: "))
    assert line.startswith(f"  attitude: roll 0 deg, pitch {pitch:.6g} deg, yaw 0 deg;"), line


def test_zoh_of_a_chain_and_a_decay_is_the_closed_form_with_exact_zeros():
    """A double integrator beside a decoupled lag: Ad = [[1, dt, 0], [0, 1, 0], [0, 0, e^-dt]],
    Bd = [dt^2/2, dt, 1 - e^-dt]; the entries no path reaches are 0 exactly, at any dt."""
    from quadgen.codegen.linearize import zoh_discretize

    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    B = np.array([[0.0], [1.0], [1.0]])
    for dt in (0.01, 1.0, 1e3):
        Ad, Bd = zoh_discretize(A, B, dt)
        want = np.array([[1.0, dt, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, math.exp(-dt)]])
        np.testing.assert_allclose(Ad, want, rtol=1e-12, atol=0)
        np.testing.assert_allclose(Bd.ravel(), [dt**2 / 2, dt, -math.expm1(-dt)], rtol=1e-12)
        assert Ad[0, 2] == Ad[2, 0] == Ad[2, 1] == Ad[1, 0] == 0.0


def test_a_step_too_long_for_a_discrete_model_warns_and_keeps_structural_zeros(functions_factory):
    """linearize dt = 1e9 s (accepted silently, with Ad[x, phi] = -127.7 where no coupling exists):
    the uncoupled entries are 0 and a warning says why the model is not usable; 0.01 s is quiet."""
    fns = functions_factory(rotation="paper", inputs="speed", frame="plus", inductance=False)
    trim = solve_hover(fns)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        short = linearize(fns, trim, 0.01)
    names = list(short.state_names)
    with pytest.warns(QuadgenWarning, match=r"dt = 1e\+09 s: the discrete model's entries reach"):
        long = linearize(fns, trim, 1e9)
    assert long.Ad[names.index("x"), names.index("phi")] == 0.0
    assert long.Ad[names.index("y"), names.index("theta")] == 0.0
    assert short.Ad[names.index("x"), names.index("theta")] > 0  # x is reached from theta (g theta)


def test_a_trim_request_that_is_not_finite_is_one_clear_error(functions_factory):
    """solve_hover(velocity=(nan, 0, 0)) raised a bare numpy error."""
    from quadgen.model.errors import QuadgenError

    fns = functions_factory(rotation="paper", inputs="speed", frame="plus", inductance=False)
    with pytest.raises(QuadgenError, match=r"trim velocity \(nan, 0.0, 0.0\): must be finite numbers"):
        solve_hover(fns, velocity=(float("nan"), 0.0, 0.0))
    with pytest.raises(QuadgenError, match=r"trim yaw \(inf,\): must be finite"):
        solve_trim(fns, yaw=float("inf"))


def test_rounding_in_a_trim_is_written_zero(tmp_path):
    """The aero preset hovering in a wind along x has qx = qz = 0 exactly (the wind has no y part);
    the solver left -2e-27 and -9e-29 there, which reached the C arrays as data.  Entries below
    double epsilon times the largest are 0, and the residual still meets the tolerance."""
    from quadgen.codegen.functions import build_functions
    from quadgen.model.parameters import load_parameters
    from quadgen.model.quadrotor import build_model

    params = load_parameters("aero").replace(wind=[3.0, 0.0, 0.0])
    trim = solve_hover(build_functions(build_model(params)))
    q = dict(zip(trim.state_names, trim.x))
    assert q["qx"] == 0.0 and q["qz"] == 0.0 and q["qy"] < -0.01  # pitched into the wind
    assert trim.residual <= RESIDUAL_TOLERANCE


def test_a_kkt_system_singular_only_at_its_start_is_not_singular():
    """_singular refuses a Newton start only where the Jacobian stays singular beside it: a flat
    point of the guess (a rotor stopped at Omega = 0, where thrust ~ Omega^2 has no slope) is
    singular at the point alone, and Newton's method moves on from it; two balances that the
    unknowns move only together are singular everywhere."""
    import casadi as ca

    from quadgen.codegen.trim import _singular

    w, v = ca.SX.sym("w", 2), ca.SX.sym("v", 1)
    flat = ca.Function("flat", [w, v], [ca.vertcat(w[0] ** 2 - v, w[1] - 1)])  # Jacobian diag(2 w0, 1)
    together = ca.Function("together", [w, v], [ca.vertcat(w[0] + w[1] - v, 2 * (w[0] + w[1]))])
    start = np.array([0.0, 1.0])
    assert np.linalg.matrix_rank(np.array(ca.Function("j", [w, v], [ca.jacobian(flat(w, v), w)])(start, 1.0))) == 1
    assert not _singular(flat, start, 1.0)
    assert _singular(together, start, 1.0) and _singular(together, np.array([0.3, 0.7]), 1.0)
    assert not _singular(flat, np.array([0.5, 1.0]), 1.0)
