"""Normalised motor commands (``inputs = "motor_command"``, docs/conventions.md "Motor commands"):
PX4's thrust model T = T_full (f u^2 + (1 - f) u) through the rotor-speed lag, against closed forms
derived by hand; the defaults and the bounds of ``[motor] full_speed`` and ``thrust_model_factor``;
the trim and the linearisation."""

import math

import numpy as np
import pytest

from helpers import write_params
from quadgen.codegen.functions import check_parameter_vector
from quadgen.codegen.linearize import linearize
from quadgen.codegen.trim import RESIDUAL_TOLERANCE, solve_hover
from quadgen.model import load_parameters
from quadgen.model.errors import ParameterError, QuadgenError
from quadgen.model.input_modes import MotorCommandMode, SpeedCommandMode, SpeedMode
from quadgen.model.motor import command_for_speed, normalized_thrust
from quadgen.model.parameters import preset_path
from quadgen.model.signals import SignalKind

EPS = np.finfo(float).eps
FACTOR = 0.6  # about a Crazyflie's (docs/how-to/identify.md)


def _hand_omega_max(p) -> float:
    """The steady speed at V_nom by hand: d W^2 + (Kt Ke / R) W - Kt V_nom / R = 0, its positive root."""
    a, b, c = p.d, p["Kt"] * p["Ke"] / p["R"], -p["Kt"] * p["V_nom"] / p["R"]
    return (-b + math.sqrt(b * b - 4 * a * c)) / (2 * a)


def test_full_speed_defaults_to_the_top_speed_and_the_factor_to_one(paper_params):
    p = paper_params
    assert p["full_speed"] == pytest.approx(_hand_omega_max(p), rel=1e-14) and "full_speed" in p.computed
    assert p["thrust_model_factor"] == 1.0 and "thrust_model_factor" not in p.computed
    strong = p.replace(V_nom=14.8)  # computed again from the new values, kept where set
    assert strong["full_speed"] == pytest.approx(_hand_omega_max(strong), rel=1e-14)
    assert strong["full_speed"] > p["full_speed"]
    given = p.replace(full_speed=600.0)
    assert given["full_speed"] == 600.0 and given.replace(V_nom=14.8)["full_speed"] == 600.0


def test_a_file_may_set_both(tmp_path):
    text = preset_path().read_text().replace("[motor]", '[motor]\nfull_speed = "4000 rpm"\nthrust_model_factor = 0.6')
    p = load_parameters(write_params(tmp_path, text))
    assert p["full_speed"] == pytest.approx(4000 * 2 * math.pi / 60, rel=1e-15) and p["thrust_model_factor"] == 0.6


@pytest.mark.parametrize(
    "key, value, message",
    [
        ("thrust_model_factor", "1.5", r"motor\.thrust_model_factor = 1\.5: must be <= 1 \("),
        ("thrust_model_factor", "-0.1", r"motor\.thrust_model_factor = -0\.1: must be >= 0 \("),
        ("thrust_model_factor", "nan", r"motor\.thrust_model_factor = nan: must be finite"),
        ("full_speed", "0", r"motor\.full_speed = 0: must be > 0"),
        ("full_speed", '"3 kg"', r'motor\.full_speed = "3 kg": unit of the wrong dimension'),
    ],
)
def test_bad_values_are_one_line_errors(tmp_path, key, value, message):
    text = preset_path().read_text().replace("[motor]", f"[motor]\n{key} = {value}")
    text = text.replace('inputs = "speed"', 'inputs = "motor_command"')
    path = write_params(tmp_path, text)
    with pytest.raises(ParameterError, match=message) as info:
        load_parameters(path)
    assert "\n" not in str(info.value) and str(path) in str(info.value)


def test_the_parameter_vector_checker_keeps_the_factor_in_the_unit_interval(functions_factory):
    fns = functions_factory(rotation="exact", inputs="motor_command", frame="x")
    k = fns.parameter_names.index("thrust_model_factor")
    for value, ok in ((0.0, True), (1.0, True), (0.37, True), (1.0 + 1e-12, False), (-1e-300, False)):
        p = fns.default_parameters.copy()
        p[k] = value
        if ok:
            check_parameter_vector(fns.model, p)
        else:
            with pytest.raises(QuadgenError, match=r"thrust_model_factor = .*: must be in \[0, 1\]"):
                check_parameter_vector(fns.model, p)


@pytest.mark.parametrize("factor", [1.0, FACTOR, 0.0])
def test_rotor_speed_step_response_reaches_the_thrust_model(functions_factory, factor):
    """From rest, commands u: the rotor rows are linear in Omega for fixed u, with the steady speed
    W = Omega_full sqrt(f u^2 + (1 - f) u) (by hand below), so the RK4 step gives exactly
    W (1 - R(-dt/tau)^k), R the RK4 factor; the steady thrust b W^2 is T_full (f u^2 + (1 - f) u)."""
    fns = functions_factory(rotation="exact", inputs="motor_command", frame="x", thrust_model_factor=factor)
    model, p = fns.model, fns.model.params
    tau, full = p["tau"], p["full_speed"]
    u = np.array([0.2, 0.5, 0.9, 1.0])
    steady = full * np.sqrt(factor * u * u + (1 - factor) * u)
    np.testing.assert_allclose(p.b * steady**2, p.b * full**2 * (factor * u**2 + (1 - factor) * u), rtol=4 * EPS)
    speeds = list(model.state_indices(SignalKind.ROTOR_SPEED))
    dt, n = tau / 20, 200
    z = -dt / tau
    rk4 = 1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24
    x = np.zeros(model.nx)
    worst = 0.0
    for k in range(1, n + 1):
        x = np.array(fns.step(x, u, dt)).ravel()
        worst = max(worst, np.max(np.abs(x[speeds] - steady * (1 - rk4**k))))
    assert worst < 8 * n * EPS * full


def test_at_factor_one_the_commands_are_speed_commands_scaled(functions_factory):
    """f = 1: sqrt(u^2) = u for u >= 0, so the model is speed_command's with Omega_c = Omega_full u."""
    cmd = functions_factory(rotation="quaternion", inputs="motor_command", frame="plus")
    spd = functions_factory(rotation="quaternion", inputs="speed_command", frame="plus")
    full = cmd.model.params["full_speed"]
    x0 = solve_hover(spd).x
    rng = np.random.default_rng(7)
    for _ in range(20):
        x = x0 + rng.uniform(-0.3, 0.3, cmd.model.nx) * np.where(x0 > 100, 100, 1)
        u = rng.uniform(0.0, 1.0, 4)
        np.testing.assert_allclose(cmd.dynamics(x, u), spd.dynamics(x, full * u), rtol=1e-14, atol=1e-12)


def test_a_negative_command_gives_no_real_speed(functions_factory):
    fns = functions_factory(rotation="exact", inputs="motor_command", frame="x", thrust_model_factor=FACTOR)
    xdot = np.array(fns.dynamics(np.zeros(fns.model.nx), [-0.1, 0.5, 0.5, 0.5])).ravel()
    assert np.isnan(xdot[fns.model.state_index("Omega_1")])
    assert "negative motor command" in fns.model.mode.negative_input_effect()


@pytest.mark.parametrize("factor", [1.0, FACTOR])
@pytest.mark.parametrize("rotation", ["paper", "exact"])
def test_hover_trim_and_linearisation(functions_factory, rotation, factor):
    """The hover commands solve f u^2 + (1 - f) u = (Omega_h / Omega_full)^2; the Jacobian of the
    lag by hand: dOmega_dot/dOmega = -1/tau, dOmega_dot/du = Omega_full (2 f u + 1 - f) /
    (2 tau sqrt(f u^2 + (1 - f) u))."""
    fns = functions_factory(rotation=rotation, inputs="motor_command", frame="plus", thrust_model_factor=factor)
    model, p = fns.model, fns.model.params
    trim = solve_hover(fns)
    assert trim.residual < RESIDUAL_TOLERANCE
    omega_h = math.sqrt(p["m"] * p["g"] / (4 * p.b))
    full, tau = p["full_speed"], p["tau"]
    np.testing.assert_allclose(trim.x[list(model.state_indices(SignalKind.ROTOR_SPEED))], omega_h, rtol=1e-12)
    u_h = trim.u[0]
    assert factor * u_h**2 + (1 - factor) * u_h == pytest.approx((omega_h / full) ** 2, rel=1e-12)
    np.testing.assert_allclose(trim.u, u_h, rtol=1e-12)
    lin = linearize(fns, trim)
    S, U = model.state_index, model.input_index
    slope = full * (2 * factor * u_h + 1 - factor) / (2 * tau * math.sqrt(factor * u_h**2 + (1 - factor) * u_h))
    assert lin.A[S("Omega_2"), S("Omega_2")] == pytest.approx(-1 / tau, rel=1e-14)
    assert lin.B[S("Omega_2"), U("u_2")] == pytest.approx(slope, rel=1e-12)
    assert lin.B[S("Omega_2"), U("u_1")] == 0.0
    lag = np.sort(lin.eigenvalues.real[np.abs(lin.eigenvalues) > 1e-9])
    np.testing.assert_allclose(lag, np.full(4, -1 / tau), rtol=1e-12)
    assert lin.controllability_rank == 16


def test_command_for_speed_inverts_the_thrust_model():
    """The stable root against the quadratic formula, at f = 0 (linear: u = s) and near 0 and 1."""
    for factor in (0.0, 1e-9, 0.3, FACTOR, 1.0):
        for s in (0.0, 1e-12, 0.04, 0.5, 1.0):
            u = command_for_speed(math.sqrt(s) * 400.0, 400.0, factor)
            assert normalized_thrust(u, factor) == pytest.approx(s, rel=4 * EPS, abs=1e-300)
            if factor > 0.1:
                hand = (-(1 - factor) + math.sqrt((1 - factor) ** 2 + 4 * factor * s)) / (2 * factor)
                assert u == pytest.approx(hand, rel=1e-12, abs=1e-15)
    assert command_for_speed(0.2, 1.0, 0.0) == pytest.approx(0.04, rel=EPS)


def test_the_mode_object(paper_params):
    p = paper_params.replace(inputs="motor_command", thrust_model_factor=FACTOR)
    mode = p.options.mode
    assert mode == MotorCommandMode() and mode.name == "motor_command" and isinstance(mode, SpeedCommandMode)
    assert [s.kind for s in mode.inputs()] == [SignalKind.MOTOR_COMMAND] * 4
    assert [s.name for s in mode.inputs()] == ["u_1", "u_2", "u_3", "u_4"] and all(s.unit == "1" for s in mode.inputs())
    assert [s.name for s in mode.states()] == ["Omega_1", "Omega_2", "Omega_3", "Omega_4"]
    assert not mode.has_input_stage and not mode.motor_in_model
    assert mode.with_box_limits() == mode and mode.without_motor() == SpeedMode()
    limits = mode.actuator_limits(p)
    assert limits.u_min == (0.0,) * 4 and limits.u_max == (1.0,) * 4
    w = math.sqrt(10.0 / (4 * p.b))
    u = mode.thrust_to_input(p, 10.0)[0]
    assert 4 * p.b * p["full_speed"] ** 2 * (FACTOR * u**2 + (1 - FACTOR) * u) == pytest.approx(10.0, rel=1e-14)
    assert mode.steady_states(p, w) == (w,) * 4
    assert p.options.text() == "rotation=paper inputs=motor_command frame=plus"
