"""Aerodynamic effects: parasitic drag, rotor drag, blade flapping and translational lift.

docs/conventions.md, "Aerodynamic effects".  Lumped-parameter
terms that vanish at hover in still air and grow with the airspeed, in body axes:

* air-relative velocity v_a = R^T (v - w), w the wind [m/s] in inertial axes;
* at rotor i, at r_i: v_i = v_a + omega x r_i, omega the body rate [rad/s];
* parasitic drag at the centre of mass: D = -|v_a| C_D v_a, C_D = diag(c_Dx, c_Dy, c_Dz);
* rotor drag (H force) at hub i: H_i = -Omega_i K v_i, K = diag(k_d, k_d, k_z) in the rotor's
  disc frame (k_d in its plane, k_z along its axis a_i);
* blade flapping moment at hub i: M_i = +k_flap Omega_i (v_i x a_i) (nose up into the airflow);
* translational lift: T_i = b Omega_i^2 + k_h |v_i in the disc plane|^2, along a_i.

Each term is written for a rotor along z_B (a_i = z_B, the paper's vehicle) and for any axis a_i;
the general form reduces to the first.

The b Omega_i^2 part of the thrust, its moments and the drag reactions are the mixer's
(:mod:`quadgen.model.rotors`); :func:`aero_wrench` returns what the effects above add to them.
Omega_i is the magnitude of rotor i's speed (rotors do not reverse).
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

# |v| = s / sqrt(max(s, NORM_FLOOR)), s = v . v [m^2/s^2].  For s >= NORM_FLOOR (|v| >= 1e-10
# m/s) this is s / sqrt(s) = sqrt(s) exactly; below, it is s / 1e-10 < |v|, less than 1e-10 m/s
# off (the drag then differs from c_D v^2 by less than c_D 1e-20 N), and 0 at v = 0.  Its
# derivative by algorithmic differentiation is finite everywhere (max takes the derivative of its
# active branch, and ds = 2 v . dv = 0 at v = 0), so the drag D = -|v_a| C_D v_a has the exact
# Jacobian 0 at zero airspeed; sqrt(s) alone has an infinite derivative there, and 0 * inf is
# NaN.  The floor also keeps the derivatives away from underflow: sqrt(max(s, 1e-20)) >= 1e-10,
# whose cube is a normal number in single precision too.  fmax is written by the C emitter.
NORM_FLOOR = sp.Float(1e-20)

_EZ = sp.Matrix([0, 0, 1])


@dataclass(frozen=True)
class AeroCoefficients:
    """The symbols (or values) of the ``[aero]`` table.

    c_D : (c_Dx, c_Dy, c_Dz) [N/(m/s)^2]; k_d, k_z [N/((m/s)(rad/s))]; k_flap
    [N m/((m/s)(rad/s))]; k_h [N/(m/s)^2]; wind : (w_x, w_y, w_z) [m/s], inertial.
    """

    c_D: tuple
    k_d: sp.Expr
    k_z: sp.Expr
    k_flap: sp.Expr
    k_h: sp.Expr
    wind: tuple

    @classmethod
    def from_symbols(cls, sym: dict) -> AeroCoefficients:
        return cls(
            (sym["c_Dx"], sym["c_Dy"], sym["c_Dz"]),
            sym["k_d"],
            sym["k_z"],
            sym["k_flap"],
            sym["k_h"],
            (sym["w_x"], sym["w_y"], sym["w_z"]),
        )


def air_velocity(rotation: sp.Matrix, velocity: sp.Matrix, wind: sp.Matrix) -> sp.Matrix:
    """v_a = R^T (v - w) [m/s], body axes; R maps body to inertial coordinates."""
    return rotation.T * (velocity - wind)


def speed(v: sp.Matrix) -> sp.Expr:
    """|v| [m/s] in the form whose derivative at v = 0 is finite (see :data:`NORM_FLOOR`)."""
    s = (v.T * v)[0, 0]
    return s / sp.sqrt(sp.Max(s, NORM_FLOOR))


def parasitic_drag(v_a: sp.Matrix, c_d) -> sp.Matrix:
    """D = -|v_a| C_D v_a [N], body axes, at the centre of mass."""
    return -speed(v_a) * sp.diag(*c_d) * v_a


def rotor_velocity(v_a: sp.Matrix, omega: sp.Matrix, position: sp.Matrix) -> sp.Matrix:
    """v_i = v_a + omega x r_i [m/s], the air-relative velocity of the hub at r_i."""
    return v_a + omega.cross(position)


def rotor_drag(speed_i: sp.Expr, v_i: sp.Matrix, k_d: sp.Expr, k_z: sp.Expr, axis=_EZ) -> sp.Matrix:
    """H_i = -Omega_i K_i v_i [N] at hub i, K_i = k_d (1 - a_i a_i^T) + k_z a_i a_i^T: k_d in the
    rotor's plane, k_z along its axis a_i (diag(k_d, k_d, k_z) for a rotor along z_B)."""
    if axis == _EZ:
        return -speed_i * sp.diag(k_d, k_d, k_z) * v_i
    a = sp.Matrix(axis)
    axial = (v_i.T * a)[0, 0]
    return -speed_i * (k_d * (v_i - axial * a) + k_z * axial * a)


def flapping_moment(speed_i: sp.Expr, v_i: sp.Matrix, k_flap: sp.Expr, axis=_EZ) -> sp.Matrix:
    """M_i = +k_flap Omega_i (v_i x a_i) [N m] (docs/conventions.md, "Aerodynamic effects").

    The advancing blade lifts more; the flap response lags by 90 degrees, so the disc tilts back,
    away from the relative wind: a small tilt of the disc normal a_i towards -v_hat is the
    rotation (v_hat x a_i), and the hub spring and the tilted thrust turn the body with it.
    Forward airspeed v_i = (V, 0, 0) at a rotor along z_B gives M_y = -k_flap Omega_i V: nose up.
    Only the in-plane part of v_i contributes.  (RotorPy 3.0 and quadgen 0.3 had the opposite
    sign, nose down, a positive feedback with speed.)
    """
    return k_flap * speed_i * v_i.cross(sp.Matrix(axis))


def translational_lift(v_i: sp.Matrix, k_h: sp.Expr, axis=_EZ) -> sp.Expr:
    """k_h |v_i in the rotor plane|^2 [N], the thrust that rotor i gains from in-plane airflow:
    k_h (v_i,x^2 + v_i,y^2) for a rotor along z_B, k_h (|v_i|^2 - (v_i . a_i)^2) in general."""
    if axis == _EZ:
        return k_h * (v_i[0] ** 2 + v_i[1] ** 2)
    axial = (v_i.T * sp.Matrix(axis))[0, 0]
    return k_h * ((v_i.T * v_i)[0, 0] - axial**2)


@dataclass(frozen=True)
class AeroWrench:
    """What the aerodynamic effects add to the mixer's thrust and moments, body axes.

    force : 3x1 [N], sum_i(k_h(...) z_B + H_i) + D.
    moment : 3x1 [N m], sum_i r_i x (k_h(...) z_B + H_i) + sum_i M_i.
    """

    force: sp.Matrix
    moment: sp.Matrix


def aero_wrench(layout, speeds, v_a: sp.Matrix, omega: sp.Matrix, coeffs: AeroCoefficients) -> AeroWrench:
    """The aerodynamic force and moment on the body (module docstring).

    layout : the rotors (:func:`quadgen.model.rotors.rotor_layout`); speeds : Omega_1..4 [rad/s];
    v_a : air-relative velocity, body axes [m/s]; omega : body rate [rad/s].
    """
    force = parasitic_drag(v_a, coeffs.c_D)
    moment = sp.zeros(3, 1)
    for rotor, speed_i in zip(layout, speeds, strict=True):
        v_i = rotor_velocity(v_a, omega, rotor.position)
        a = rotor.axis
        lift = translational_lift(v_i, coeffs.k_h, a) * sp.Matrix(a)
        hub_force = lift + rotor_drag(speed_i, v_i, coeffs.k_d, coeffs.k_z, a)
        force += hub_force
        moment += rotor.position.cross(hub_force) + flapping_moment(speed_i, v_i, coeffs.k_flap, a)
    return AeroWrench(force, moment)
