"""Frames and attitude kinematics (docs/conventions.md, "Frames and angles").

Inertial frame z up; ZYX Euler angles (roll phi, pitch theta, yaw psi).
"""

from __future__ import annotations

from functools import lru_cache

import sympy as sp


def rot_x(a: sp.Expr) -> sp.Matrix:
    """Elementary rotation about x by angle a [rad]."""
    return sp.Matrix([[1, 0, 0], [0, sp.cos(a), -sp.sin(a)], [0, sp.sin(a), sp.cos(a)]])


def rot_y(a: sp.Expr) -> sp.Matrix:
    """Elementary rotation about y by angle a [rad]."""
    return sp.Matrix([[sp.cos(a), 0, sp.sin(a)], [0, 1, 0], [-sp.sin(a), 0, sp.cos(a)]])


def rot_z(a: sp.Expr) -> sp.Matrix:
    """Elementary rotation about z by angle a [rad]."""
    return sp.Matrix([[sp.cos(a), -sp.sin(a), 0], [sp.sin(a), sp.cos(a), 0], [0, 0, 1]])


def body_to_inertial(phi, theta, psi) -> sp.Matrix:
    """R = Rz(psi) Ry(theta) Rx(phi): body to inertial coordinates.

    The paper's eq. (2), R_0^1, is the transpose of this matrix (inertial to body).
    """
    return rot_z(psi) * rot_y(theta) * rot_x(phi)


def euler_rate_matrix(phi, theta) -> sp.Matrix:
    """W(phi, theta) with omega_body = W [phi_dot, theta_dot, psi_dot] for ZYX angles.

    Derived column by column: phi_dot acts about x_B; theta_dot about the y axis of the
    frame after the roll, seen in the body frame, Rx(phi)^T e_y; psi_dot about the inertial
    z axis seen in the body frame, (Ry(theta) Rx(phi))^T e_z.
    """
    ex, ey, ez = sp.eye(3)[:, 0], sp.eye(3)[:, 1], sp.eye(3)[:, 2]
    col_phi = ex
    col_theta = rot_x(phi).T * ey
    col_psi = (rot_y(theta) * rot_x(phi)).T * ez
    return sp.Matrix.hstack(col_phi, col_theta, col_psi)


def euler_rate_matrix_inverse(phi, theta) -> sp.Matrix:
    """W^-1, so that eta_dot = W^-1 omega; singular at theta = +-pi/2.

    Computed as adjugate / determinant of :func:`euler_rate_matrix`, each entry reduced with
    ``trigsimp`` (nine small entries, not a blanket simplify of the model).  The reduction is
    computed once per pair of symbols (about 0.2 s) and a fresh copy returned each call.
    """
    return sp.Matrix(_euler_rate_matrix_inverse(phi, theta))


@lru_cache(maxsize=16)
def _euler_rate_matrix_inverse(phi, theta) -> sp.ImmutableMatrix:
    w = euler_rate_matrix(phi, theta)
    det = sp.trigsimp(w.det())
    adj = w.adjugate()
    return sp.ImmutableMatrix(adj.applyfunc(lambda e: sp.trigsimp(e) / det))


# --- unit quaternions (docs/conventions.md "Quaternion attitude") -------------------------------------------
def quaternion_product(a, b) -> sp.Matrix:
    """Hamilton product a b of quaternions (w, x, y, z), scalar first.

    With a = (a0, av), b = (b0, bv): a b = (a0 b0 - av . bv, a0 bv + b0 av + av x bv).
    """
    a0, av = a[0], sp.Matrix(a[1:4])
    b0, bv = b[0], sp.Matrix(b[1:4])
    vec = a0 * bv + b0 * av + av.cross(bv)
    return sp.Matrix([a0 * b0 - av.dot(bv), *vec])


def quaternion_conjugate(q) -> sp.Matrix:
    """q* = (w, -x, -y, -z), the inverse of a unit quaternion."""
    return sp.Matrix([q[0], -q[1], -q[2], -q[3]])


def quaternion_to_matrix(q) -> sp.Matrix:
    """R(q) with v_I = q (0, v_B) q*, derived column by column from the Hamilton product.

    Column i is the vector part of q (0, e_i) q*.  Each entry is a homogeneous quadratic in
    (qw, qx, qy, qz), e.g. R_11 = qw^2 + qx^2 - qy^2 - qz^2: a rotation for |q| = 1 (equal
    to Rz(psi) Ry(theta) Rx(phi) of the same attitude), |q|^2 times one otherwise.
    """
    columns = []
    for i in range(3):
        e = sp.Matrix([0, *sp.eye(3)[:, i]])
        rotated = quaternion_product(quaternion_product(q, e), quaternion_conjugate(q))
        columns.append(sp.Matrix(rotated[1:4]).applyfunc(sp.expand))
    return sp.Matrix.hstack(*columns)


def axis_quaternion(axis: int, angle) -> sp.Matrix:
    """The unit quaternion of a rotation by ``angle`` [rad] about body axis 0, 1 or 2 (x, y, z)."""
    q = [sp.cos(angle / 2), 0, 0, 0]
    q[1 + axis] = sp.sin(angle / 2)
    return sp.Matrix(q)


def euler_to_quaternion(phi, theta, psi) -> sp.Matrix:
    """q of the ZYX angles: q = q_z(psi) q_y(theta) q_x(phi), so R(q) = Rz Ry Rx."""
    return quaternion_product(
        quaternion_product(axis_quaternion(2, psi), axis_quaternion(1, theta)), axis_quaternion(0, phi)
    )


def quaternion_to_euler(q) -> sp.Matrix:
    """ZYX angles (phi, theta, psi) [rad] of a unit quaternion, read off R(q) = Rz Ry Rx.

    From R = Rz(psi) Ry(theta) Rx(phi): R_31 = -sin(theta), R_32 = cos(theta) sin(phi),
    R_33 = cos(theta) cos(phi), R_21 = sin(psi) cos(theta), R_11 = cos(psi) cos(theta); so
    phi = atan2(R_32, R_33), theta = atan2(-R_31, sqrt(R_32^2 + R_33^2)) (well conditioned
    near +-pi/2, unlike asin) and psi = atan2(R_21, R_11).  theta is in [-pi/2, pi/2],
    phi and psi in (-pi, pi]; at theta = +-pi/2 phi and psi are not defined separately.
    """
    r = quaternion_to_matrix(q)
    return sp.Matrix(
        [
            sp.atan2(r[2, 1], r[2, 2]),
            sp.atan2(-r[2, 0], sp.sqrt(r[2, 1] ** 2 + r[2, 2] ** 2)),
            sp.atan2(r[1, 0], r[0, 0]),
        ]
    )
