"""The rotors of the derivation, the wrench they give and the allocation matrices (docs/conventions.md:
"Rotor layout and spin directions", "Forces, torques and the mixer", "Airframes: any rotor set").

Paper eqs. (6)-(8), (15)-(17), for any rotor set.  Rotor i at r_i with unit axis a_i and spin s_i
turning at Omega_i gives (nothing is typed in; every matrix is derived from the geometry):

* the force b_i Omega_i^2 a_i [N] and the moment r_i x (b_i Omega_i^2 a_i) - s_i d_i Omega_i^2 a_i
  [N m], the second term the reaction of its drag torque;
* its angular momentum J_i s_i Omega_i a_i, whose reaction on the body is the gyroscopic torque
  and the spin-up reaction.

b_i, d_i and J_i are the airframe's ``b``, ``d`` and ``J_rot`` unless the rotor's table gives
its own (then the parameters ``rotor<i>_b``, ``rotor<i>_d``, ``rotor<i>_J_rot``).

The paper's vehicle (``frame = "plus" | "x"``) is :func:`rotor_layout`: four rotors along z_B at
arm length l, their positions exact expressions of l.  A ``[[rotor]]`` airframe is
:func:`table_layout`: each non-zero coordinate of a position or axis is a named parameter
(``rotor3_x`` [m], ``axis3_y`` [1]), so that the generated code holds no geometric number but
0 and 1.
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from quadgen.model.airframe import PLUS_ANGLES_DEG, SHORTHAND_SPINS
from quadgen.model.frames import rot_z

EZ = sp.ImmutableMatrix([0, 0, 1])
# '+' frame, rotor i at angle _ANGLES_PLUS[i] from +x_B about z_B (docs/conventions.md):
# rotor 1 at +x_B, 2 at -y_B, 3 at -x_B, 4 at +y_B; the exact angles of PLUS_ANGLES_DEG.
_ANGLES_PLUS = tuple(sp.pi * sp.Rational(int(a), 180) for a in PLUS_ANGLES_DEG)
# Spin direction s_i: +1 counter-clockwise seen from above (spin vector +z_B), -1 clockwise.
# Paper section II: rotors 1 and 3 clockwise, 2 and 4 counter-clockwise.
SPIN_DIRECTIONS = SHORTHAND_SPINS
# The 'x' frame turns the same rotors by +45 degrees about z_B.
FRAME_ROTATION = {"plus": sp.Integer(0), "x": sp.pi / 4}


# The airframe's coefficients, shared by every rotor without its own (parameters of f).
THRUST_FACTOR, DRAG_FACTOR, ROTATING_INERTIA = (sp.Symbol(n, real=True) for n in ("b", "d", "J_rot"))


@dataclass(frozen=True)
class Rotor:
    """One rotor of the derivation: position r [m] and unit thrust axis a in the body frame (SymPy
    column vectors of numbers and parameter symbols), spin direction s (+1 CCW, -1 CW seen
    from the side the thrust points to), and its thrust factor b [N s^2], drag-torque factor d
    [N m s^2] and rotating inertia J [kg m^2]: the airframe's symbols ``b``, ``d``, ``J_rot``, or
    the rotor's own (``rotor3_b``) where its table gives them."""

    index: int
    position: sp.Matrix
    spin: int
    axis: sp.ImmutableMatrix = EZ
    b: sp.Expr = THRUST_FACTOR
    d: sp.Expr = DRAG_FACTOR
    J: sp.Expr = ROTATING_INERTIA


@dataclass(frozen=True)
class GeometrySymbol:
    """A parameter of f that a ``[[rotor]]`` table gives: one coordinate of a position or an axis."""

    name: str
    unit: str
    description: str
    value: float


def rotor_layout(frame: str, arm_length: sp.Expr) -> tuple[Rotor, ...]:
    """The four rotors of a '+' or 'x' frame with arm length l [m]."""
    turn = FRAME_ROTATION[frame]
    rotors = []
    for i, (angle, spin) in enumerate(zip(_ANGLES_PLUS, SPIN_DIRECTIONS), start=1):
        position = rot_z(turn) * sp.Matrix([arm_length * sp.cos(angle), arm_length * sp.sin(angle), 0])
        rotors.append(Rotor(i, position, spin))
    return tuple(rotors)


# A rotor's own coefficients as parameters of f: (symbol suffix, unit, what, the file keys that
# give it, the RotorCoefficients field of its value).
_OWN_COEFFICIENTS = (
    ("b", "N*s^2", "thrust factor per (rad/s)^2", ("b", "D", "CT"), "b"),
    ("d", "N*m*s^2", "drag-torque factor per (rad/s)^2", ("d", "D", "CP"), "d"),
    ("J_rot", "kg*m^2", "rotating inertia, Jr + its propeller's J", ("J",), "J_rot"),
)


def table_layout(geometry, coefficients) -> tuple[tuple[Rotor, ...], tuple[GeometrySymbol, ...]]:
    """The rotors of ``[[rotor]]`` tables (:class:`quadgen.model.airframe.RotorGeometry`), with the
    parameters they introduce; ``coefficients`` are the rotors' numeric b, d and J_rot
    (:class:`quadgen.model.airframe.RotorCoefficients`, ``Parameters.rotor_coefficients``).

    A coordinate that is exactly 0 stays 0, and an axis coordinate of exactly +-1 stays +-1 (so a
    rotor along z_B has the structure of the paper's); every other coordinate is the symbol of a
    parameter whose value is the file's (the axis normalised).  A coefficient the rotor's table
    gives (its own b, or a propeller D, CT, CP that sets it) is the parameter ``rotor<i>_b``
    (``_d``, ``_J_rot``); the others are the airframe's ``b``, ``d``, ``J_rot``.
    """
    rotors, symbols = [], []
    for g, numbers in zip(geometry, coefficients, strict=True):

        def coordinate(value, name, unit, what, structural):
            if value == 0.0 or value in structural:
                return sp.Integer(int(value))
            symbols.append(GeometrySymbol(name, unit, what, float(value)))
            return sp.Symbol(name, real=True)

        position = sp.Matrix(
            [
                coordinate(c, f"rotor{g.index}_{a}", "m", f"rotor {g.index} position, {a}_B", ())
                for a, c in zip("xyz", g.position)
            ]
        )
        axis = sp.ImmutableMatrix(
            [
                coordinate(c, f"axis{g.index}_{a}", "1", f"rotor {g.index} thrust axis, {a}_B component", (1.0, -1.0))
                for a, c in zip("xyz", g.axis)
            ]
        )
        own = {}
        for suffix, unit, what, keys, field in _OWN_COEFFICIENTS:
            if g.own(*keys):
                name = f"rotor{g.index}_{suffix}"
                symbols.append(GeometrySymbol(name, unit, f"rotor {g.index} {what}", float(getattr(numbers, field))))
                own[suffix if suffix != "J_rot" else "J"] = sp.Symbol(name, real=True)
        rotors.append(Rotor(g.index, position, g.spin, axis, **own))
    return tuple(rotors), tuple(symbols)


def is_axial(rotors) -> bool:
    """Whether every rotor's axis is +z_B exactly: the wrench is then [T, tau] with T along z_B."""
    return all(rotor.axis == EZ for rotor in rotors)


def wrench_matrix(rotors) -> sp.Matrix:
    """W (6 x N) with [F; M] = W [Omega_1^2 .. Omega_N^2]: force [N] and moment [N m], body axes.

    Column i is [b_i a_i; r_i x (b_i a_i) - s_i d_i a_i] (module docstring).
    """
    columns = []
    for rotor in rotors:
        force = rotor.b * sp.Matrix(rotor.axis)
        moment = rotor.position.cross(force) - rotor.spin * rotor.d * sp.Matrix(rotor.axis)
        columns.append(force.col_join(moment))
    return sp.Matrix.hstack(*columns)


def mixer_matrix(rotors) -> sp.Matrix:
    """M with [T, tau_x, tau_y, tau_z] = M [Omega_1^2 .. Omega_N^2] (paper eq. 7), for rotors
    along z_B: rows F_z, M_x, M_y, M_z of :func:`wrench_matrix`.

    Row 1 is the total thrust [N]; rows 2-4 the body moments [N m] from r_i x (b_i Omega_i^2 z_B)
    and the drag reaction -s_i d_i Omega_i^2 z_B.
    """
    ez = sp.Matrix(EZ)
    columns = []
    for rotor in rotors:
        moment = rotor.position.cross(rotor.b * ez) - rotor.spin * rotor.d * ez
        columns.append(sp.Matrix([rotor.b, moment[0], moment[1], moment[2]]))
    return sp.Matrix.hstack(*columns)


def effectiveness_matrix(rotors) -> sp.Matrix:
    """E (6 x N) = d[F; M] / d(b_i Omega_i^2): column i is [a_i; r_i x a_i - s_i (d_i / b_i) a_i],
    the force [N] and moment [N m] per newton of rotor i's thrust (PX4's control-allocation
    matrix in body FLU axes)."""
    w = wrench_matrix(rotors)
    return sp.Matrix.hstack(
        *[w[:, i].applyfunc(lambda e, b=rotor.b: sp.cancel(e / b)) for i, rotor in enumerate(rotors)]
    )


def common_inertia(rotors) -> sp.Expr | None:
    """The rotating inertia J every rotor shares (``J_rot``), or None where a rotor has its own.

    With a common J the rotors' angular momentum is J sum_i s_i Omega_i a_i and the model carries
    the sum (the residual speed Omega_r of eq. 8 for rotors along z_B); otherwise it carries the
    momentum sum_i J_i s_i Omega_i a_i [N m s] itself.
    """
    first = rotors[0].J
    return first if all(rotor.J == first for rotor in rotors) else None


def residual_rotor_speed(rotors, speeds) -> sp.Expr:
    """Omega_r = sum_i s_i Omega_i [rad/s], the net spin about +z_B (paper eq. 8)."""
    return sp.Add(*[rotor.spin * w for rotor, w in zip(rotors, speeds)])


def rotor_momentum_direction(rotors, speeds) -> sp.Matrix:
    """sum_i s_i Omega_i a_i [rad/s]: the rotors' angular momentum divided by their common J
    (Omega_r z_B for rotors along z_B, eq. 8); sum_i J_i s_i Omega_i a_i [N m s], the momentum
    itself, where the rotors' J differ (:func:`common_inertia`)."""
    weights = [1] * len(rotors) if common_inertia(rotors) is not None else [rotor.J for rotor in rotors]
    return sp.Matrix.hstack(
        *[j * rotor.spin * w * sp.Matrix(rotor.axis) for j, rotor, w in zip(weights, rotors, speeds)]
    ) * sp.ones(len(rotors), 1)


def spin_up_reaction(rotors, accelerations) -> sp.Matrix:
    """Reaction on the body of the rotors' angular acceleration [N m], in body axes.

    The rotors' angular momentum is h = sum_i J_i s_i Omega_i a_i; its reaction is
    -dh/dt = -omega x h - sum_i J_i s_i Omega_i_dot a_i (docs/conventions.md, "Rotor angular
    momentum and the spin-up reaction").  This is the second term, (0, 0, -J sum_i s_i Omega_i_dot)
    for rotors along z_B with a common J; the first is :func:`gyroscopic_torque`.
    ``accelerations`` are the Omega_i_dot [rad/s^2] of rotors 1..N.
    """
    common = common_inertia(rotors)
    if common is None:
        return -rotor_momentum_direction(rotors, list(accelerations))
    if is_axial(rotors):
        net = sp.Add(*[rotor.spin * a for rotor, a in zip(rotors, accelerations, strict=True)])
        return sp.Matrix([0, 0, -common * net])
    return -common * rotor_momentum_direction(rotors, list(accelerations))


def gyroscopic_torque(omega: sp.Matrix, rotating_inertia: sp.Expr, omega_r) -> sp.Matrix:
    """Gyroscopic torque of the spinning rotors on the body [N m] (paper eq. 6).

    -omega x (J Omega_r z_B), with omega the body angular velocity [rad/s] and J the whole
    rotating inertia of one rotor [kg m^2]; ``omega_r`` is the residual speed Omega_r (rotors
    along z_B) or the vector sum_i s_i Omega_i a_i (:func:`rotor_momentum_direction`).
    """
    if isinstance(omega_r, sp.MatrixBase):
        return -omega.cross(rotating_inertia * sp.Matrix(omega_r))
    return -omega.cross(sp.Matrix([0, 0, rotating_inertia * omega_r]))
