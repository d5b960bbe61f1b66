"""Trim: hover, or steady flight at a constant inertial velocity (docs/conventions.md "Trim in steady flight").

Solve f(x*, u*) = 0 in every row but the positions' at a given position, yaw and velocity v*;
check the actuator limits apart.  Unknowns: roll, pitch (quaternion form: the ZYX roll and pitch of
q = q_z(yaw) q_y(theta) q_x(phi)), the four inputs and (voltage mode) the rotor speeds and currents; fixed:
position, yaw, the velocity (v*, zero for hover) and every rate (zero).  The positions move at
v*, so their rows are not equations; the others (accelerations, angular accelerations, the
motor states) are.  CasADi's Newton rootfinder solves the square system, started from the
physics-based guess (level attitude, each rotor carrying a quarter of the weight, the motor in
steady state).  A flight trim is reached by continuation from hover in velocity steps of at
most :data:`CONTINUATION_STEP`, each started from the last.  Without aerodynamic effects every
v* has the hover solution.

The residual is reported in the units of the equations solved: accelerations [m/s^2, rad/s^2],
the rotor torque balance J_rot dOmega/dt [N m] (with the speed lag of speed-command inputs, the
tracking error tau dOmega/dt [rad/s]) and the winding voltage balance L di/dt [V].
Scaling the motor rows by J_rot and L keeps the residual at the rounding level of the terms
balanced (J_rot = 2.8e-7 kg m^2 would otherwise magnify it to ~1e-11 rad/s^2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np
import sympy as sp

from quadgen.codegen.functions import ModelFunctions, euler_function
from quadgen.codegen.sympy_to_casadi import to_casadi
from quadgen.model.errors import QuadgenError
from quadgen.model.frames import euler_to_quaternion
from quadgen.model.input_modes import InputMode
from quadgen.model.motor import steady_speed, steady_state
from quadgen.model.signals import SignalKind

__all__ = [
    "AllocationReport",
    "InfeasibleHover",
    "RotorOperatingPoint",
    "TrimResult",
    "limit_violation",
    "solve_hover",
    "solve_trim",
    "steady_speed",
    "steady_voltage",
]

RPM_PER_RAD_S = 60.0 / (2.0 * math.pi)
AUTHORITY_AXES = ("roll", "pitch", "yaw")  # the rows of TrimResult.moment_authority: about x_B, y_B, z_B
RESIDUAL_TOLERANCE = 1e-12
# error_on_fail off: the residual check below decides (a Newton run that stalls at the rounding
# level, a little above abstol, is a solution; anything else fails there, with its residual).
_NEWTON_OPTIONS = {"abstol": 1e-14, "abstolStep": 1e-15, "max_iter": 50, "error_on_fail": False}
CONTINUATION_STEP = 1.0  # [m/s], largest change of v* between two Newton solves
# IPOPT for the bounded trim (sb: no banner on stdout); and how near a limit an unknown is held at it.
_IPOPT_OPTIONS = {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False, "ipopt.tol": 1e-12}
HELD_FRACTION = 1e-4
# A rotor speed below -this fraction of the hover speed is a rotor turning backwards (rounding at a
# stopped rotor is far smaller).
BACKWARDS_TOLERANCE = 1e-9


class InfeasibleHover(QuadgenError):
    """The vehicle cannot hover within its actuator limits."""


@dataclass(frozen=True)
class RotorOperatingPoint:
    """One rotor at trim; voltage, current and power from the motor's steady state."""

    index: int
    speed: float  # [rad/s]
    speed_rpm: float  # [rpm]
    thrust: float  # [N], b Omega^2 plus the translational lift where the model has it
    drag_torque: float  # [N m]
    voltage: float  # [V]
    current: float  # [A]
    electrical_power: float  # [W]


@dataclass(frozen=True)
class AllocationReport:
    """How the trim used the rotors (docs/conventions.md "Trim with N rotors").

    rank : int
        Rank of the effectiveness matrix E (6 x N) of the working rotors.
    fully_actuated : bool
        rank 6: force and moment independently, so the vehicle hovers at any attitude.
    failed_rotors : tuple[int, ...]
        Rotors held at zero input: no thrust and no moment (but the lumped translational lift of
        ``[aero] k_h``, which does not depend on Omega).
    objective : str
        What the trim minimised where the equations left freedom (more unknowns than
        equations), or "none" (a square system, one solution).
    attitude_given : bool
        Whether roll and pitch were given rather than solved for.
    """

    rank: int
    fully_actuated: bool
    failed_rotors: tuple[int, ...] = ()
    objective: str = "none"
    attitude_given: bool = False

    def as_dict(self) -> dict:
        return {
            "effectiveness_rank": self.rank,
            "fully_actuated": self.fully_actuated,
            "failed_rotors": list(self.failed_rotors),
            "objective": self.objective,
            "attitude_given": self.attitude_given,
        }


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
    max_speed: float  # [rad/s] steady speed at V_nom against the propeller drag (the lowest rotor's)
    max_thrust: (
        float  # [N] along the trim's rotor force, its moment held, at the top speeds (_rotor_limits); NaN beyond them
    )
    thrust_to_weight: float
    mode: InputMode
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)  # [m/s], inertial; 0 for hover
    # (phi, theta, psi) [rad] of the trim: the Euler states, or the ZYX angles of q (quaternion form)
    euler_angles: tuple[float, float, float] = (0.0, 0.0, 0.0)
    allocation: AllocationReport | None = None
    # [N m], rows roll, pitch, yaw; columns least, largest: how far each moment moves from the
    # trim's with its thrust and the other two moments held (_rotor_limits); None where not computed
    moment_authority: np.ndarray | None = None

    @property
    def electrical_power(self) -> float:
        """Sum of the motors' electrical power [W] (V i per motor)."""
        return float(sum(r.electrical_power for r in self.rotors))

    @property
    def is_hover(self) -> bool:
        return not any(self.velocity)

    def authority_dict(self) -> dict[str, list[float]]:
        """moment_authority by axis: {"roll": [least, largest], "pitch": ..., "yaw": ...} [N m]."""
        return {axis: [float(v) for v in row] for axis, row in zip(AUTHORITY_AXES, self.moment_authority)}

    def as_dict(self) -> dict:
        rotors = []
        for r in self.rotors:
            row = {
                "index": r.index,
                "speed_rad_s": r.speed,
                "speed_rpm": r.speed_rpm,
                "thrust_N": r.thrust,
                "drag_torque_Nm": r.drag_torque,
            }
            if self.mode.motor_in_model:
                row.update(voltage_V=r.voltage, current_A=r.current, electrical_power_W=r.electrical_power)
            else:
                row.update(
                    steady_state_voltage_V=r.voltage,
                    steady_state_current_A=r.current,
                    steady_state_electrical_power_W=r.electrical_power,
                )
            rotors.append(row)
        return {
            "state_names": list(self.state_names),
            "input_names": list(self.input_names),
            "x": self.x.tolist(),
            "u": self.u.tolist(),
            "residual": self.residual,
            "iterations": self.iterations,
            "rotors": rotors,
            "max_speed_rad_s": self.max_speed,
            "max_thrust": self.max_thrust,
            "thrust_to_weight": self.thrust_to_weight,
            **({} if self.moment_authority is None else {"moment_authority_Nm": self.authority_dict()}),
            "velocity_m_s": list(self.velocity),
            "euler_deg": [math.degrees(a) for a in self.euler_angles],
            "electrical_power_W": self.electrical_power,
            **(self.allocation.as_dict() if self.allocation else {}),
        }


def steady_voltage(params, speed: float) -> tuple[float, float]:
    """(V [V], i [A]) that hold a rotor at ``speed`` [rad/s]: :func:`quadgen.model.motor.steady_state`."""
    return steady_state(params, speed)


def _initial_guess(functions: ModelFunctions, position, yaw, failed=()) -> tuple[np.ndarray, np.ndarray]:
    """Level, at ``position`` [m] and ``yaw`` [rad], the working rotors whose axes point up at one
    speed that carries the weight (:func:`_guess_speed`), the others at rest, the mode's states
    (motor) in steady state at those speeds; the wrench modes' inputs hold the weight."""
    model = functions.model
    p = model.params
    weight = p["m"] * p["g"]
    omega_h = _guess_speed(p, failed)
    x = np.zeros(model.nx)
    for axis, value in zip("xyz", position):
        x[model.state_index_of(SignalKind.POSITION, axis=axis)] = value
    if model.state_indices(SignalKind.ATTITUDE_QUATERNION):  # the yaw quaternion (cos(psi/2), 0, 0, sin(psi/2))
        x[list(model.state_indices(SignalKind.ATTITUDE_QUATERNION))] = [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
    else:
        x[model.state_index_of(SignalKind.ANGLE, axis="z")] = yaw
    # The rotors that lift (axis up) turn, the others (failed, or pointing down) rest.
    resting_rotors = {r.index for r in p.geometry if r.index in failed or r.axis[2] <= 0.0}
    working, resting = model.mode.steady_states(p, omega_h), model.mode.steady_states(p, 0.0)
    mode_states = model.states[len(model.states) - len(working) :]
    x[list(model.mode_state_indices)] = [
        rest if s.rotor in resting_rotors else work for s, work, rest in zip(mode_states, working, resting)
    ]
    if not any(s.rotor for s in model.inputs):  # the wrench modes: the weight along z_B
        return x, np.array(model.mode.thrust_to_input(p, weight), dtype=float)
    speeds = [0.0 if i in resting_rotors else omega_h for i in model.mode.rotor_numbers]
    return x, np.array(model.mode.inputs_for_speeds(p, speeds), dtype=float)


def _guess_speed(params, failed=()) -> float:
    """The rotor speed [rad/s] of the hover guess: the working rotors at one speed whose upward
    thrust components carry the weight, sqrt(m g / sum_i b_i max(a_i,z, 0)) (rotors that point
    down do not help; an omnidirectional airframe has some of each)."""
    lift = sum(
        max(r.axis[2], 0.0) * c.b for r, c in zip(params.geometry, params.rotor_coefficients) if r.index not in failed
    )
    return math.sqrt(params["m"] * params["g"] / max(lift, 1e-3 * params.b))


def _rounding_as_zero(x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """x and u with every entry below double epsilon times the largest entry's magnitude written
    0: such an entry (the aero hover's qx = -2e-27) is the rounding of the solver's arithmetic,
    not a value, and it reached the C arrays and the text as data.  The residual is checked on
    the result."""
    floor = np.finfo(float).eps * max(np.max(np.abs(x)), np.max(np.abs(u)), 1.0)
    return np.where(np.abs(x) < floor, 0.0, x), np.where(np.abs(u) < floor, 0.0, u)


def _row_scales(functions: ModelFunctions) -> np.ndarray:
    """Per state, the equation scaled to its physical balance (module docstring): rotor speeds
    J_rot dOmega/dt [N m] where the motor is in the model, tau dOmega/dt = Omega_c - Omega [rad/s]
    with the speed lag; currents L di/dt [V]; every other row 1."""
    model = functions.model
    p = model.params
    scale = np.ones(model.nx)
    for i in model.mode_state_indices:
        state = model.states[i]
        if state.kind is SignalKind.CURRENT:
            scale[i] = p["L"]
        else:  # each rotor's own J where the motor is in the model
            scale[i] = p.rotor(state.rotor).J_rot if model.mode.motor_in_model else p["tau"]
    return scale


def effectiveness_report(params, failed=()) -> tuple[int, bool]:
    """(rank, fully actuated) of the effectiveness matrix E of the rotors that work."""
    from quadgen.model.airframe import effectiveness_rank

    working = [i for i, r in enumerate(params.geometry) if r.index not in failed]
    rank = effectiveness_rank(params.effectiveness()[:, working])
    return rank, rank == 6


def _check_failed_rotors(model, failed_rotors) -> tuple[int, ...]:
    failed = tuple(sorted({int(k) for k in failed_rotors}))
    n = model.airframe.n_rotors if model.airframe else len(model.params.geometry)
    for k in failed:
        if not 1 <= k <= n:
            raise QuadgenError(f"failed rotor {k}: the airframe has rotors 1 to {n}")
    if failed and not any(s.rotor for s in model.inputs):
        raise QuadgenError(
            f"a failed rotor with {model.mode.name} inputs: the allocation spreads the wrench over every "
            "rotor; fly per-rotor inputs (speed, speed_command or voltage)"
        )
    if len(failed) == n:
        raise InfeasibleHover(f"{model.params.source}: every rotor has failed; nothing carries the weight")
    return failed


def _objective(model, x, u, omega_h: float):
    """What an underdetermined trim minimises, dimensionless (docs/conventions.md "Trim with N
    rotors"): the electrical power sum_i V_i i_i over the hover power of equal speeds where the
    motor is in the model (voltage inputs), else sum_i (Omega_i / Omega_hover)^4, the squared norm
    of the rotor thrusts b Omega_i^2.

    Not sum_i Omega_i^2: for rotors along z_B that sum is m g / b at every level hover, the same
    for all solutions, so it chooses none.  The thrusts of least norm are the wrench mode's
    minimum-norm allocation, so that speed and wrench inputs trim alike; both objectives are
    strictly convex in the thrusts, so the trim is unique."""
    p = model.params
    if model.mode.motor_in_model:
        volts = [u[model.input_index_of(SignalKind.VOLTAGE, rotor=i)] for i in model.mode.rotor_numbers]
        speeds = [x[model.state_index_of(SignalKind.ROTOR_SPEED, rotor=i)] for i in model.mode.rotor_numbers]
        if model.state_indices(SignalKind.CURRENT):
            amps = [x[model.state_index_of(SignalKind.CURRENT, rotor=i)] for i in model.mode.rotor_numbers]
        else:
            amps = [(v - p["Ke"] * w) / p["R"] for v, w in zip(volts, speeds)]
        v_h, i_h = steady_state(p, omega_h)
        return sum(v * i for v, i in zip(volts, amps)) / (len(volts) * v_h * i_h), "least electrical power"
    return None, "least sum of Omega_i^4 (thrusts of least norm)"


def solve_trim(
    functions: ModelFunctions,
    position=(0.0, 0.0, 0.0),
    yaw: float = 0.0,
    initial_guess: tuple[np.ndarray, np.ndarray] | None = None,
    velocity=(0.0, 0.0, 0.0),
    attitude: tuple[float, float] | None = None,
    failed_rotors=(),
) -> TrimResult:
    """Solve the trim f(x*, u*) = 0 (hover, or steady flight at ``velocity``), whatever the
    actuator limits.

    The equilibrium exists mathematically for any mass: it may need more than V_nom or a speed
    above the no-load speed (see :func:`limit_violation`; :func:`solve_hover` checks both).

    The unknowns are roll and pitch (unless ``attitude`` gives them), the mode's states and the
    inputs of the working rotors; the equations the rigid body's and the mode's rates.  With as
    many unknowns as equations (the paper's quadrotor) Newton's method solves them.  With more
    (six or eight rotors) the trim is the solution of least sum Omega_i^4 (thrusts of least
    norm), or least electrical power with voltage inputs (:func:`_objective`): Newton's method on its optimality (KKT)
    conditions, and IPOPT with the actuator limits [0, Omega_max] or [0, V_nom] where that
    solution leaves them (docs/conventions.md "Trim with N rotors").

    Parameters
    ----------
    position : (x, y, z) [m]
    yaw : psi [rad]
    initial_guess : (x, u), optional
        Replaces the physics-based guess for the free unknowns (roll, pitch, inputs, motor
        states); position, yaw, velocity and the zero rates are still imposed, and the
        solve continues from the guess's own velocity to ``velocity`` in steps of at most
        CONTINUATION_STEP.
    velocity : (vx, vy, vz) [m/s]
        The constant inertial velocity v* of the flight (default 0: hover).
    attitude : (roll, pitch) [rad], optional
        Hold this attitude (ZYX roll and pitch with ``yaw``) instead of solving for it: a fully
        actuated vehicle hovers at any attitude.
    failed_rotors : rotor numbers (from 1)
        Rotors held at 0 (their inputs, and motor states): no thrust and no moment, but the lumped
        translational lift of ``[aero] k_h``, which does not depend on Omega.

    Raises
    ------
    InfeasibleHover
        Where no equilibrium can exist: fewer unknowns than equations (a quadrotor that lost a
        rotor; an attitude given to a vehicle that is not fully actuated).
    QuadgenError
        If the solver does not reach the residual tolerance, converges to rotors turning
        backwards, or a position, yaw, velocity or attitude is not finite.
    """
    model = functions.model
    p = model.params
    for what, values in (("position", position), ("yaw", (yaw,)), ("velocity", velocity), ("attitude", attitude or ())):
        if not all(math.isfinite(float(v)) for v in values):
            raise QuadgenError(f"trim {what} {tuple(float(v) for v in values)}: must be finite numbers")
    velocity = tuple(float(v) for v in velocity)
    failed = _check_failed_rotors(model, failed_rotors)
    rank, fully_actuated = effectiveness_report(p, failed)
    x_guess, u_guess = _initial_guess(functions, position, yaw, failed)
    speed_states = [model.state_index_of(SignalKind.VELOCITY, axis=axis) for axis in "xyz"]
    # Unknowns: roll, pitch and the mode's states; equations: every rate of the rigid body and
    # the mode's states (the positions and yaw are fixed, so their rows are the velocities').
    # In the quaternion form the attitude unknowns are roll and pitch too, through
    # q = q_z(yaw) q_y(theta) q_x(phi) (model/frames.py euler_to_quaternion), so the trim's ZYX yaw
    # is the given yaw exactly, as in the Euler forms.
    mode_states = list(model.mode_state_indices)
    quaternion = list(model.state_indices(SignalKind.ATTITUDE_QUATERNION))
    tilt_states = [] if quaternion else [model.state_index_of(SignalKind.ANGLE, axis=a) for a in "xy"]
    if attitude is not None:
        x_guess = model.with_attitude(x_guess, attitude[0], attitude[1], yaw)
        tilt_states = []
    n_tilt = 2 if quaternion and attitude is None else 0
    # A failed rotor's input and its motor states are held at 0 (at rest, unpowered), where their
    # own equations hold, so they are neither unknowns nor equations.
    working_states = [i for i in mode_states if model.states[i].rotor not in failed]
    free_states = sorted([*tilt_states, *working_states])
    fixed_inputs = [i for i, s in enumerate(model.inputs) if s.rotor in failed]
    free_inputs = [i for i in range(model.nu) if i not in fixed_inputs]
    u_guess[fixed_inputs] = 0.0
    rows = sorted(
        [*model.state_indices(SignalKind.VELOCITY, SignalKind.ANGLE_RATE, SignalKind.BODY_RATE), *working_states]
    )
    scale = _row_scales(functions)
    roll_pitch = ca.SX.sym("roll_pitch", 2)
    angles = sp.symbols("phi theta", real=True)
    attitude_fn = ca.Function(
        "attitude",
        [roll_pitch],
        [
            to_casadi(
                euler_to_quaternion(angles[0], angles[1], sp.Float(yaw)),
                {angles[0]: roll_pitch[0], angles[1]: roll_pitch[1]},
            )
        ],
    )

    def tilted(phi, theta):
        return attitude_fn(ca.vertcat(phi, theta))

    n_z = n_tilt + len(free_states) + len(free_inputs)
    what = "hover trim" if not any(velocity) else f"flight trim at v = {_vector_text(velocity)} m/s"
    if attitude is not None and not fully_actuated:
        raise InfeasibleHover(
            f"{p.source}: a held attitude needs a fully actuated vehicle (effectiveness rank 6); this one has rank {rank}"
        )
    if n_z < len(rows):
        why = (
            f"with rotor {', '.join(map(str, failed))} failed the {model.nu - len(fixed_inputs)} remaining rotors "
            f"(effectiveness rank {rank}) cannot balance the force and the three moments: no {what} with "
            "constant yaw exists"
            if failed
            else f"a held attitude needs a fully actuated vehicle (effectiveness rank 6); this one has rank {rank}"
        )
        raise InfeasibleHover(f"{p.source}: {why}")

    z = ca.SX.sym("z", n_z)
    v_sym = ca.SX.sym("v", 3)
    x_sym = ca.SX(x_guess)
    for k, idx in enumerate(free_states):
        x_sym[idx] = z[n_tilt + k]
    if n_tilt:
        q_sym = tilted(z[0], z[1])
        for k, idx in enumerate(quaternion):
            x_sym[idx] = q_sym[k]
    for k, idx in enumerate(speed_states):
        x_sym[idx] = v_sym[k]
    u_sym = ca.SX(u_guess)
    for k, idx in enumerate(free_inputs):
        u_sym[idx] = z[n_tilt + len(free_states) + k]
    xdot = functions.dynamics(x_sym, u_sym)
    residual = ca.vertcat(*[xdot[r] * scale[r] for r in rows])
    equations = ca.Function("trim_equations", [z, v_sym], [residual], ["z", "v"], ["residual"])

    tilt0 = np.zeros(n_tilt)
    if initial_guess is None:
        z_star = np.concatenate([tilt0, x_guess[free_states], u_guess[free_inputs]])
        n_steps = max(1, math.ceil(math.hypot(*velocity) / CONTINUATION_STEP))
        targets = [np.array(velocity) * k / n_steps for k in range(1, n_steps + 1)]
    else:
        x_given = np.asarray(initial_guess[0], float)
        if n_tilt:  # the ZYX roll and pitch of the given q
            tilt0 = np.array(_euler_of(model, x_given)[:2])
        u_given = np.asarray(initial_guess[1], float)
        z_star = np.concatenate([tilt0, x_given[free_states], u_given[free_inputs]])
        # from the guess's own velocity to v*, in steps of at most CONTINUATION_STEP (a long jump
        # lets Newton land on the mirror branch of rotors turning backwards)
        start = x_given[speed_states]
        n_steps = max(1, math.ceil(float(np.linalg.norm(np.array(velocity) - start)) / CONTINUATION_STEP))
        targets = [start + (np.array(velocity) - start) * k / n_steps for k in range(1, n_steps + 1)]

    objective_text = "none"
    if n_z == len(rows):
        solver = ca.rootfinder("trim", "newton", equations, _NEWTON_OPTIONS)
        iterations = 0
        for target in targets:
            z_star = np.array(solver(z_star, target)).ravel()
            iterations += int(solver.stats().get("iter_count", -1))
    else:
        omega_h = _guess_speed(p, failed)
        power, objective_text = _objective(model, x_sym, u_sym, omega_h)
        if power is None:
            w = functions.rotor_speeds(x_sym, u_sym) / omega_h
            power = ca.sumsqr(w * w) / model.airframe.n_rotors
        bounds = _unknown_bounds(model, n_tilt, free_states, free_inputs)
        try:
            z_star, iterations = _least_objective_trim(equations, power, z, v_sym, z_star, targets, bounds, p.source)
        except np.linalg.LinAlgError:  # a Jacobian that is not finite at the guess or on the way
            why = model.mode.singular_trim_reason(p)
            raise QuadgenError(
                f"{p.source}: the trim's Newton steps met a Jacobian that is not finite"
                + (f": {why}" if why else "; the equations have no finite slope at this equilibrium")
            ) from None

    x_guess[speed_states] = velocity
    x_star = x_guess.copy()
    x_star[free_states] = z_star[n_tilt : n_tilt + len(free_states)]
    if n_tilt:
        x_star[quaternion] = np.array(tilted(z_star[0], z_star[1])).ravel()
    u_star = u_guess.copy()
    u_star[free_inputs] = z_star[n_tilt + len(free_states) :]
    x_star, u_star = _rounding_as_zero(x_star, u_star)
    full = np.array(functions.dynamics(x_star, u_star)).ravel() * scale
    res = float(np.max(np.abs(full[rows])))  # the positions' rows are v*, not equations
    if not np.isfinite(res) or res > RESIDUAL_TOLERANCE:
        raise QuadgenError(f"{p.source}: {what} did not converge (residual {res:.3g} > {RESIDUAL_TOLERANCE:g})")

    speeds = np.array(functions.rotor_speeds(x_star, u_star)).ravel()
    backwards = [i for i, w in enumerate(speeds, start=1) if w < -BACKWARDS_TOLERANCE * _guess_speed(p, failed)]
    if backwards:  # b Omega^2 is even in Omega: Newton can converge to rotors turning the wrong way
        shown = ", ".join(f"Omega_{i} = {speeds[i - 1]:.5g} rad/s" for i in backwards)
        raise QuadgenError(
            f"{p.source}: {what} converged to rotors turning backwards ({shown}), which the model's rotors "
            "do not do; start from a trim nearer this one"
        )
    euler = _euler_of(model, x_star)
    lift = _translational_lift(p, x_star, model.state_names, euler)  # per rotor, failed ones too (the model's)
    rotors = []
    for i, w in enumerate(speeds, start=1):
        volts, current = model.mode.rotor_electrics(model, x_star, u_star, i, float(w))
        rotors.append(
            RotorOperatingPoint(
                i,
                float(w),
                float(w) * RPM_PER_RAD_S,
                float(p.rotor(i).b * w**2 + lift[i - 1]),
                float(p.rotor(i).d * w**2),
                float(volts),
                float(current),
                float(volts * current),
            )
        )
    top = [model.mode.top_speed(p, i) for i in range(1, len(speeds) + 1)]
    max_speed = min(top)  # the one limit, or the lowest where rotors have their own propellers
    max_thrust, authority = _rotor_limits(p, speeds, top, failed)
    return TrimResult(
        model.state_names,
        model.input_names,
        x_star,
        u_star,
        res,
        iterations,
        tuple(rotors),
        max_speed,
        max_thrust,
        max_thrust / (p["m"] * p["g"]),
        model.mode,
        velocity,
        euler,
        AllocationReport(rank, fully_actuated, failed, objective_text, attitude is not None),
        authority,
    )


def _rotor_limits(params, speeds, top_speeds, failed) -> tuple[float, np.ndarray]:
    """The trim's max_thrust [N] and moment_authority [N m] (3 x 2), about the trim's own rotor
    wrench: the force F* = E_F b Omega*^2 and the moment M* = E_M b Omega*^2 (body axes; M* = 0
    at hover, in steady flight the rotors' balance of the aerodynamic moments), each working
    rotor at most at its top speed (:func:`quadgen.model.airframe.thrust_capacity`,
    :func:`~quadgen.model.airframe.moment_authority`): the largest force along F* with the moment
    held at M* and no force across it, and how far each moment moves from M* with the force along
    F* and the other two moments held.  Rotor thrust b Omega^2 alone: no translational lift."""
    from quadgen.model.airframe import moment_authority, thrust_capacity

    b = np.array([params.rotor(i).b for i in range(1, len(speeds) + 1)])
    e = params.effectiveness()
    top = np.array([0.0 if i in failed else w for i, w in enumerate(top_speeds, start=1)])
    wrench = e @ (b * speeds**2)
    force, moment = wrench[:3], wrench[3:]
    capacity, _ = thrust_capacity(e, b * top**2, force, moment)
    return capacity, moment_authority(e, b * top**2, force, float(np.linalg.norm(force)), moment)


def _unknown_bounds(model, n_tilt: int, free_states, free_inputs) -> tuple[np.ndarray, np.ndarray]:
    """Bounds of the trim's unknowns: tilt within +-90 deg, rotor speeds and currents >= 0, the
    inputs within the mode's actuator limits (none for the wrench modes)."""
    lower = [-math.pi / 2] * n_tilt
    upper = [math.pi / 2] * n_tilt
    for i in free_states:
        kind = model.states[i].kind
        non_negative = kind in (SignalKind.ROTOR_SPEED, SignalKind.CURRENT)
        lower.append(0.0 if non_negative else -math.pi / 2)
        upper.append(math.inf if non_negative else math.pi / 2)
    limits = model.mode.actuator_limits(model.params)
    for i in free_inputs:
        lower.append(limits.u_min[i] if limits else -math.inf)
        upper.append(limits.u_max[i] if limits else math.inf)
    return np.array(lower), np.array(upper)


def _least_objective_trim(equations, objective, z, v_sym, z0, targets, bounds, source):
    """The solution of equations(z, v) = 0 of least ``objective`` (an SX of z), within ``bounds``.

    Newton's method on the KKT conditions grad(objective) + J^T lambda = 0, equations = 0 (a
    square system) gives the unconstrained optimum to the rounding level; where it leaves the
    bounds, IPOPT finds the bounded optimum and the KKT Newton step is repeated with the active
    bounds held, so that the residual again reaches the rounding level.
    """
    lower, upper = bounds
    residual = equations(z, v_sym)
    n_eq = residual.shape[0]
    iterations = 0
    scale = np.maximum(1.0, np.abs(z0))  # the guess: the size of each unknown
    for target in targets:
        z_new, its = _kkt_newton(residual, objective, z, v_sym, z0, target, held=())
        iterations += its
        if not _solves(equations, z_new, target):
            # Newton's method stalled short of the equations (its line search creeping: rotors of
            # their own propellers on a coaxial airframe): IPOPT below finds the optimum instead
            z_new = np.full_like(z_new, np.nan)
        inside = np.all(z_new >= lower - HELD_FRACTION * scale) and np.all(z_new <= upper + HELD_FRACTION * scale)
        if np.all(np.isfinite(z_new)) and inside:
            # Within the limits.  A rotor whose least-norm thrust would be negative ends near
            # Omega = 0, where the objective and the equations are flat (even in Omega) and Newton
            # creeps towards it: such an unknown is held at its limit and the rest solved again.
            held = _held_at_limits(z_new, lower, upper, HELD_FRACTION * scale)
            if held:
                z_held, its = _kkt_newton(residual, objective, z, v_sym, z_new, target, held)
                iterations += its
                # Where the rotors left cannot move every balance independently (rank deficient)
                # that system is singular and Newton's method fails: the first solution stands,
                # with the held unknowns at their limits.
                if _solves(equations, z_held, target):
                    z_new = z_held
                else:
                    for k, value in held:
                        z_new[k] = value
            z0 = z_new
            continue
        nlp = {"x": z, "p": v_sym, "f": objective, "g": residual}
        solver = ca.nlpsol("trim_nlp", "ipopt", nlp, _IPOPT_OPTIONS)
        start = np.clip(z0, lower, upper)
        sol = solver(x0=start, p=target, lbx=lower, ubx=upper, lbg=np.zeros(n_eq), ubg=np.zeros(n_eq))
        iterations += int(solver.stats().get("iter_count", 0))
        if not solver.stats().get("success", False):
            raise InfeasibleHover(
                f"{source}: no equilibrium within the actuator limits: the rotors cannot balance the weight "
                f"and the moments between their limits (IPOPT: {solver.stats().get('return_status')})"
            )
        z_opt = np.array(sol["x"]).ravel()
        held = _held_at_limits(z_opt, lower, upper, HELD_FRACTION * scale)
        if len(z_opt) - len(held) < n_eq:
            raise InfeasibleHover(
                f"{source}: the equilibrium needs {len(held)} unknowns at their limits and then has fewer "
                "unknowns than equations: the rotors cannot hold it within their limits"
            )
        z_polished, its = _kkt_newton(residual, objective, z, v_sym, z_opt, target, held)
        iterations += its
        # IPOPT's point where the polish fails or stalls (the residual check of solve_trim then decides)
        z0 = z_polished if _solves(equations, z_polished, target) else z_opt
    for k, value in _held_at_limits(z0, lower, upper, HELD_FRACTION * scale):  # exactly at its limit
        z0[k] = value
    return z0, iterations


def _solves(equations, z, target) -> bool:
    """Whether ``z`` solves the trim's (scaled) equations to RESIDUAL_TOLERANCE."""
    if not np.all(np.isfinite(z)):
        return False
    return bool(np.max(np.abs(np.array(equations(z, target)))) <= RESIDUAL_TOLERANCE)


def _held_at_limits(z, lower, upper, gap) -> tuple[tuple[int, float], ...]:
    """(index, limit) of each unknown within ``gap`` of a limit: there it is at the limit (a rotor
    speed of 1e-4 of hover gives 1e-8 of its thrust; Omega = 0 is a flat point of the even
    functions of Omega, where Newton's method and IPOPT stop a little above it)."""
    return tuple(
        (k, float(lower[k] if abs(z[k] - lower[k]) < gap[k] else upper[k]))
        for k in range(len(z))
        if abs(z[k] - lower[k]) < gap[k] or abs(z[k] - upper[k]) < gap[k]
    )


def _kkt_newton(residual, objective, z, v_sym, z0, target, held):
    """Newton's method on the KKT conditions of min objective s.t. residual = 0, with the unknowns
    in ``held`` ((index, value) pairs) fixed; returns (z, iterations)."""
    held_index = [k for k, _ in held]
    free = [k for k in range(z.shape[0]) if k not in held_index]
    y = ca.SX.sym("y", len(free))
    z_of_y = ca.SX(z.shape[0], 1)
    for j, k in enumerate(free):
        z_of_y[k] = y[j]
    for k, value in held:
        z_of_y[k] = value
    g = ca.substitute(residual, z, z_of_y)
    f = ca.substitute(objective, z, z_of_y)
    lam = ca.SX.sym("lam", g.shape[0])
    stationarity = ca.gradient(f, y) + ca.mtimes(ca.jacobian(g, y).T, lam)
    kkt = ca.Function("trim_kkt", [ca.vertcat(y, lam), v_sym], [ca.vertcat(stationarity, g)])
    if len(free) < g.shape[0] or ca.sprank(ca.jacobian(g, y).sparsity()) < g.shape[0]:
        # fewer free unknowns than equations, or equations that no free unknown enters: no Newton step
        return np.full(z.shape[0], np.nan), 0
    y0 = np.asarray(z0, float)[free]
    # The multipliers that best satisfy stationarity at the start: J^T lambda = -grad f.
    jac0 = np.array(ca.Function("j", [y, v_sym], [ca.jacobian(g, y)])(y0, target))
    grad0 = np.array(ca.Function("gf", [y, v_sym], [ca.gradient(f, y)])(y0, target)).ravel()
    if not (np.all(np.isfinite(jac0)) and np.all(np.isfinite(grad0))):  # before LAPACK prints its own complaint
        raise np.linalg.LinAlgError("the trim's Jacobian is not finite at the start of a Newton solve")
    lam0 = np.linalg.lstsq(jac0.T, -grad0, rcond=None)[0]
    w0 = np.concatenate([y0, lam0])
    if _singular(kkt, w0, target):
        # rotors that cannot move every balance independently: Newton's first step would divide by
        # zero (and CasADi print NaN warnings); the caller keeps the solution it has
        return np.full(z.shape[0], np.nan), 0
    solver = ca.rootfinder("trim_kkt", "newton", kkt, _NEWTON_OPTIONS)
    out = np.array(solver(w0, target)).ravel()
    z_out = np.asarray(z0, float).copy()
    z_out[free] = out[: len(free)]
    for k, value in held:
        z_out[k] = value
    return z_out, int(solver.stats().get("iter_count", -1))


def _singular(kkt: ca.Function, w0: np.ndarray, target) -> bool:
    """Whether the Jacobian of the KKT system ``kkt`` is singular (NumPy's numerical rank) or not
    finite at ``w0`` and also near it, with each 0 of ``w0`` moved to 1e-3: rotors that cannot move
    every balance independently, where Newton's method would divide by zero (and CasADi print NaN
    warnings).

    A start where it is singular only at the point itself is a flat point of the guess, not of
    the problem: a rotor that the guess stops adds nothing to the Jacobian at Omega = 0 (thrust
    and drag are even in Omega), and Newton's method moves on from it (the omnicopter with voltage
    inputs and inductance, whose guess stops four rotors: 1e-18 relative at the guess, 1e-11
    beside it)."""
    w = ca.SX.sym("w", len(w0))
    v = ca.SX.sym("v", kkt.size1_in(1))
    jacobian = ca.Function("kkt_jac", [w, v], [ca.jacobian(kkt(w, v), w)])

    def singular_at(point) -> bool:
        jac = np.array(jacobian(point, target))
        return not np.all(np.isfinite(jac)) or np.linalg.matrix_rank(jac) < jac.shape[0]

    return singular_at(w0) and singular_at(np.where(w0 == 0.0, 1e-3, w0))


def _vector_text(v) -> str:
    return "(" + ", ".join(f"{c:g}" for c in v) + ")"


def _euler_of(model, x) -> tuple[float, float, float]:
    """(phi, theta, psi) [rad] of the state x: the Euler states, or the ZYX angles of q in the
    quaternion form (:func:`quadgen.codegen.functions.euler_function`, the source of the C's P_euler)."""
    return tuple(float(a) for a in np.array(euler_function(model)(np.asarray(x, float))).ravel())


def _translational_lift(params, x, names, euler) -> list[float]:
    """Each rotor's translational lift [N] at a trim, as the model has it
    (:func:`quadgen.model.aero.translational_lift`): k_h (v_a,x^2 + v_a,y^2) for a rotor along
    z_B, k_h (|v_a|^2 - (v_a . a_i)^2) for a tilted one (omega = 0, so v_i = v_a); 0 without the
    term.  ``euler`` is the trim's (phi, theta, psi) [rad].  The lumped lift does not depend on
    Omega: a stopped (failed) rotor keeps it, in the model and so here.

    docs/conventions.md "Aerodynamic effects": v_a = R^T (v - w), R = Rz(psi) Ry(theta) Rx(phi).
    """
    if not params.aero or params["k_h"] == 0.0:
        return [0.0] * len(params.geometry)
    phi, theta, psi = euler
    cf, sf, ct, st, cp, sp_ = (
        math.cos(phi),
        math.sin(phi),
        math.cos(theta),
        math.sin(theta),
        math.cos(psi),
        math.sin(psi),
    )
    r = (
        np.array([[cp, -sp_, 0], [sp_, cp, 0], [0, 0, 1]])
        @ np.array([[ct, 0, st], [0, 1, 0], [-st, 0, ct]])
        @ np.array([[1, 0, 0], [0, cf, -sf], [0, sf, cf]])
    )
    v = np.array([x[names.index(n)] for n in ("x_dot", "y_dot", "z_dot")])
    v_a = r.T @ (v - np.array([params["w_x"], params["w_y"], params["w_z"]]))
    k_h = params["k_h"]
    return [
        float(k_h * (v_a[0] ** 2 + v_a[1] ** 2))
        if rotor.axis == (0.0, 0.0, 1.0)
        else float(k_h * (v_a @ v_a - (v_a @ np.array(rotor.axis)) ** 2))
        for rotor in params.geometry
    ]


def limit_violation(params, trim: TrimResult) -> str | None:
    """Why the trim is beyond the actuator limits (the voltage or speed it needs), or None.

    A motor needing more than V_nom, or a rotor above the no-load speed, cannot hold the trim; nor
    an input above the mode's own limit (a normalised motor command above 1, where Omega_full is
    below the speed the trim needs).
    """
    p = params
    what = "hover" if trim.is_hover else f"flight at v = {_vector_text(trim.velocity)} m/s"
    for r in trim.rotors:
        if r.voltage > p["V_nom"]:
            return (
                f"{what} needs {r.voltage:.4g} V on motor {r.index} (speed {r.speed:.5g} rad/s, "
                f"thrust {r.thrust:.4g} N), more than motor.V_nom = {p['V_nom']:g} V"
            )
        if r.speed > p["no_load_speed"]:
            return (
                f"{what} needs rotor {r.index} at {r.speed:.5g} rad/s, more than "
                f"motor.no_load_speed = {p['no_load_speed']:.5g} rad/s"
            )
    limits = trim.mode.actuator_limits(p) if trim.mode is not None else None
    if limits is not None:
        for name, value, top in zip(trim.input_names, trim.u, limits.u_max):
            if value > top * (1 + 1e-12):
                return f"{what} needs input {name} = {value:.5g}, above its limit {top:.5g}" + (
                    f" (a full command turns the rotors at motor.full_speed = {p['full_speed']:.5g} rad/s)"
                    if trim.mode.name == "motor_command"
                    else ""
                )
    return None


def solve_hover(
    functions: ModelFunctions,
    position=(0.0, 0.0, 0.0),
    yaw: float = 0.0,
    initial_guess: tuple[np.ndarray, np.ndarray] | None = None,
    velocity=(0.0, 0.0, 0.0),
    attitude: tuple[float, float] | None = None,
    failed_rotors=(),
) -> TrimResult:
    """Solve the trim (:func:`solve_trim`; hover, or steady flight at ``velocity`` [m/s]) and
    check the actuator limits.

    Raises
    ------
    InfeasibleHover
        If the trim needs more than V_nom or a speed above the no-load speed.
    QuadgenError
        If the rootfinder does not reach the residual tolerance.
    """
    trim = solve_trim(functions, position, yaw, initial_guess, velocity, attitude, failed_rotors)
    reason = limit_violation(functions.model.params, trim)
    if reason is not None:
        raise InfeasibleHover(f"{functions.model.params.source}: {reason}")
    return trim
