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

    inertia: 3x3 [kg m^2], diagonal (principal axes) or with products of inertia (then I^-1
    symbolic); omega [rad/s]; torque [N m].

    Principal axes are written in the factored form an embedded expert writes (eqs. 3-5 divided
    through by the moment):

        p_dot = q r (Iy - Iz)/Ix + tau_x/Ix,  q_dot = r p (Iz - Ix)/Iy + tau_y/Iy,
        r_dot = p q (Ix - Iy)/Iz + tau_z/Iz,

    with each term of tau_k divided by its moment (tau_x/Ix = sum_i tau_x,i/Ix).  The inertia
    quotients depend on the parameters only, so the C computes them once (folded by the
    compiler) and a stage costs two multiplications per axis, no division on the state
    (codegen/sympy_to_casadi.py forms a product's parameter-only factors first); the quotients
    tau_x,i/Ix that depend on the inputs only are the same in the four stages of an RK4 step.
    """
    if inertia.is_diagonal():
        moments = [inertia[k, k] for k in range(3)]
        rates = [omega[k] for k in range(3)]
        out = []
        for k in range(3):
            i, j = (k + 1) % 3, (k + 2) % 3
            coupling = (moments[i] - moments[j]) / moments[k] * rates[i] * rates[j]
            out.append(coupling + sp.Add(*(term / moments[k] for term in sp.Add.make_args(torque[k]))))
        return sp.Matrix(out)
    rhs = torque - omega.cross(inertia * omega)
    return inertia.inv() * rhs
