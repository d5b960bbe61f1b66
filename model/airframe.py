"""The airframe as data: where each rotor is, which way it thrusts and which way it spins.

docs/conventions.md, "Airframes: any rotor set".  A parameter file describes its rotors either
by the shorthand of the paper's vehicle, ``[model] frame = "plus" | "x"`` with ``[body] l``
(four rotors, :func:`shorthand_rotors`), or by an array of ``[[rotor]]`` tables, one per rotor,
in the body frame (x_B forward, y_B left, z_B up, origin at the centre of mass)::

    [[rotor]]
    position = [0.2, 0.0, 0.0]   # [m], or strings with units ("20 cm")
    axis = [0, 0, 1]             # thrust direction; normalised here; default [0, 0, 1]
    spin = -1                    # the rotor turns at spin * Omega * axis: +1 counter-clockwise
                                 # seen from the side the thrust points to
    CT = 0.11                    # optional: this rotor's own coefficients (ROTOR_COEFFICIENTS)

A rotor without coefficients of its own has the airframe's, ``[propeller]`` and ``[motor]``; one
may give its thrust and drag factors ``b`` and ``d`` directly, or its own propeller (``D``,
``CT``, ``CP``, with the air density of ``[propeller]``), and its propeller's inertia ``J``
(:func:`rotor_coefficients`).

This module reads and checks the tables (:func:`parse_rotor_tables`) and gives the numeric
geometry of either form (:class:`RotorGeometry`) and the effectiveness matrix of a geometry
(:func:`effectiveness_matrix`).  The symbolic rotors of the derivation are in
:mod:`quadgen.model.rotors`.  NumPy only: the loader imports it.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from quadgen.model.errors import NO_VALUE, ParameterError, toml_literal

MAX_ROTORS = 16  # a documented bound: the largest airframe a file may describe
# A rotor's own coefficients, each optional, with its SI unit and meaning.  The default of each is
# the airframe's: b and d from [propeller] (b = CT rho D^4 / (2 pi)^2, d = CP rho D^5 / (2 pi)^3),
# J from [propeller] J.
ROTOR_COEFFICIENTS = {
    # b and d in units that show the angle, so that "N/Hz^2" is refused as ambiguous (parameters._to_si)
    "b": ("N/(rad/s)^2", "thrust factor per (rad/s)^2 (instead of its propeller's D and CT)"),
    "d": ("N*m/(rad/s)^2", "drag-torque factor per (rad/s)^2 (instead of its propeller's D and CP)"),
    "D": ("m", "propeller diameter"),
    "CT": ("", "propeller thrust coefficient, T = CT rho n^2 D^4, n in rev/s"),
    "CP": ("", "propeller power coefficient, P = CP rho n^3 D^5, n in rev/s"),
    "J": ("kg*m^2", "propeller inertia about its axis (J_rot = [motor] Jr + J)"),
}
# Keys that set one quantity twice when given together in one rotor: b is its propeller's D and CT,
# d its D and CP.
_EXCLUSIVE = {"b": ("D", "CT"), "d": ("D", "CP")}
ROTOR_KEYS = ("position", "axis", "spin", *ROTOR_COEFFICIENTS)
DEFAULT_AXIS = (0.0, 0.0, 1.0)
# Two rotors closer than this [m] with axes closer than this (1 - cos) are one rotor twice.
SAME_POSITION_TOLERANCE = 1e-9
# A rotor set whose effectiveness matrix has a singular value below this fraction of the largest
# cannot set thrust and the three moments independently (rank-deficient allocation).
RANK_TOLERANCE = 1e-9
# A moment authority bound within this fraction of (the largest moment per newton) x (the sum of the
# maximum thrusts) of 0 is 0 (moment_authority): the vertex solve's rounding, some 1e-16.
AUTHORITY_ROUNDING = 1e-12
# A share below this fraction of the largest is a rotor that carries nothing (balanced_shares), and
# the balance of the shares holds within it.
SHARE_ROUNDING = 1e-9

# The paper's vehicle: rotor i of the '+' frame at angle PLUS_ANGLES_DEG[i] from +x_B about z_B,
# rotor 1 front, 2 right, 3 rear, 4 left; spins -1, +1, -1, +1 (rotors 1 and 3 clockwise, paper
# section II).  The 'x' frame turns the same rotors by +45 degrees about z_B.
PLUS_ANGLES_DEG = (0.0, -90.0, 180.0, 90.0)
SHORTHAND_SPINS = (-1, 1, -1, 1)
FRAME_TURN_DEG = {"plus": 0.0, "x": 45.0}


@dataclass(frozen=True)
class RotorGeometry:
    """One rotor, numerically: body-frame position [m], unit thrust axis, spin (+1 / -1), and the
    coefficients its table gives (``(key, SI value)`` pairs of ROTOR_COEFFICIENTS; empty where the
    rotor has the airframe's).

    The rotor's angular velocity is ``spin * Omega * axis``; its thrust ``b Omega^2 axis``; the
    reaction of its drag torque on the body ``-spin d Omega^2 axis``.
    """

    index: int
    position: tuple[float, float, float]
    axis: tuple[float, float, float]
    spin: int
    coefficients: tuple[tuple[str, float], ...] = ()

    def as_table(self) -> dict:
        """The ``[[rotor]]`` table that reads back as this rotor."""
        return {"position": list(self.position), "axis": list(self.axis), "spin": self.spin, **dict(self.coefficients)}

    def own(self, *keys: str) -> bool:
        """Whether the rotor's table gives any of these coefficients."""
        return any(k in keys for k, _ in self.coefficients)


@dataclass(frozen=True)
class RotorCoefficients:
    """What one rotor's propeller and motor give the model: thrust factor b [N s^2], drag-torque
    factor d [N m s^2] (both per (rad/s)^2) and rotating inertia J_rot [kg m^2]."""

    b: float
    d: float
    J_rot: float


def rotor_coefficients(rotor: RotorGeometry, values) -> RotorCoefficients:
    """The coefficients of one rotor: its own (``rotor.coefficients``) where its table gives them,
    else the airframe's ``values`` (the file's SI values: D, CT, CP, rho, J, Jr).

    b = CT rho D^4 / (2 pi)^2 and d = CP rho D^5 / (2 pi)^3 with the rotor's own D, CT, CP where
    given (docs/conventions.md "From CT and CP to b and d"); J_rot = Jr + J.
    """
    own = dict(rotor.coefficients)
    diameter, rho = own.get("D", values["D"]), values["rho"]
    b = own.get("b", own.get("CT", values["CT"]) * rho * diameter**4 / (2 * math.pi) ** 2)
    d = own.get("d", own.get("CP", values["CP"]) * rho * diameter**5 / (2 * math.pi) ** 3)
    return RotorCoefficients(b, d, values["Jr"] + own.get("J", values["J"]))


def shorthand_rotors(frame: str, arm_length: float) -> tuple[RotorGeometry, ...]:
    """The four rotors of the '+' or 'x' frame with arm length l [m] (docs/conventions.md).

    Numeric form of :func:`quadgen.model.rotors.rotor_layout`, for tables and reports.
    """
    rotors = []
    for i, (angle, spin) in enumerate(zip(PLUS_ANGLES_DEG, SHORTHAND_SPINS), start=1):
        a = math.radians(angle + FRAME_TURN_DEG[frame])
        # cos(90 deg) is 6e-17 in floating point; the layout's zeros are exact.
        x, y = (0.0 if abs(c) < 1e-15 else c for c in (math.cos(a), math.sin(a)))
        rotors.append(RotorGeometry(i, (arm_length * x, arm_length * y, 0.0), DEFAULT_AXIS, spin))
    return tuple(rotors)


def effectiveness_matrix(rotors: Sequence[RotorGeometry], b, d) -> np.ndarray:
    """E (6 x N) with [F; M] = E (b_i Omega_i^2): the force [N] and moment [N m] per newton of
    thrust of each rotor, body axes (docs/conventions.md "Airframes: any rotor set").

    Column i is [a_i; r_i x a_i - s_i (d_i / b_i) a_i]; ``b`` and ``d`` [N s^2, N m s^2] are
    scalars or one per rotor.
    """
    n = len(rotors)
    b = np.broadcast_to(np.asarray(b, float), (n,))
    d = np.broadcast_to(np.asarray(d, float), (n,))
    columns = []
    for rotor, b_i, d_i in zip(rotors, b, d):
        r, a = np.array(rotor.position), np.array(rotor.axis)
        columns.append(np.concatenate([a, np.cross(r, a) - rotor.spin * (d_i / b_i) * a]))
    return np.array(columns).T


def is_axial(rotors: Sequence[RotorGeometry]) -> bool:
    """Whether every rotor thrusts along +z_B exactly (the airframes of the paper's kind)."""
    return all(r.axis == DEFAULT_AXIS for r in rotors)


def controllable_rows(rotors: Sequence[RotorGeometry]) -> slice:
    """The rows of E an allocation controls: all six (force and moment) where a rotor is tilted,
    else thrust along z_B and the three moments (rows 2..5)."""
    return slice(2, 6) if is_axial(rotors) else slice(0, 6)


def effectiveness_rank(matrix: np.ndarray) -> int:
    """Numerical rank of an effectiveness matrix (singular values above RANK_TOLERANCE of the largest)."""
    if matrix.size == 0:
        return 0
    s = np.linalg.svd(matrix, compute_uv=False)
    return int(np.sum(s > RANK_TOLERANCE * s[0])) if s[0] > 0 else 0


def thrust_capacity(matrix: np.ndarray, max_thrusts, direction, moment=(0.0, 0.0, 0.0)) -> tuple[float, np.ndarray]:
    """The largest force [N] the rotors can give along ``direction`` with their moment held at
    ``moment`` [N m] (0 at hover; in steady flight the trim's, which balances the aerodynamic
    moments) and no force across it (docs/conventions.md "Trim with N rotors", the trim's
    max_thrust).

    The linear programme over the rotor thrusts t [N] (SciPy's HiGHS)::

        maximise  d^T E_F t    subject to  E_M t = moment,  P^T E_F t = 0,  0 <= t_i <= max_thrusts[i]

    E = [E_F; E_M] the effectiveness matrix (6 x N, :func:`effectiveness_matrix`), d the unit
    vector of ``direction`` (body axes) and P two unit vectors across it.  A rotor that has
    failed has the maximum 0.  For rotors along z_B that balance at full speed it is the sum of
    the maxima; a centre of mass nearer some rotors, or tilted rotors, give less.  Returns the
    force and the thrusts that give it; NaN and None where no thrusts within the maxima hold the
    moment (a trim beyond the actuator limits).
    """
    d, across = _direction_and_across(direction)
    force, moments = matrix[:3], matrix[3:]
    target = np.concatenate([np.asarray(moment, float), np.zeros(2)])
    t = _linear_programme(d @ force, np.vstack([moments, across.T @ force]), target, max_thrusts, feasible_only=True)
    if t is None:
        return math.nan, None
    return float(d @ force @ t), t


def moment_authority(matrix: np.ndarray, max_thrusts, direction, thrust: float, moment=(0.0, 0.0, 0.0)) -> np.ndarray:
    """How far the rotors can move each body moment [N m] from ``moment`` (the trim's: 0 at
    hover), one axis at a time, with the force along ``direction`` (body axes) held at ``thrust``
    [N] and the other two moments held (docs/conventions.md "Trim with N rotors"): the control
    authority at a trim.  Rows x, y, z (roll, pitch, yaw); columns the least and the largest
    change.  Six linear programmes as :func:`thrust_capacity`'s, over 0 <= t_i <= max_thrusts[i];
    the force across ``direction`` is left free (tilted rotors may push sideways, which the
    attitude then corrects), so that on rotors along z_B these are the four balances of thrust
    and moments that Du, Quan and Cai's (2015) available control authority index measures.
    Where the trim's thrusts hold the wrench (a trim within the limits) 0 lies in every range.
    A range with 0 at one end puts the trim on the edge of the wrenches the rotors can give: they
    can turn the vehicle about that axis one way only (for rotors along z_B, Du et al.'s index is
    then 0: not controllable).  NaN where no thrusts within the maxima hold the rest.
    """
    d, _ = _direction_and_across(direction)
    force, moments = matrix[:3], matrix[3:]
    held_moment = np.asarray(moment, float)
    out = np.full((3, 2), np.nan)
    for axis in range(3):
        others = [k for k in range(3) if k != axis]
        rows = np.vstack([d @ force, moments[others]])
        target = np.concatenate([[thrust], held_moment[others]])
        for column, sign in ((0, -1.0), (1, 1.0)):
            t = _linear_programme(sign * moments[axis], rows, target, max_thrusts, feasible_only=True)
            if t is not None:
                out[axis, column] = float(moments[axis] @ t) - held_moment[axis]
    # a bound that is 0 but for the rounding of the vertex's solve (1e-16 N m) prints as 0
    scale = float(np.abs(moments).max() * np.sum(max_thrusts))
    out[np.abs(out) <= AUTHORITY_ROUNDING * scale] = 0.0
    return out


def balanced_shares(matrix: np.ndarray, b) -> np.ndarray:
    """The thrusts s >= 0 [N per newton] that give one newton up (+z_B) with no force across it
    and no moment, E s = (0, 0, 1, 0, 0, 0), of least sum_i (s_i / b_i)^2: the hover trim's
    objective, sum_i Omega_i^4 (docs/conventions.md "Trim with N rotors"), so that a thrust T
    split as T s flies as the trim shares the weight.  A thrust of T then has rotor speeds
    sqrt(T s_i / b_i).  ``b`` [N s^2] is each rotor's thrust factor.

    SciPy's SLSQP finds the rotors that carry thrust; the weighted least-norm solution on them is
    then solved exactly (a pseudo-inverse), so that the shares hold the balance to the rounding.

    Raises
    ------
    ValueError
        Where no thrusts >= 0 give a vertical force with the moments balanced.
    """
    from scipy import optimize

    b = np.asarray(b, float)
    target = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    scaled = matrix * b  # in y = s / b: E diag(b) y = target, least |y|^2
    start = np.linalg.lstsq(scaled, target, rcond=None)[0]
    y, solver_note = start, ""
    if np.any(start < 0.0):
        found = optimize.minimize(
            lambda v: v @ v,
            np.maximum(start, 0.0),
            jac=lambda v: 2.0 * v,
            constraints=[{"type": "eq", "fun": lambda v: scaled @ v - target, "jac": lambda v: scaled}],
            bounds=[(0.0, None)] * len(b),
            method="SLSQP",
            options={"ftol": 1e-15, "maxiter": 500},
        )
        if not found.success:
            solver_note = f" (SLSQP: {found.message})"
        y = np.zeros(len(b))
        carrying = found.x > SHARE_ROUNDING * max(float(found.x.max()), 1e-300)
        y[carrying] = np.linalg.lstsq(scaled[:, carrying], target, rcond=None)[0]
    residual = float(np.max(np.abs(scaled @ y - target)))
    if not _shares_hold(y, residual):
        raise ValueError("no thrusts >= 0 give a vertical force with the moments balanced" + solver_note)
    return b * np.maximum(y, 0.0)  # a share of -1e-17 is a rotor at rest


def _shares_hold(y: np.ndarray, residual: float) -> bool:
    """Whether shares ``y`` (>= 0 to the rounding) hold the balance to ``SHARE_ROUNDING``."""
    return bool(np.all(y >= -SHARE_ROUNDING * max(float(np.abs(y).max()), 1e-300)) and residual <= SHARE_ROUNDING)


def _direction_and_across(direction) -> tuple[np.ndarray, np.ndarray]:
    """The unit vector of ``direction`` and two unit vectors across it (3 x 2, orthonormal)."""
    from scipy import linalg  # not at the top: the loader imports this module

    d = np.asarray(direction, float)
    norm = float(np.linalg.norm(d))
    if not np.isfinite(norm) or norm == 0.0:
        raise ValueError(f"the direction {d.tolist()} has no length")
    d = d / norm
    return d, linalg.null_space(d[None, :])


def _linear_programme(gain, rows, target, max_thrusts, feasible_only: bool = False) -> np.ndarray | None:
    """The thrusts 0 <= t <= max_thrusts with rows t = target that maximise gain^T t (HiGHS); None
    where none hold the rows and ``feasible_only`` (else that is a solver failure)."""
    from scipy import optimize

    result = optimize.linprog(
        -np.asarray(gain), A_eq=rows, b_eq=target, bounds=[(0.0, float(t)) for t in max_thrusts], method="highs"
    )
    if result.status == 2 and feasible_only:
        return None
    if result.status != 0:  # bounded by the box; infeasible only where the caller allows it
        raise RuntimeError(f"HiGHS did not solve the thrusts' linear programme ({result.message})")
    return result.x


# --- reading [[rotor]] tables ---------------------------------------------------------------------
def parse_rotor_tables(
    tables,
    source: str,
    length_to_si: Callable[[object, str], float],
    coefficient_to_si: Callable[[object, str], float],
) -> tuple[RotorGeometry, ...]:
    """The rotors of a file's ``[[rotor]]`` array, checked; ``length_to_si(value, key)`` reads one
    position component (a number in m or a string with a unit) and ``coefficient_to_si(value,
    key)`` one coefficient (``key`` is ``rotor[i].CT``), each raising ParameterError.

    Raises
    ------
    ParameterError
        One line naming ``rotor[i].key`` (i from 1) and the value: not an array of tables,
        fewer than 1 or more than MAX_ROTORS rotors, an unknown key, a position or axis that is
        not three finite numbers, a zero axis, a spin other than +1 or -1, a quantity given twice
        (``b`` with the propeller's ``D`` or ``CT``, ``d`` with ``D`` or ``CP``), or two rotors at
        the same position with the same axis.
    """
    if not isinstance(tables, list) or not all(isinstance(t, dict) for t in tables):
        raise ParameterError(
            source, "rotor", NO_VALUE, "must be an array of tables, one [[rotor]] per rotor (position, axis, spin)"
        )
    if not 1 <= len(tables) <= MAX_ROTORS:
        raise ParameterError(
            source, "rotor", NO_VALUE, f"{len(tables)} rotors; an airframe has 1 to {MAX_ROTORS} [[rotor]] tables"
        )
    rotors = []
    for i, table in enumerate(tables, start=1):
        where = f"rotor[{i}]"
        for key in table:
            if key not in ROTOR_KEYS:
                raise ParameterError(
                    source, f"{where}.{key}", table[key], "unknown key; a [[rotor]] has " + ", ".join(ROTOR_KEYS)
                )
        if "position" not in table:
            raise ParameterError(source, f"{where}.position", NO_VALUE, "missing; give position = [x, y, z] [m]")
        position = _vector(table["position"], f"{where}.position", source, length_to_si)
        axis = _vector(table.get("axis", list(DEFAULT_AXIS)), f"{where}.axis", source, _plain_number)
        norm = math.sqrt(sum(c * c for c in axis))
        if norm == 0.0:
            raise ParameterError(
                source, f"{where}.axis", table["axis"], "is zero; give the rotor's thrust direction (e.g. [0, 0, 1])"
            )
        if "spin" not in table:
            raise ParameterError(source, f"{where}.spin", NO_VALUE, "missing; give spin = +1 or -1")
        spin = table["spin"]
        if isinstance(spin, bool) or spin not in (1, -1):
            raise ParameterError(
                source,
                f"{where}.spin",
                spin,
                "must be +1 (counter-clockwise seen from the side the thrust points to) or -1 (clockwise)",
            )
        unit = tuple(c / norm for c in axis) if norm != 1.0 else axis
        for factor, parts in _EXCLUSIVE.items():
            clash = [k for k in parts if k in table]
            if factor in table and clash:
                raise ParameterError(
                    source,
                    f"{where}.{factor}",
                    table[factor],
                    f"given together with {where}.{clash[0]}, which also sets it; give {factor} or the "
                    f"propeller ({', '.join(parts)}), not both",
                )
        coefficients = tuple(
            (key, coefficient_to_si(table[key], f"{where}.{key}")) for key in ROTOR_COEFFICIENTS if key in table
        )
        rotors.append(RotorGeometry(i, position, tuple(0.0 if c == 0 else c for c in unit), int(spin), coefficients))
    for j, later in enumerate(rotors):
        for earlier in rotors[:j]:
            apart = math.dist(later.position, earlier.position)
            same_axis = 1.0 - float(np.dot(later.axis, earlier.axis)) < SAME_POSITION_TOLERANCE
            if apart < SAME_POSITION_TOLERANCE and same_axis:
                raise ParameterError(
                    source,
                    f"rotor[{later.index}].position",
                    list(later.position),
                    f"rotor {earlier.index} is at the same position with the same axis; two rotors cannot share "
                    "a disc (a coaxial pair has different z or opposite axes)",
                )
    return tuple(rotors)


def _plain_number(value, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError("a number")
    return float(value)


def _vector(value, key: str, source: str, component: Callable[[object, str], float]) -> tuple[float, float, float]:
    if not isinstance(value, list) or len(value) != 3:
        raise ParameterError(source, key, value, "must be an array of three numbers [x, y, z] in body axes")
    out = []
    for axis, item in zip("xyz", value):
        try:
            number = component(item, key)
        except ParameterError as exc:
            raise ParameterError(
                source, key, value, f"its {axis} component {toml_literal(item)}: {exc.reason}"
            ) from None
        except ValueError:
            raise ParameterError(
                source, key, value, f"its {axis} component {toml_literal(item)} is not a number"
            ) from None
        if not math.isfinite(number):
            raise ParameterError(source, key, value, f"its {axis} component must be finite (not NaN or inf)")
        out.append(0.0 if number == 0 else number)
    return tuple(out)
