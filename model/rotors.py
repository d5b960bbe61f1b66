"""Rotor layout, rotor forces and the mixer (docs/conventions.md: "Rotor layout and spin
directions", "Forces, torques and the mixer").

Paper eqs. (7), (8), (15)-(17).  The mixer is derived from each rotor's position and spin
direction, not typed in: thrust T_i = b Omega_i^2 along +z_B at r_i gives the moment
r_i x (T_i z_B); the drag torque Q_i = d Omega_i^2 reacts on the body as -s_i Q_i about z_B.
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from quadgen.model.frames import rot_z

N_ROTORS = 4

# '+' frame, rotor i at angle ANGLES_PLUS[i] from +x_B about z_B (docs/conventions.md):
# rotor 1 at +x_B, 2 at -y_B, 3 at -x_B, 4 at +y_B.
_ANGLES_PLUS = (0, -sp.pi / 2, sp.pi, sp.pi / 2)
# Spin direction s_i: +1 counter-clockwise seen from above (spin vector +z_B), -1 clockwise.
# Paper section II: rotors 1 and 3 clockwise, 2 and 4 counter-clockwise.
SPIN_DIRECTIONS = (-1, 1, -1, 1)
# The 'x' frame turns the same rotors by +45 degrees about z_B.
FRAME_ROTATION = {"plus": sp.Integer(0), "x": sp.pi / 4}


@dataclass(frozen=True)
class Rotor:
    """One rotor: position in the body frame [m] and spin direction s (+1 CCW, -1 CW)."""

    index: int
    position: sp.Matrix
    spin: int


def rotor_layout(frame: str, arm_length: sp.Expr) -> tuple[Rotor, ...]:
    """The four rotors of a '+' or 'x' frame with arm length l [m]."""
    turn = FRAME_ROTATION[frame]
    rotors = []
    for i, (angle, spin) in enumerate(zip(_ANGLES_PLUS, SPIN_DIRECTIONS), start=1):
        position = rot_z(turn) * sp.Matrix([arm_length * sp.cos(angle), arm_length * sp.sin(angle), 0])
        rotors.append(Rotor(i, position, spin))
    return tuple(rotors)


def mixer_matrix(rotors, b: sp.Expr, d: sp.Expr) -> sp.Matrix:
    """M with [T, tau_x, tau_y, tau_z] = M [Omega_1^2 .. Omega_4^2]  (paper eq. 7).

    Row 1 is the total thrust [N]; rows 2-4 the body moments [N m] from r_i x (b Omega_i^2 z_B)
    and the drag reaction -s_i d Omega_i^2 z_B.
    """
    ez = sp.Matrix([0, 0, 1])
    columns = []
    for rotor in rotors:
        moment = rotor.position.cross(b * ez) - rotor.spin * d * ez
        columns.append(sp.Matrix([b, moment[0], moment[1], moment[2]]))
    return sp.Matrix.hstack(*columns)


def residual_rotor_speed(rotors, speeds) -> sp.Expr:
    """Omega_r = sum_i s_i Omega_i [rad/s], the net spin about +z_B (paper eq. 8)."""
    return sp.Add(*[rotor.spin * w for rotor, w in zip(rotors, speeds)])


def spin_up_reaction(rotors, rotating_inertia: sp.Expr, accelerations) -> sp.Matrix:
    """Reaction on the body of the rotors' angular acceleration [N m], in body axes.

    The rotors' angular momentum is h = J sum_i(s_i Omega_i) z_B; its reaction is
    -dh/dt = -omega x h - J sum_i(s_i Omega_i_dot) z_B (docs/conventions.md, "Rotor angular
    momentum and the spin-up reaction").  This is the second term, (0, 0, -J sum_i s_i Omega_i_dot); the first is
    :func:`gyroscopic_torque`.  ``accelerations`` are the Omega_i_dot [rad/s^2] of rotors 1..4.
    """
    net = sp.Add(*[rotor.spin * a for rotor, a in zip(rotors, accelerations, strict=True)])
    return sp.Matrix([0, 0, -rotating_inertia * net])


def gyroscopic_torque(omega: sp.Matrix, rotating_inertia: sp.Expr, omega_r: sp.Expr) -> sp.Matrix:
    """Gyroscopic torque of the spinning rotors on the body [N m] (paper eq. 6).

    -omega x (J Omega_r z_B), with omega the body angular velocity [rad/s] and J the whole
    rotating inertia of one rotor [kg m^2].
    """
    return -omega.cross(sp.Matrix([0, 0, rotating_inertia * omega_r]))
