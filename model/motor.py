"""The BN12 brushless DC motor with its propeller as load (docs/conventions.md, "Motor model", Table III).

Electrical: L di/dt = V - R i - Ke Omega; with the inductance neglected, i = (V - Ke Omega)/R.
Mechanical: J Omega_dot = Kt i - d Omega^2, J the whole rotating inertia of one rotor.
Linearised at a speed Omega_0 without L, the motor is a first-order lag with time constant
J / (Kt Ke / R + 2 d Omega_0) (:func:`time_constant`), the default lag of speed-command inputs.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from quadgen.model.errors import QuadgenError

if TYPE_CHECKING:  # pragma: no cover - annotations only
    import sympy as sp

# Equal rotor speeds balance (speeds_for_thrust) where their moments and their force across z_B are
# within this fraction of (the largest entry of E) x (the largest b) x N: the rounding of a
# symmetric airframe's coordinates.
EQUAL_SPEEDS_BALANCE = 1e-12


def current_without_inductance(voltage, speed, R, Ke) -> sp.Expr:
    """Winding current [A] when L is neglected: i = (V - Ke Omega) / R."""
    return (voltage - Ke * speed) / R


def current_rate(voltage, current, speed, R, L, Ke) -> sp.Expr:
    """di/dt [A/s] = (V - R i - Ke Omega) / L."""
    return (voltage - R * current - Ke * speed) / L


def speed_rate(current, speed, Kt, d, J) -> sp.Expr:
    """dOmega/dt [rad/s^2] = (Kt i - d Omega^2) / J."""
    return (Kt * current - d * speed**2) / J


def steady_speed(params, voltage: float, rotor: int | None = None) -> float:
    """Rotor speed [rad/s] of a motor held at ``voltage`` [V] against its propeller, without L.

    The positive root of Kt (V - Ke Omega) / R = d Omega^2 (the two equations above in steady
    state); at V_nom it is the largest speed the motor gives, Omega_max.  ``rotor`` (1..N) takes
    that rotor's d (its own propeller); None the airframe's (``Parameters.rotor``).
    """
    a, b_, c = params.rotor(rotor).d, params["Kt"] * params["Ke"] / params["R"], -params["Kt"] * voltage / params["R"]
    return (-b_ + math.sqrt(b_ * b_ - 4 * a * c)) / (2 * a)


def steady_state(params, speed: float, rotor: int | None = None) -> tuple[float, float]:
    """(V [V], i [A]) that hold a rotor at ``speed`` [rad/s] against its propeller.

    Kt i = d Omega^2 (no angular acceleration) and V = R i + Ke Omega (di/dt = 0); ``rotor`` as
    in :func:`steady_speed`.
    """
    current = params.rotor(rotor).d * speed**2 / params["Kt"]
    return params["R"] * current + params["Ke"] * speed, current


def lag_time_constant(J, Kt, Ke, R, d, speed):
    """Time constant [s] of the motor linearised at ``speed`` [rad/s], without L.

    With i = (V - Ke Omega)/R, J Omega_dot = Kt (V - Ke Omega)/R - d Omega^2; its derivative by
    Omega is -(Kt Ke/R + 2 d Omega), so a small deviation decays as exp(-t/tau) with
    tau = J / (Kt Ke/R + 2 d Omega).
    """
    return J / (Kt * Ke / R + 2 * d * speed)


def speed_for_thrust(params, thrust: float) -> float:
    """Rotor speed [rad/s] at which the rotors, level and all at one speed, give ``thrust`` [N]
    upwards: sqrt(T / sum_i b_i a_i,z), a_i,z the vertical part of rotor i's axis (4 rotors along
    z_B: sqrt(T / (4 b))).  Where the axes sum to no upward part (an omnidirectional airframe) it
    is the speed at which the N thrusts add up to T, sqrt(T / sum_i b_i)."""
    factors = [c.b for c in params.rotor_coefficients]
    lift = math.fsum(b * r.axis[2] for b, r in zip(factors, params.geometry))  # 4 b exactly for 4 equal rotors
    if lift <= 0.0:
        lift = math.fsum(factors)
    return math.sqrt(thrust / lift)


def speeds_for_thrust(params, thrust: float) -> tuple[float, ...]:
    """Each rotor's speed [rad/s] for ``thrust`` [N] upwards, level, with no moment and no force
    across it: every rotor at :func:`speed_for_thrust` where equal speeds balance (the paper's
    vehicle, the hexa, the octo, the coax8, the tilted hexa), else sqrt(T s_i / b_i) with s the
    balanced shares of :func:`quadgen.model.airframe.balanced_shares`, of least sum Omega_i^4 like
    the hover trim (the hframe's rear rotors, nearer the centre of mass, turn faster; an
    omnicopter's downward rotors stop).  Where every rotor has the same b and the same vertical
    part of its axis, both are the level trim's split; otherwise equal speeds that balance are kept.

    Raises
    ------
    QuadgenError
        Where no thrusts >= 0 give a vertical force with the moments balanced.
    """
    from quadgen.model import airframe

    n = len(params.geometry)
    b = np.array([c.b for c in params.rotor_coefficients])
    e = params.effectiveness()
    per_speed_squared = e @ b  # the wrench of equal speeds, per (rad/s)^2
    across = np.abs(per_speed_squared[[0, 1, 3, 4, 5]]).max()
    scale = np.abs(e).max() * b.max() * n
    if per_speed_squared[2] > 0.0 and across <= EQUAL_SPEEDS_BALANCE * scale:
        return (speed_for_thrust(params, thrust),) * n
    try:
        shares = airframe.balanced_shares(e, b)
    except ValueError as exc:
        raise QuadgenError(f"{params.source}: {exc}") from None
    return tuple(math.sqrt(thrust * s / b_i) for s, b_i in zip(shares, b))


def hover_speed(params) -> float:
    """Rotor speed [rad/s] at which the rotors, level and all at one speed, carry the weight
    (:func:`speed_for_thrust` of m g)."""
    return speed_for_thrust(params, params["m"] * params["g"])


def full_command_speed(params) -> float:
    """The default ``[motor] full_speed`` [rad/s], the rotor speed at a normalised command of 1:
    Omega_max, the steady speed at V_nom (:func:`steady_speed`, the airframe's propeller)."""
    return steady_speed(params, params["V_nom"])


def normalized_thrust(command, factor):
    """The steady thrust of a normalised command u in [0, 1] as a fraction of the thrust at u = 1:
    f u^2 + (1 - f) u, PX4's thrust model with f = THR_MDL_FAC in [0, 1] (SymPy, CasADi or NumPy
    alike; docs/conventions.md "Motor commands").  The rotor speed is then
    Omega_full sqrt(f u^2 + (1 - f) u), so that b Omega^2 is this fraction of b Omega_full^2; f = 1
    is a speed proportional to u, f = 0 a thrust linear in u."""
    return factor * command**2 + (1 - factor) * command


def command_for_thrust(fraction, factor: float):
    """The normalised command u >= 0 of a thrust ``fraction`` of the full command's, the root of
    f u^2 + (1 - f) u = fraction (the inverse of :func:`normalized_thrust`; floats or NumPy
    arrays, fraction >= 0), written u = 2 s / ((1 - f) + sqrt((1 - f)^2 + 4 f s)) so that it holds
    at f = 0 and does not cancel; sqrt(s) at f = 1.  What PX4's mixer solves to turn a relative
    thrust into the ESC's command, with f = THR_MDL_FAC."""
    if factor == 1.0:
        return fraction**0.5
    return 2 * fraction / ((1 - factor) + ((1 - factor) ** 2 + 4 * factor * fraction) ** 0.5)


def command_for_speed(speed: float, full_speed: float, factor: float) -> float:
    """The normalised command u >= 0 whose steady speed is ``speed`` [rad/s]: the command of the
    thrust fraction (Omega / Omega_full)^2 (:func:`command_for_thrust`).  A speed <= 0 is the
    command 0; a speed above ``full_speed`` gives u > 1 (beyond the commands' range, which the
    trim's limit check reports)."""
    if speed <= 0:
        return 0.0
    return float(command_for_thrust((speed / full_speed) ** 2, factor))


def time_constant(params) -> float:
    """The motor's own time constant at hover [s]: J_rot / (Kt Ke/R + 2 d Omega_hover), of the
    slowest rotor where the rotors have coefficients of their own (the one lag of speed-command
    inputs)."""
    v, speed = params.values, hover_speed(params)
    return max(lag_time_constant(c.J_rot, v["Kt"], v["Ke"], v["R"], c.d, speed) for c in params.rotor_coefficients)
