"""Normalised motor commands (``inputs = "motor_command"``, docs/conventions.md "Motor commands"):
PX4's thrust model T = T_full (f u^2 + (1 - f) u) through the rotor-speed lag, against closed forms
derived by hand; the defaults and the bounds of ``[motor] full_speed`` and ``thrust_model_factor``;
the trim and the linearisation."""

import dataclasses
import math
import re

import numpy as np
import pytest

from helpers import write_params
from quadgen.codegen import functions
from quadgen.codegen.c_runtime import NonFiniteState
from quadgen.codegen.functions import check_parameter_vector, parameter_rule
from quadgen.codegen.linearize import linearize
from quadgen.codegen.trim import RESIDUAL_TOLERANCE, InfeasibleHover, solve_hover, solve_trim
from quadgen.model import load_parameters
from quadgen.model.display import equations_text
from quadgen.model.errors import ParameterError, QuadgenError
from quadgen.model.input_modes import MotorCommandMode, SpeedCommandMode, SpeedMode
from quadgen.model.motor import command_for_speed, normalized_thrust
from quadgen.model.parameters import SPEC_BY_KEY, preset_path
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


def test_the_parameter_vector_checker_keeps_the_factor_in_the_unit_interval(functions_factory, monkeypatch):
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

    # A key with another upper bound would find no rule: refused, not checked as non-negative only.
    spec = SPEC_BY_KEY["thrust_model_factor"]
    for changed in (dataclasses.replace(spec, maximum=2.0), dataclasses.replace(spec, positive=True)):
        with monkeypatch.context() as m:
            m.setattr(functions, "SPEC_BY_KEY", {**SPEC_BY_KEY, "thrust_model_factor": changed})
            with pytest.raises(QuadgenError, match=r"thrust_model_factor: its range .* has no rule"):
                parameter_rule(fns.model, "thrust_model_factor")
    assert parameter_rule(fns.model, "thrust_model_factor") == "fraction"


@pytest.mark.parametrize("factor", [1.0, FACTOR, 0.0])
def test_rotor_speed_step_response_reaches_the_thrust_model(functions_factory, factor):
    """From rest, commands u: the rotor rows are linear in Omega for fixed u, with the steady speed
    W = Omega_full sqrt(f u^2 + (1 - f) u) (by hand below), so the RK4 step gives exactly
    W (1 - R(-dt/tau)^k), R the RK4 factor, up to rounding: a few ulps of W per step, adding up
    over the n steps (the bound of tests/test_speed_command.py, 8 n eps W)."""
    fns = functions_factory(rotation="exact", inputs="motor_command", frame="x", thrust_model_factor=factor)
    model, p = fns.model, fns.model.params
    tau, full = p["tau"], p["full_speed"]
    u = np.array([0.2, 0.5, 0.9, 1.0])
    steady = full * np.sqrt(factor * u * u + (1 - factor) * u)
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


def test_a_negative_command_gives_no_real_speed(functions_factory, compiled):
    """CasADi's dynamics are NaN, and the C step (the fast lane's motor_command build, its f set to
    0.6 through the runtime parameters) reports the state not finite, P_ERR_NONFINITE."""
    fns = functions_factory(rotation="exact", inputs="motor_command", frame="x", thrust_model_factor=FACTOR)
    xdot = np.array(fns.dynamics(np.zeros(fns.model.nx), [-0.1, 0.5, 0.5, 0.5])).ravel()
    assert np.isnan(xdot[fns.model.state_index("Omega_1")])
    assert "negative motor command" in fns.model.mode.negative_input_effect()
    c_fns, c = compiled(rotation="quaternion", inputs="motor_command", frame="x", inductance=False)
    p = c.params_default.copy()
    p[c_fns.parameter_names.index("thrust_model_factor")] = FACTOR
    x = solve_hover(c_fns).x
    c.step_p(x, [0.1, 0.5, 0.5, 0.5], 1e-3, p)  # within the range: finite
    with pytest.raises(NonFiniteState, match="step_p: the new state is not finite"):
        c.step_p(x, [-0.1, 0.5, 0.5, 0.5], 1e-3, p)


def test_a_hover_beyond_a_full_command_is_refused(functions_factory):
    """Omega_full = 250 rad/s, below the hover's 284.9 rad/s: the trim needs u > 1, beyond the
    commands' range, and the thrust-to-weight counts the full command's speed."""
    fns = functions_factory(rotation="paper", inputs="motor_command", frame="plus", full_speed=250.0)
    with pytest.raises(InfeasibleHover, match=r"hover needs input u_1 = 1\.1\d+, above its limit 1 \(a full command"):
        solve_hover(fns)
    trim = solve_trim(fns)
    p = fns.model.params
    assert trim.max_speed == 250.0 and trim.max_thrust == pytest.approx(4 * p.b * 250.0**2, rel=1e-15)


def test_a_trim_with_a_rotor_at_rest_is_refused_in_one_line(model_factory):
    """The omnicopter's downward rotors rest in its hover: u = 0, where sqrt(f u^2 + (1 - f) u) has
    an infinite slope for f < 1; at f = 1 (a slope Omega_full) the trim converges."""
    from quadgen.codegen.functions import build_functions

    fns = build_functions(
        model_factory(preset="omnicopter", rotation="quaternion", inputs="motor_command", thrust_model_factor=FACTOR)
    )
    with pytest.raises(
        QuadgenError, match="a rotor at rest needs the command 0.*trim this airframe with speed_command"
    ) as info:
        solve_hover(fns)
    assert "\n" not in str(info.value)
    at_one = build_functions(model_factory(preset="omnicopter", rotation="quaternion", inputs="motor_command"))
    assert solve_hover(at_one).residual < RESIDUAL_TOLERANCE


def test_the_lqr_of_motor_commands_is_the_speed_commands_scaled(functions_factory):
    """At f = 1 the command u asks for the speed Omega_full u: B of the commands is B of the speed
    commands times Omega_full exactly, and the studies' input weight is Omega_full^2 times theirs,
    so the discrete LQR gain is theirs over Omega_full (LQR is invariant under input scaling), to
    the Riccati solver's accuracy."""
    from quadgen.sims import lqr_hover
    from quadgen.sims.study_configs import LqrConfig

    gains = {}
    for inputs in ("motor_command", "speed_command"):
        fns = functions_factory(rotation="paper", inputs=inputs, frame="plus")
        lin = linearize(fns, solve_hover(fns), dt=0.01)
        Q, R = lqr_hover.weights(fns.model, LqrConfig(fns.model.params))
        gains[inputs] = lqr_hover.design(lin.Ad, lin.Bd, Q, R)
    full = functions_factory(rotation="paper", inputs="motor_command", frame="plus").model.params["full_speed"]
    scale = np.max(np.abs(gains["speed_command"]))
    np.testing.assert_allclose(gains["motor_command"] * full, gains["speed_command"], rtol=0, atol=1e-8 * scale)


def test_model_json_and_the_header_give_the_commands_range(paper_params):
    from quadgen.codegen.build import _actuator_limits

    p = paper_params.replace(inputs="motor_command")
    limits = _actuator_limits(p)
    assert limits["inputs_min"] == [0.0] * 4 and limits["inputs_max"] == [1.0] * 4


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
    assert command_for_speed(-100.0, 491.0, FACTOR) == 0.0 and command_for_speed(0.0, 491.0, FACTOR) == 0.0
    assert command_for_speed(600.0, 491.0, 1.0) == pytest.approx(
        600.0 / 491.0, rel=EPS
    )  # beyond 1, reported by the trim


def test_the_mode_object(paper_params):
    p = paper_params.replace(inputs="motor_command", thrust_model_factor=FACTOR)
    mode = p.options.mode
    assert mode == MotorCommandMode() and mode.name == "motor_command" and not isinstance(mode, SpeedCommandMode)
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


def test_the_commanded_speeds_are_the_input_stage_once_per_step(built):
    """Omega_c_i = Omega_full sqrt(f u_i^2 + (1 - f) u_i) depends on u alone, so it is the model's
    input stage: the state equations have no input in them, and the C takes one square root per
    rotor and step (the input stage's), where it took one per rotor and RK4 stage.  (The C's
    dynamics, step and Jacobian equal CasADi's, and those equal the hand forms of the tests
    above, through the build's verification.)"""
    result, _ = built(rotation="quaternion", inputs="motor_command", frame="x", inductance=False, real="double")
    model = result.functions.model
    sym = {q.name: q.symbol for q in model.parameters}
    assert [s.name for s in model.stage] == ["Omega_c_1", "Omega_c_2", "Omega_c_3", "Omega_c_4"]
    assert [s.kind for s in model.stage] == [SignalKind.COMMANDED_SPEED] * 4
    assert list(model.stage_exprs) == model.mode.commanded_speeds(sym)
    assert not model.h.free_symbols & set(model.u)
    assert "Input stage (commanded rotor speeds" in equations_text(model)  # quadgen show's heading
    text = (result.out_dir / "quadrotor.c").read_text()

    def body(signature: str) -> str:
        start = text.index(signature)
        return text[start : text.index("\n}\n", start)]

    calls = re.compile(r"= sqrt\(")  # a call, not a constant's comment (/* sqrt(2) */)
    assert len(calls.findall(body("static void quadrotor_input_stage("))) == 4
    assert not calls.findall(body("static inline void quadrotor_state_stage("))
    assert body("int quadrotor_step(").count("quadrotor_input_stage(") == 1
    rk4 = body("static int quadrotor_rk4(")
    assert "input_stage" not in rk4 and rk4.count("quadrotor_state_stage(") == 4
