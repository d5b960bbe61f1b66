"""Rigid-body rotation: Euler's equations (3)-(5) with the gyroscopic torque (6), and quaternion kinematics."""

from __future__ import annotations

import sympy as sp

from quadgen.model.frames import quaternion_product
from quadgen.model.rotors import gyroscopic_torque


def quaternion_rate(q, omega) -> sp.Matrix:
    """q_dot = 1/2 q (0, omega) [1/s]: q body to inertial, omega [rad/s] the body rate in body axes."""
    return quaternion_product(q, sp.Matrix([0, *omega])) / 2


def body_rate_acceleration(inertia, omega, moments, rotating_inertia, omega_r) -> sp.Matrix:
    """omega_dot [rad/s^2] of the body rates: I omega_dot = tau - omega x (I omega) - omega x h.

    ``moments`` [N m] are the rotor moments in body axes, with the spin-up reaction
    -J sum(s_i Omega_i_dot) z_B already added where the rotor speeds are states; the
    gyroscopic term -omega x (J Omega_r z_B) is added here (docs/conventions.md "Rotor angular momentum
    and the spin-up reaction").
    The exact form's omega_dot is this same expression at omega = W eta_dot.
    """
    omega = sp.Matrix(omega)
    torque = moments + gyroscopic_torque(omega, rotating_inertia, omega_r)
    return euler_equations(inertia, omega, torque)


def euler_equations(inertia: sp.Matrix, omega: sp.Matrix, torque: sp.Matrix) -> sp.Matrix:
    """omega_dot [rad/s^2] = I^-1 (tau - omega x I omega) (eqs. 3-5 for principal axes).

    inertia: 3x3 [kg m^2], diagonal (principal axes: each row divided by its moment) or with
    products of inertia (then I^-1 symbolic); omega [rad/s]; torque [N m].
    """
    rhs = torque - omega.cross(inertia * omega)
    if inertia.is_diagonal():
        return sp.Matrix([rhs[k] / inertia[k, k] for k in range(3)])
    return inertia.inv() * rhs
