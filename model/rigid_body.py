"""Rigid-body dynamics of the quadrotor: translation (9)-(11) and rotation (3)-(5), (12)-(14).

Two rotational formulations (docs/conventions.md, "The two rotational formulations"):

* ``paper``: Euler's equations (3)-(5) with the body rates p, q, r replaced by the Euler-angle
  rates, plus the gyroscopic torque (6).  This is the form of eqs. (12)-(14).
* ``exact``: omega = W(phi, theta) eta_dot, Euler's equations in the body frame, and
  eta_ddot = W^-1 (omega_dot - W_dot eta_dot).
* ``quaternion`` (docs/conventions.md "Quaternion attitude"): attitude q (scalar first, body to inertial)
  and body rates omega are states; q_dot = 1/2 q (0, omega) and Euler's equations in the body
  frame, with the same torque as the exact form.
"""

from __future__ import annotations

import sympy as sp

from quadgen.model.frames import (
    body_to_inertial,
    euler_rate_matrix,
    euler_rate_matrix_inverse,
    quaternion_product,
    quaternion_to_matrix,
)
from quadgen.model.rotors import gyroscopic_torque

ROTATIONS = ("paper", "exact", "quaternion")
EULER_ROTATIONS = ("paper", "exact")


def translational_acceleration(phi, theta, psi, thrust, m, g) -> sp.Matrix:
    """[x_ddot, y_ddot, z_ddot] [m/s^2] = R (0, 0, T)^T / m - (0, 0, g)^T  (eqs. 9-11).

    T [N] is the total thrust along +z_B; R = Rz Ry Rx maps body to inertial coordinates.
    """
    r = body_to_inertial(phi, theta, psi)
    return r[:, 2] * thrust / m - sp.Matrix([0, 0, g])


def translational_acceleration_quaternion(q, thrust, m, g) -> sp.Matrix:
    """[x_ddot, y_ddot, z_ddot] [m/s^2] = R(q) (0, 0, T)^T / m - (0, 0, g)^T (eqs. 9-11 with R(q))."""
    return quaternion_to_matrix(q)[:, 2] * thrust / m - sp.Matrix([0, 0, g])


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


def angular_acceleration(rotation: str, angles, rates, inertia, moments, rotating_inertia, omega_r) -> sp.Matrix:
    """Euler-angle accelerations [phi_ddot, theta_ddot, psi_ddot] [rad/s^2].

    Parameters
    ----------
    rotation : "paper" | "exact" (the quaternion form has body rates, see
        :func:`body_rate_acceleration`)
    angles : (phi, theta, psi) [rad]
    rates : (phi_dot, theta_dot, psi_dot) [rad/s]
    inertia : 3x3 diagonal [kg m^2]
    moments : 3x1 rotor moments in the body frame [N m] (l U2, l U3, U4 of eqs. 12-14)
    rotating_inertia : J of one rotor [kg m^2]
    omega_r : residual rotor speed, eq. (8) [rad/s]
    """
    phi, theta, _psi = angles
    eta_dot = sp.Matrix(rates)
    if rotation == "paper":
        omega = eta_dot
        torque = moments + gyroscopic_torque(omega, rotating_inertia, omega_r)
        return euler_equations(inertia, omega, torque)
    if rotation == "exact":
        w = euler_rate_matrix(phi, theta)
        omega = w * eta_dot
        omega_dot = body_rate_acceleration(inertia, omega, moments, rotating_inertia, omega_r)
        w_dot = w.diff(phi) * rates[0] + w.diff(theta) * rates[1]
        return euler_rate_matrix_inverse(phi, theta) * (omega_dot - w_dot * eta_dot)
    raise ValueError(f"rotation must be one of {EULER_ROTATIONS}, not {rotation!r}")
