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
    Where the body rates are symbols, the terms linear in one rate of the coupling are gathered
    on that rate (:func:`gathered_on_rate`): with the gyroscopic torque (6),
    p_dot = q (r (Iy - Iz)/Ix - J_rot Omega_r/Ix) + tau_x/Ix, the expert's form, one
    multiplication fewer per roll and pitch axis and stage (yaw has no gyroscopic term).
    """
    if inertia.is_diagonal():
        moments = [inertia[k, k] for k in range(3)]
        rates = [omega[k] for k in range(3)]
        out = []
        for k in range(3):
            i, j = (k + 1) % 3, (k + 2) % 3
            coupling = (moments[i] - moments[j]) / moments[k] * rates[i] * rates[j]
            rate_k = coupling + sp.Add(*(term / moments[k] for term in sp.Add.make_args(torque[k])))
            out.append(gathered_on_rate(rate_k, (rates[i], rates[j])))
        return sp.Matrix(out)
    rhs = torque - omega.cross(inertia * omega)
    return inertia.inv() * rhs


def gathered_on_rate(expr, rates) -> sp.Expr:
    """``expr`` with its terms of the form rate * (factor free of that rate) gathered into one
    product rate * (sum of the factors), on the rate of ``rates`` that has the most such terms
    (the first on a tie); ``expr`` itself where no rate has two, or the rates are not symbols.

    The same value, with fewer multiplications: for eq. (3) with the gyroscopic torque,
    q r (Iy - Iz)/Ix - q J_rot Omega_r/Ix + tau_x/Ix becomes q (r (Iy - Iz)/Ix - J_rot Omega_r/Ix) + tau_x/Ix.
    """
    terms = sp.Add.make_args(expr)
    best, best_factors = None, []
    for rate in rates:
        if not rate.is_Symbol:
            continue
        factors = [_factor_of(term, rate) for term in terms]
        factors = [f for f in factors if f is not None]
        if len(factors) >= 2 and len(factors) > len(best_factors):
            best, best_factors = rate, factors
    if best is None:
        return expr
    rest = [term for term in terms if _factor_of(term, best) is None]
    return sp.Add(best * sp.Add(*best_factors), *rest)


def _factor_of(term, rate):
    """f where ``term`` is rate * f with f free of ``rate``, else None."""
    independent, dependent = term.as_independent(rate, as_Add=False)
    return independent if dependent == rate else None
