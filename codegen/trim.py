"""Hover trim: solve f(x*, u*) = 0 at a given position and yaw; check the actuator limits apart.

Unknowns: roll, pitch, the four inputs and (voltage mode) the rotor speeds and currents;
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

from quadgen.codegen.functions import ModelFunctions
from quadgen.model.errors import QuadgenError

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
    inputs_mode: str

    def as_dict(self) -> dict:
        rotors = []
        for r in self.rotors:
            row = {"index": r.index, "speed_rad_s": r.speed, "speed_rpm": r.speed_rpm, "thrust_N": r.thrust,
                   "drag_torque_Nm": r.drag_torque}
            if self.inputs_mode == "voltage":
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


def steady_speed(params, voltage: float) -> float:
    """Rotor speed [rad/s] where Kt (V - Ke Omega)/R = d Omega^2 (motor against its propeller)."""
    a, b_, c = params.d, params["Kt"] * params["Ke"] / params["R"], -params["Kt"] * voltage / params["R"]
    return (-b_ + math.sqrt(b_ * b_ - 4 * a * c)) / (2 * a)


def steady_voltage(params, speed: float) -> tuple[float, float]:
    """(V [V], i [A]) that hold a rotor at ``speed`` [rad/s]: Kt i = d Omega^2, V = R i + Ke Omega."""
    current = params.d * speed**2 / params["Kt"]
    return params["R"] * current + params["Ke"] * speed, current


def _initial_guess(functions: ModelFunctions, position, yaw) -> tuple[np.ndarray, np.ndarray]:
    model = functions.model
    p = model.params
    omega_h = math.sqrt(p["m"] * p["g"] / (4 * p.b))
    volts, current = steady_voltage(p, omega_h)
    x = np.zeros(model.nx)
    for name, value in zip(("x", "y", "z"), position):
        x[model.state_index(name)] = value
    x[model.state_index("psi")] = yaw
    if p.options.inputs == "wrench":
        u = np.array([p["m"] * p["g"], 0.0, 0.0, 0.0])
    elif p.options.inputs == "speed":
        u = np.full(4, omega_h)
    else:
        u = np.full(4, volts)
        for i in range(1, 5):
            x[model.state_index(f"Omega_{i}")] = omega_h
            if p.options.inductance:
                x[model.state_index(f"i_{i}")] = current
    return x, u


def _row_scales(functions: ModelFunctions) -> np.ndarray:
    model = functions.model
    scale = np.ones(model.nx)
    for i, name in enumerate(model.state_names):
        if name.startswith("Omega_"):
            scale[i] = model.params.J_rot
        elif name.startswith("i_"):
            scale[i] = model.params["L"]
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
    free_states = [model.state_index(n) for n in model.state_names
                   if n in ("phi", "theta") or n.startswith(("Omega_", "i_"))]
    rows = [model.state_index(n) for n in model.state_names
            if n in ("x_dot", "y_dot", "z_dot", "phi_dot", "theta_dot", "psi_dot") or n.startswith(("Omega_", "i_"))]
    scale = _row_scales(functions)

    z = ca.SX.sym("z", len(free_states) + model.nu)
    x_sym = ca.SX(x_guess)
    for k, idx in enumerate(free_states):
        x_sym[idx] = z[k]
    u_sym = z[len(free_states):]
    xdot = functions.dynamics(x_sym, u_sym)
    residual = ca.vertcat(*[xdot[r] * scale[r] for r in rows])
    equations = ca.Function("hover_equations", [z], [residual], ["z"], ["residual"])
    solver = ca.rootfinder("hover", "newton", equations, _NEWTON_OPTIONS)
    if initial_guess is None:
        z0 = np.concatenate([x_guess[free_states], u_guess])
    else:
        z0 = np.concatenate([np.asarray(initial_guess[0], float)[free_states], np.asarray(initial_guess[1], float)])
    z_star = np.array(solver(z0)).ravel()
    iterations = int(solver.stats().get("iter_count", -1))

    x_star = x_guess.copy()
    x_star[free_states] = z_star[: len(free_states)]
    u_star = z_star[len(free_states):]
    full = np.array(functions.dynamics(x_star, u_star)).ravel() * scale
    res = float(np.max(np.abs(full)))
    if not np.isfinite(res) or res > RESIDUAL_TOLERANCE:
        raise QuadgenError(f"{p.source}: hover trim did not converge (residual {res:.3g} > {RESIDUAL_TOLERANCE:g})")

    speeds = np.array(functions.rotor_speeds(x_star, u_star)).ravel()
    rotors = []
    for i, w in enumerate(speeds, start=1):
        if p.options.inputs == "voltage":
            volts = float(u_star[i - 1])
            current = (float(x_star[model.state_index(f"i_{i}")]) if p.options.inductance
                       else (volts - p["Ke"] * w) / p["R"])
        else:
            volts, current = steady_voltage(p, w)
        rotors.append(RotorOperatingPoint(i, float(w), float(w) * RPM_PER_RAD_S, float(p.b * w**2), float(p.d * w**2),
                                          float(volts), float(current), float(volts * current)))
    max_speed = steady_speed(p, p["V_nom"])
    max_thrust = 4 * p.b * max_speed**2
    return TrimResult(model.state_names, model.input_names, x_star, u_star, res, iterations, tuple(rotors),
                      max_speed, max_thrust, max_thrust / (p["m"] * p["g"]), p.options.inputs)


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
