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

from quadgen.model.errors import NO_VALUE, ParameterError

MAX_ROTORS = 16  # a documented bound: the largest airframe a file may describe
ROTOR_KEYS = ("position", "axis", "spin")
DEFAULT_AXIS = (0.0, 0.0, 1.0)
# Two rotors closer than this [m] with axes closer than this (1 - cos) are one rotor twice.
SAME_POSITION_TOLERANCE = 1e-9
# A rotor set whose effectiveness matrix has a singular value below this fraction of the largest
# cannot set thrust and the three moments independently (rank-deficient allocation).
RANK_TOLERANCE = 1e-9

# The paper's vehicle: rotor i of the '+' frame at angle PLUS_ANGLES_DEG[i] from +x_B about z_B,
# rotor 1 front, 2 right, 3 rear, 4 left; spins -1, +1, -1, +1 (rotors 1 and 3 clockwise, paper
# section II).  The 'x' frame turns the same rotors by +45 degrees about z_B.
PLUS_ANGLES_DEG = (0.0, -90.0, 180.0, 90.0)
SHORTHAND_SPINS = (-1, 1, -1, 1)
FRAME_TURN_DEG = {"plus": 0.0, "x": 45.0}


@dataclass(frozen=True)
class RotorGeometry:
    """One rotor, numerically: body-frame position [m], unit thrust axis, spin (+1 / -1).

    The rotor's angular velocity is ``spin * Omega * axis``; its thrust ``b Omega^2 axis``; the
    reaction of its drag torque on the body ``-spin d Omega^2 axis``.
    """

    index: int
    position: tuple[float, float, float]
    axis: tuple[float, float, float]
    spin: int

    def as_table(self) -> dict:
        """The ``[[rotor]]`` table that reads back as this rotor."""
        return {"position": list(self.position), "axis": list(self.axis), "spin": self.spin}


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


# --- reading [[rotor]] tables ---------------------------------------------------------------------
def parse_rotor_tables(tables, source: str, length_to_si: Callable[[object, str], float]) -> tuple[RotorGeometry, ...]:
    """The rotors of a file's ``[[rotor]]`` array, checked; ``length_to_si(value, key)`` reads one
    position component (a number in m or a string with a unit) and raises ParameterError.

    Raises
    ------
    ParameterError
        One line naming ``rotor[i].key`` (i from 1) and the value: not an array of tables,
        fewer than 1 or more than MAX_ROTORS rotors, an unknown key, a position or axis that is
        not three finite numbers, a zero axis, a spin other than +1 or -1, or two rotors at the
        same position with the same axis.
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
        rotors.append(RotorGeometry(i, position, tuple(0.0 if c == 0 else c for c in unit), int(spin)))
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
            raise ParameterError(source, key, value, f"its {axis} component {item!r}: {exc.reason}") from None
        except ValueError:
            raise ParameterError(source, key, value, f"its {axis} component {item!r} is not a number") from None
        if not math.isfinite(number):
            raise ParameterError(source, key, value, f"its {axis} component must be finite (not NaN or inf)")
        out.append(0.0 if number == 0 else number)
    return tuple(out)
