"""Commanded rotor speeds with a first-order lag (``inputs = "speed_command"``, docs/conventions.md
"Rotor-speed lag"): the lag against its closed form, the default tau against the motor, the
trim and the linearisation, and the errors of a bad ``[motor] tau``."""

import math

import numpy as np
import pytest

from helpers import write_params
from quadgen.codegen.linearize import linearize
from quadgen.codegen.trim import RESIDUAL_TOLERANCE, solve_hover
from quadgen.model import load_parameters
from quadgen.model.errors import ParameterError
from quadgen.model.input_modes import SpeedCommandMode, SpeedMode
from quadgen.model.motor import steady_speed, steady_state
from quadgen.model.parameters import preset_path
from quadgen.model.signals import SignalKind

EPS = np.finfo(float).eps


def _hand_tau(p) -> float:
    """tau = J_rot / (Kt Ke / R + 2 d Omega_h), Omega_h = sqrt(m g / (4 b)), by hand from the values."""
    omega_h = math.sqrt(p["m"] * p["g"] / (4 * p.b))
    return (p["Jr"] + p["J"]) / (p["Kt"] * p["Ke"] / p["R"] + 2 * p.d * omega_h)


def test_default_tau_is_the_motor_time_constant_at_hover(paper_params, functions_factory):
    p = paper_params
    assert p["tau"] == pytest.approx(_hand_tau(p), rel=1e-14) and p.computed == ("tau", "full_speed")
    # The voltage model (no inductance) linearised at hover: each motor a pole at -1/tau.
    volt = functions_factory(rotation="paper", inputs="voltage", frame="plus", inductance=False)
    lin = linearize(volt, solve_hover(volt))
    poles = np.sort(lin.eigenvalues.real[lin.eigenvalues.real < 0])
    np.testing.assert_allclose(poles, np.full(4, -1 / p["tau"]), rtol=1e-10)
    # Computed again from the new values after a replace that does not set it; kept where set.
    heavy = p.replace(m=1.0)
    assert heavy["tau"] == pytest.approx(_hand_tau(heavy), rel=1e-14) and heavy["tau"] != p["tau"]
    given = p.replace(tau="10 ms")
    assert given["tau"] == 0.01 and given.computed == ("full_speed",) and given.replace(m=1.0)["tau"] == 0.01
    assert "tau" not in dict(heavy.changes) and dict(given.changes)["tau"] == 0.01


def test_a_file_may_set_tau(tmp_path):
    text = preset_path().read_text().replace("[motor]", '[motor]\ntau = "25 ms"')
    p = load_parameters(write_params(tmp_path, text))
    assert p["tau"] == pytest.approx(0.025, rel=1e-15) and p.computed == ("full_speed",)


@pytest.mark.parametrize(
    "value, message",
    [
        ("0", r"motor\.tau = 0: must be > 0"),
        ("-0.01", r"motor\.tau = -0\.01: must be > 0"),
        ("nan", r"motor\.tau = nan: must be finite"),
        ('"3 kg"', r'motor\.tau = "3 kg": unit of the wrong dimension: kilogram cannot be converted to \[s\]'),
        ('"0.02"', r'motor\.tau = "0\.02": no unit was given'),
    ],
)
def test_bad_tau_is_a_one_line_error(tmp_path, value, message):
    text = preset_path().read_text().replace("[motor]", f"[motor]\ntau = {value}")
    text = text.replace('inputs = "speed"', 'inputs = "speed_command"')
    path = write_params(tmp_path, text)
    with pytest.raises(ParameterError, match=message) as info:
        load_parameters(path)
    assert "\n" not in str(info.value) and str(path) in str(info.value)


def test_speed_command_needs_a_rotating_inertia_or_a_given_tau(paper_params):
    with pytest.raises(
        ParameterError, match=r"J_rot = motor.Jr \+ propeller.J = 0 .* model\.inputs = \"speed_command\".*give tau"
    ):
        paper_params.replace(inputs="speed_command", Jr=0.0, J=0.0)
    lagged = paper_params.replace(inputs="speed_command", Jr=0.0, J=0.0, tau=0.02)
    assert lagged.J_rot == 0.0 and lagged["tau"] == 0.02


@pytest.mark.parametrize("rotation", ["paper", "exact"])
def test_rotor_speed_step_response_is_a_first_order_lag(functions_factory, rotation):
    """From rest, commands W: Omega(t) = W (1 - exp(-t/tau)).  The rotor rows are linear and
    decoupled, so the CasADi RK4 step gives exactly W (1 - R(-dt/tau)^k), R the RK4 factor, up to
    rounding; its distance to the continuous form is RK4's own, max_k |R^k - exp(-k dt/tau)|."""
    fns = functions_factory(rotation=rotation, inputs="speed_command", frame="x")
    model, tau = fns.model, fns.model.params["tau"]
    u = np.array([300.0, 500.0, 700.0, 400.0])
    speeds = list(model.state_indices(SignalKind.ROTOR_SPEED))
    dt, n = tau / 20, 200
    z = -dt / tau
    factor = 1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24
    x = np.zeros(model.nx)
    worst_discrete = worst_exact = 0.0
    for k in range(1, n + 1):
        x = np.array(fns.step(x, u, dt)).ravel()
        worst_discrete = max(worst_discrete, np.max(np.abs(x[speeds] - u * (1 - factor**k))))
        worst_exact = max(worst_exact, np.max(np.abs(x[speeds] - u * (1 - math.exp(-k * dt / tau)))))
    assert worst_discrete < 8 * n * EPS * u.max()
    bound = max(abs(factor**k - math.exp(-k * dt / tau)) for k in range(n + 1)) * u.max()
    assert worst_exact < 1.01 * bound + 8 * n * EPS * u.max()
    # One time constant in: 1 - 1/e of the command, to RK4's error at dt = tau/20.
    assert np.all(np.abs(u * (1 - factor**20) - u * (1 - math.exp(-1))) < bound + 1e-9)


@pytest.mark.parametrize("frame", ["plus", "x"])
@pytest.mark.parametrize("rotation", ["paper", "exact"])
def test_hover_trim_and_linearisation(functions_factory, rotation, frame):
    fns = functions_factory(rotation=rotation, inputs="speed_command", frame=frame)
    model, p = fns.model, fns.model.params
    trim = solve_hover(fns)
    assert trim.residual < RESIDUAL_TOLERANCE
    omega_h = math.sqrt(p["m"] * p["g"] / (4 * p.b))
    speeds = list(model.state_indices(SignalKind.ROTOR_SPEED))
    np.testing.assert_allclose(trim.x[speeds], omega_h, rtol=1e-12)
    np.testing.assert_allclose(trim.u, omega_h, rtol=1e-12)  # in steady state a rotor turns at its command
    for r in trim.rotors:  # the motor is not in the model: its steady state at that speed
        assert (r.voltage, r.current) == pytest.approx(steady_state(p, omega_h), rel=1e-12)
    lin = linearize(fns, trim)
    lag = np.sort(lin.eigenvalues.real[np.abs(lin.eigenvalues) > 1e-9])
    np.testing.assert_allclose(lag, np.full(4, -1 / p["tau"]), rtol=1e-12)
    assert np.all(lin.eigenvalues.imag == 0) and np.sum(np.abs(lin.eigenvalues) <= 1e-9) == 12
    # The lag as the Jacobian gives it, and the spin-up reaction on yaw: -J_rot s_i / (tau Iz) per command.
    S, U = model.state_index, model.input_index
    assert lin.A[S("Omega_3"), S("Omega_3")] == pytest.approx(-1 / p["tau"], rel=1e-14)
    assert lin.B[S("Omega_3"), U("Omega_c_3")] == pytest.approx(1 / p["tau"], rel=1e-14)
    assert lin.B[S("psi_dot"), U("Omega_c_2")] == pytest.approx(-p.J_rot / (p["tau"] * p["Iz"]), rel=1e-12)
    assert lin.B[S("psi_dot"), U("Omega_c_1")] == pytest.approx(p.J_rot / (p["tau"] * p["Iz"]), rel=1e-12)
    assert lin.controllability_rank == 16


def test_the_mode_object(paper_params):
    p = paper_params.replace(inputs="speed_command")
    mode = p.options.mode
    assert mode == SpeedCommandMode() and mode.name == "speed_command"
    assert [s.kind for s in mode.inputs()] == [SignalKind.COMMANDED_SPEED] * 4
    assert [s.name for s in mode.states()] == ["Omega_1", "Omega_2", "Omega_3", "Omega_4"]
    assert all(s.unit == "rad/s" for s in (*mode.inputs(), *mode.states()))
    assert not mode.has_input_stage and not mode.motor_in_model
    assert mode.with_box_limits() == mode and mode.without_motor() == SpeedMode()
    assert mode.options() == {"inputs": "speed_command", "inductance": False} and mode.option_items() == ()
    limits = mode.actuator_limits(p)
    assert limits.u_min == (0.0,) * 4 and limits.u_max == (steady_speed(p, p["V_nom"]),) * 4
    w = math.sqrt(10.0 / (4 * p.b))
    assert mode.thrust_to_input(p, 10.0) == pytest.approx((w,) * 4, rel=1e-15)
    assert mode.steady_states(p, w) == (w,) * 4 and mode.inputs_for_speeds(p, (1.0, 2.0, 3.0, 4.0)) == (1, 2, 3, 4)
    assert "Omega_c_i" in mode.rotor_drive
    assert p.options.text() == "rotation=paper inputs=speed_command frame=plus"
