"""Hover trim: solve f(x*, u*) = 0 at a given position and yaw; check the actuator limits apart.

Unknowns: roll, pitch (quaternion form: the tilt of q from the yaw quaternion), the four inputs
and (voltage mode) the rotor speeds and currents;
fixed: position, yaw, and every velocity and rate (zero).  CasADi's Newton rootfinder solves
the square system, started from the physics-based guess (level attitude, each rotor carrying
a quarter of the weight, the motor in steady state).

The residual is reported in the units of the equations solved: accelerations [m/s^2, rad/s^2],
the rotor torque balance J_rot dOmega/dt [N m] and the winding voltage balance L di/dt [V].
Scaling the motor rows by J_rot and L keeps the residual at the rounding level of the terms
balanced (J_rot = 2.8e-7 kg m^2 would otherwise magnify it to ~1e-11 rad/s^2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from quadgen.codegen.functions import ModelFunctions, quaternion_product_ca
from quadgen.model.errors import QuadgenError
from quadgen.model.input_modes import InputMode
from quadgen.model.motor import steady_speed, steady_state
from quadgen.model.signals import SignalKind

__all__ = ["InfeasibleHover", "RotorOperatingPoint", "TrimResult", "limit_violation", "solve_hover", "solve_trim",
           "steady_speed", "steady_voltage"]

RPM_PER_RAD_S = 60.0 / (2.0 * math.pi)
RESIDUAL_TOLERANCE = 1e-12
_NEWTON_OPTIONS = {"abstol": 1e-14, "abstolStep": 1e-15, "max_iter": 50}


class InfeasibleHover(QuadgenError):
    """The vehicle cannot hover within its actuator limits."""


@dataclass(frozen=True)
class RotorOperatingPoint:
    """One rotor at trim; voltage, current and power from the motor's steady state."""

    index: int
    speed: float  # [rad/s]
    speed_rpm: float  # [rpm]
    thrust: float  # [N]
    drag_torque: float  # [N m]
    voltage: float  # [V]
    current: float  # [A]
    electrical_power: float  # [W]


@dataclass(frozen=True)
class TrimResult:
    """The hover operating point and its report."""

    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    x: np.ndarray
    u: np.ndarray
    residual: float  # max |scaled f| (see module docstring)
    iterations: int
    rotors: tuple[RotorOperatingPoint, ...]
    max_speed: float  # [rad/s] steady speed at V_nom against the propeller drag
    max_thrust: float  # [N] total at max_speed
    thrust_to_weight: float
    mode: InputMode

    @property
    def inputs_mode(self) -> str:
        """The ``[model] inputs`` of the trim (``mode.name``)."""
        return self.mode.name

    def as_dict(self) -> dict:
        rotors = []
        for r in self.rotors:
            row = {"index": r.index, "speed_rad_s": r.speed, "speed_rpm": r.speed_rpm, "thrust_N": r.thrust,
                   "drag_torque_Nm": r.drag_torque}
            if self.mode.motor_in_model:
                row.update(voltage_V=r.voltage, current_A=r.current, electrical_power_W=r.electrical_power)
            else:
                row.update(steady_state_voltage_V=r.voltage, steady_state_current_A=r.current,
                           steady_state_electrical_power_W=r.electrical_power)
            rotors.append(row)
        return {
            "state_names": list(self.state_names), "input_names": list(self.input_names),
            "x": self.x.tolist(), "u": self.u.tolist(), "residual": self.residual,
            "iterations": self.iterations, "rotors": rotors,
            "max_speed_rad_s": self.max_speed, "max_thrust": self.max_thrust,
            "thrust_to_weight": self.thrust_to_weight,
        }


def steady_voltage(params, speed: float) -> tuple[float, float]:
    """(V [V], i [A]) that hold a rotor at ``speed`` [rad/s]: :func:`quadgen.model.motor.steady_state`."""
    return steady_state(params, speed)


def _initial_guess(functions: ModelFunctions, position, yaw) -> tuple[np.ndarray, np.ndarray]:
    """Level, at ``position`` [m] and ``yaw`` [rad], each rotor carrying a quarter of the weight,
    the mode's states (motor) in steady state at that speed."""
    model = functions.model
    p = model.params
    weight = p["m"] * p["g"]
    omega_h = math.sqrt(weight / (4 * p.b))
    x = np.zeros(model.nx)
    for axis, value in zip("xyz", position):
        x[model.state_index_of(SignalKind.POSITION, axis=axis)] = value
    if model.state_indices(SignalKind.ATTITUDE_QUATERNION):  # the yaw quaternion (cos(psi/2), 0, 0, sin(psi/2))
        x[list(model.state_indices(SignalKind.ATTITUDE_QUATERNION))] = [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
    else:
        x[model.state_index_of(SignalKind.ANGLE, axis="z")] = yaw
    x[list(model.mode_state_indices)] = model.mode.steady_states(p, omega_h)
    return x, np.array(model.mode.thrust_to_input(p, weight), dtype=float)


# The equation of each kind of motor state, scaled to its physical balance (module docstring).
_ROW_SCALES = {SignalKind.ROTOR_SPEED: lambda p: p.J_rot, SignalKind.CURRENT: lambda p: p["L"]}


def _row_scales(functions: ModelFunctions) -> np.ndarray:
    """Per state: J_rot for rotor speeds (J_rot dOmega/dt [N m]), L for currents (L di/dt [V]), else 1."""
    model = functions.model
    scale = np.ones(model.nx)
    for i in model.mode_state_indices:
        scale[i] = _ROW_SCALES[model.states[i].kind](model.params)
    return scale


def solve_trim(functions: ModelFunctions, position=(0.0, 0.0, 0.0), yaw: float = 0.0,
               initial_guess: tuple[np.ndarray, np.ndarray] | None = None) -> TrimResult:
    """Solve the hover trim f(x*, u*) = 0, whatever the actuator limits.

    The equilibrium exists mathematically for any mass: it may need more than V_nom or a speed
    above the no-load speed (see :func:`limit_violation`; :func:`solve_hover` checks both).

    Parameters
    ----------
    position : (x, y, z) [m]
    yaw : psi [rad]
    initial_guess : (x, u), optional
        Replaces the physics-based guess for the free unknowns (roll, pitch, inputs, motor
        states); position, yaw and the zero rates are still imposed.

    Raises
    ------
    QuadgenError
        If the rootfinder does not reach the residual tolerance.
    """
    model = functions.model
    p = model.params
    x_guess, u_guess = _initial_guess(functions, position, yaw)
    # Unknowns: roll, pitch and the mode's states; equations: every rate of the rigid body and
    # the mode's states (the positions and yaw are fixed, so their rows are the velocities').
    # In the quaternion form the attitude unknowns are the tilt (a, b) of
    # q = q_yaw (1, a, b, 0) / |(1, a, b, 0)|, smooth at level (a = b = 0).
    mode_states = list(model.mode_state_indices)
    quaternion = list(model.state_indices(SignalKind.ATTITUDE_QUATERNION))
    n_tilt = 2 if quaternion else 0
    free_states = sorted([*([] if quaternion else [model.state_index_of(SignalKind.ANGLE, axis="x"),
                                                    model.state_index_of(SignalKind.ANGLE, axis="y")]), *mode_states])
    rows = sorted([*model.state_indices(SignalKind.VELOCITY, SignalKind.ANGLE_RATE, SignalKind.BODY_RATE),
                   *mode_states])
    scale = _row_scales(functions)
    q_yaw = np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])

    def tilted(a, b):
        q = quaternion_product_ca(q_yaw, ca.vertcat(1, a, b, 0))
        return q / ca.sqrt(1 + a * a + b * b)

    z = ca.SX.sym("z", n_tilt + len(free_states) + model.nu)
    x_sym = ca.SX(x_guess)
    for k, idx in enumerate(free_states):
        x_sym[idx] = z[n_tilt + k]
    if quaternion:
        q_sym = tilted(z[0], z[1])
        for k, idx in enumerate(quaternion):
            x_sym[idx] = q_sym[k]
    u_sym = z[n_tilt + len(free_states):]
    xdot = functions.dynamics(x_sym, u_sym)
    residual = ca.vertcat(*[xdot[r] * scale[r] for r in rows])
    equations = ca.Function("hover_equations", [z], [residual], ["z"], ["residual"])
    solver = ca.rootfinder("hover", "newton", equations, _NEWTON_OPTIONS)
    tilt0 = np.zeros(n_tilt)
    if initial_guess is None:
        z0 = np.concatenate([tilt0, x_guess[free_states], u_guess])
    else:
        x_given = np.asarray(initial_guess[0], float)
        if quaternion:  # (a, b) of the given q: q_yaw* q = (w, w a, w b, .)
            rel = np.array(quaternion_product_ca(q_yaw * [1, -1, -1, -1], x_given[quaternion])).ravel()
            tilt0 = rel[1:3] / rel[0]
        z0 = np.concatenate([tilt0, x_given[free_states], np.asarray(initial_guess[1], float)])
    z_star = np.array(solver(z0)).ravel()
    iterations = int(solver.stats().get("iter_count", -1))

    x_star = x_guess.copy()
    x_star[free_states] = z_star[n_tilt: n_tilt + len(free_states)]
    if quaternion:
        x_star[quaternion] = np.array(tilted(z_star[0], z_star[1])).ravel()
    u_star = z_star[n_tilt + len(free_states):]
    full = np.array(functions.dynamics(x_star, u_star)).ravel() * scale
    res = float(np.max(np.abs(full)))
    if not np.isfinite(res) or res > RESIDUAL_TOLERANCE:
        raise QuadgenError(f"{p.source}: hover trim did not converge (residual {res:.3g} > {RESIDUAL_TOLERANCE:g})")

    speeds = np.array(functions.rotor_speeds(x_star, u_star)).ravel()
    rotors = []
    for i, w in enumerate(speeds, start=1):
        volts, current = model.mode.rotor_electrics(model, x_star, u_star, i, float(w))
        rotors.append(RotorOperatingPoint(i, float(w), float(w) * RPM_PER_RAD_S, float(p.b * w**2), float(p.d * w**2),
                                          float(volts), float(current), float(volts * current)))
    max_speed = steady_speed(p, p["V_nom"])
    max_thrust = 4 * p.b * max_speed**2
    return TrimResult(model.state_names, model.input_names, x_star, u_star, res, iterations, tuple(rotors),
                      max_speed, max_thrust, max_thrust / (p["m"] * p["g"]), model.mode)


def limit_violation(params, trim: TrimResult) -> str | None:
    """Why the trim is beyond the actuator limits (the voltage or speed it needs), or None.

    A motor needing more than V_nom, or a rotor above the no-load speed, cannot hold the trim.
    """
    p = params
    for r in trim.rotors:
        if r.voltage > p["V_nom"]:
            return (f"hover needs {r.voltage:.4g} V on motor {r.index} (speed {r.speed:.5g} rad/s, "
                    f"thrust {r.thrust:.4g} N), more than motor.V_nom = {p['V_nom']:g} V")
        if r.speed > p["no_load_speed"]:
            return (f"hover needs rotor {r.index} at {r.speed:.5g} rad/s, more than "
                    f"motor.no_load_speed = {p['no_load_speed']:.5g} rad/s")
    return None


def solve_hover(functions: ModelFunctions, position=(0.0, 0.0, 0.0), yaw: float = 0.0,
                initial_guess: tuple[np.ndarray, np.ndarray] | None = None) -> TrimResult:
    """Solve the hover trim (:func:`solve_trim`) and check the actuator limits.

    Raises
    ------
    InfeasibleHover
        If hover needs more than V_nom or a speed above the no-load speed.
    QuadgenError
        If the rootfinder does not reach the residual tolerance.
    """
    trim = solve_trim(functions, position, yaw, initial_guess)
    reason = limit_violation(functions.model.params, trim)
    if reason is not None:
        raise InfeasibleHover(f"{functions.model.params.source}: {reason}")
    return trim
