"""Signals and input modes as data: kinds, axes and rotors of every signal; each mode's limits,
thrust conversion, steady state and validation against closed forms."""

import math

import numpy as np
import pytest

from helpers import ALL_CONFIGURATIONS, sweep
from quadgen.model.errors import ParameterError
from quadgen.model.input_modes import INPUT_MODES, SpeedMode, VoltageMode, WrenchMode
from quadgen.model.motor import steady_speed
from quadgen.model.parameters import FRAMES, OPTION_CHOICES, ROTATIONS, load_parameters
from quadgen.model.signals import Signal, SignalKind

# The unit of each kind, as docs/conventions.md states it (written here by hand, not read from the code).
UNIT_OF_KIND = {
    SignalKind.POSITION: "m",
    SignalKind.VELOCITY: "m/s",
    SignalKind.ANGLE: "rad",
    SignalKind.ANGLE_RATE: "rad/s",
    SignalKind.ROTOR_SPEED: "rad/s",
    SignalKind.CURRENT: "A",
    SignalKind.THRUST: "N",
    SignalKind.MOMENT: "N*m",
    SignalKind.VOLTAGE: "V",
    SignalKind.COMMANDED_SPEED: "rad/s",
    SignalKind.MOTOR_COMMAND: "1",
    SignalKind.BODY_RATE: "rad/s",
    SignalKind.ATTITUDE_QUATERNION: "1",
}
# docs/conventions.md "State vector": name -> (kind, axis) of the rigid body's states.
DOCUMENTED_STATES = {
    "x": (SignalKind.POSITION, "x"),
    "x_dot": (SignalKind.VELOCITY, "x"),
    "y": (SignalKind.POSITION, "y"),
    "y_dot": (SignalKind.VELOCITY, "y"),
    "z": (SignalKind.POSITION, "z"),
    "z_dot": (SignalKind.VELOCITY, "z"),
    "phi": (SignalKind.ANGLE, "x"),
    "phi_dot": (SignalKind.ANGLE_RATE, "x"),
    "theta": (SignalKind.ANGLE, "y"),
    "theta_dot": (SignalKind.ANGLE_RATE, "y"),
    "psi": (SignalKind.ANGLE, "z"),
    "psi_dot": (SignalKind.ANGLE_RATE, "z"),
}
# docs/conventions.md "Quaternion attitude": the rigid body's states of the quaternion form.
DOCUMENTED_QUATERNION_STATES = {
    **{k: v for k, v in DOCUMENTED_STATES.items() if v[0] in (SignalKind.POSITION, SignalKind.VELOCITY)},
    **{f"q{a}": (SignalKind.ATTITUDE_QUATERNION, a) for a in "wxyz"},
    **{f"omega_{a}": (SignalKind.BODY_RATE, a) for a in "xyz"},
}


@pytest.mark.parametrize("config", sweep(ALL_CONFIGURATIONS))
def test_every_signal_has_kind_unit_axis_and_rotor(model_factory, config):
    model = model_factory(**config)
    for s in (*model.states, *model.inputs):
        assert s.unit == UNIT_OF_KIND[s.kind], s
        has_rotor = s.kind in (
            SignalKind.ROTOR_SPEED,
            SignalKind.CURRENT,
            SignalKind.VOLTAGE,
            SignalKind.COMMANDED_SPEED,
            SignalKind.MOTOR_COMMAND,
        )
        assert (s.rotor is not None) == has_rotor and (s.axis is None) == has_rotor, s
        if has_rotor:
            assert s.name.endswith(f"_{s.rotor}")
    documented = DOCUMENTED_QUATERNION_STATES if config["rotation"] == "quaternion" else DOCUMENTED_STATES
    assert model.state_names[: len(documented)] == tuple(documented)
    for name, (kind, axis) in documented.items():
        assert model.state_index_of(kind, axis=axis) == model.state_index(name)
    # The mode's states follow the rigid body's and are the ones it declares.
    assert [model.states[i] for i in model.mode_state_indices] == list(model.mode.states())
    assert model.inputs == model.mode.inputs() and model.x[0] == model.states[0].symbol


def test_lookups_by_kind_find_exactly_one_or_say_why(model_factory):
    model = model_factory(rotation="paper", inputs="voltage", frame="plus", inductance=True)
    assert model.state_names[model.state_index_of(SignalKind.CURRENT, rotor=3)] == "i_3"
    assert model.input_names[model.input_index_of(SignalKind.VOLTAGE, rotor=2)] == "V_2"
    assert [model.state_names[i] for i in model.state_indices(SignalKind.ROTOR_SPEED)] == [
        "Omega_1",
        "Omega_2",
        "Omega_3",
        "Omega_4",
    ]
    assert [s.name for s in model.states_of_kind(SignalKind.ANGLE)] == ["phi", "theta", "psi"]
    with pytest.raises(KeyError, match="not exactly one state of kind position .found: x, y, z"):
        model.state_index_of(SignalKind.POSITION)
    speed = model_factory(rotation="paper", inputs="speed", frame="plus")
    assert speed.state_indices(SignalKind.ROTOR_SPEED) == () and speed.mode_state_indices == ()
    with pytest.raises(KeyError, match="rotor speed, rotor 5 .found: none"):
        speed.input_index_of(SignalKind.ROTOR_SPEED, rotor=5)
    with pytest.raises(ValueError, match="axis 'w'"):
        Signal("w", "m", "bad", SignalKind.POSITION, axis="w")


@pytest.mark.parametrize("config", sweep(ALL_CONFIGURATIONS))
def test_thrust_to_input_and_steady_states_hold_that_thrust(functions_factory, config):
    """At level attitude, with the mode's states in steady state at Omega = sqrt(T / 4b), the
    inputs for a total thrust T give z'' = T/m - g (eq. 11), no angular acceleration, and no
    change of the motor states."""
    fns = functions_factory(**config)
    model = fns.model
    p = model.params
    thrust = 12.5  # [N], within every mode's limits on the paper's vehicle
    u = model.mode.thrust_to_input(p, thrust)
    x = model.with_attitude(np.zeros(model.nx), 0.0, 0.0, 0.0)
    x[list(model.mode_state_indices)] = model.mode.steady_states(p, math.sqrt(thrust / (4 * p.b)))
    xdot = np.array(fns.dynamics(x, u)).ravel()
    ivz = model.state_index_of(SignalKind.VELOCITY, axis="z")
    assert xdot[ivz] == pytest.approx(thrust / p["m"] - p["g"], rel=1e-12)
    rates = model.state_indices(SignalKind.ANGLE_RATE, SignalKind.BODY_RATE)
    assert np.max(np.abs(xdot[list(rates)])) < 1e-12
    # Motor rows in the units of their balance, as the trim takes them: J_rot dOmega/dt [N m], L di/dt [V]
    # (speed_command: J_rot (Omega_c - Omega)/tau, the same torque scale).
    scale = {SignalKind.ROTOR_SPEED: p.J_rot, SignalKind.CURRENT: p["L"]}
    for i in model.mode_state_indices:
        assert abs(xdot[i] * scale[model.states[i].kind]) < 1e-12, model.state_names[i]
    with pytest.raises(Exception, match="must be >= 0"):
        model.mode.thrust_to_input(p, -1.0)


def test_actuator_limits_of_each_mode(paper_params):
    p = paper_params
    top = SpeedMode().actuator_limits(p)
    # Omega_max: the motor at V_nom holds it against the propeller, Kt (V - Ke w)/R = d w^2.
    w = top.u_max[0]
    assert p["Kt"] * (p["V_nom"] - p["Ke"] * w) / p["R"] == pytest.approx(p.d * w**2, rel=1e-12)
    assert top.u_min == (0.0,) * 4 and top.u_max == (steady_speed(p, p["V_nom"]),) * 4
    assert VoltageMode(inductance=True).actuator_limits(p).u_max == (p["V_nom"],) * 4
    assert WrenchMode().actuator_limits(p) is None
    assert WrenchMode().with_box_limits() == SpeedMode() and VoltageMode().with_box_limits() == VoltageMode()
    assert VoltageMode(True).without_motor() == SpeedMode() and WrenchMode().without_motor() == WrenchMode()
    # What drives the rotors, as the C header's rotor table says it (names the inputs of the mode).
    for mode in (SpeedMode(), VoltageMode()):
        assert mode.rotor_drive == f"input {mode.inputs()[0].name[:-1]}i"


def test_configuration_text_and_choices_have_one_source(paper_params):
    volt = paper_params.replace(inputs="voltage", inductance=True).options
    assert volt.text() == "rotation=paper inputs=voltage frame=plus inductance=true"
    assert volt.text(", ") == "rotation=paper, inputs=voltage, frame=plus, inductance=true"
    assert paper_params.replace(inputs="wrench").options.text() == "rotation=paper inputs=wrench frame=plus"
    assert OPTION_CHOICES["model.inputs"] == tuple(INPUT_MODES)
    assert tuple(INPUT_MODES) == ("wrench", "speed", "voltage", "speed_command", "body_wrench", "motor_command")
    assert OPTION_CHOICES["model.rotation"] == ROTATIONS and OPTION_CHOICES["model.frame"] == FRAMES
    tilted = load_parameters("tilted-hexa")
    for name in INPUT_MODES:
        base = tilted if INPUT_MODES[name].needs_full_rank else paper_params
        options = base.replace(inputs=name).options
        assert options.mode.name == name and options.mode == INPUT_MODES[name].from_options(options)
        assert base.replace(**options.mode.options()).options == options


def test_the_mode_validates_its_own_rules(paper_params):
    with pytest.raises(ParameterError, match="the winding inductance is modelled only with"):
        paper_params.replace(inputs="speed", inductance=True)
    with pytest.raises(ParameterError, match=r"motor.L.*must be > 0 \[H\] when the inductance is modelled"):
        paper_params.replace(inputs="voltage", inductance=True, L=0.0)
    with pytest.raises(ParameterError, match="J_rot = motor.Jr \\+ propeller.J = 0"):
        paper_params.replace(inputs="voltage", Jr=0.0, J=0.0)
    # J_rot = 0 is valid where the rotor speeds are not states.
    assert paper_params.replace(inputs="speed", Jr=0.0, J=0.0).J_rot == 0.0


def test_each_mode_says_what_a_negative_input_does():
    """The reports of a controller that asked for a negative input read the mode's own words (they
    chose by the unit string "V"): per-rotor commands say why it breaks the model, the wrench
    modes' negative moments are ordinary."""
    from quadgen.model.input_modes import INPUT_MODES

    for name, cls in INPUT_MODES.items():
        mode = cls()
        effect = mode.negative_input_effect()
        per_rotor = all(s.rotor is not None for s in mode.inputs())
        assert (effect is not None) == per_rotor, name
    assert "reverse" in INPUT_MODES["voltage"]().negative_input_effect()
    assert "b Omega^2" in INPUT_MODES["speed_command"]().negative_input_effect()
