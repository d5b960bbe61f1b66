"""Frames and attitude kinematics (docs/conventions.md, "Frames and angles").

Inertial frame z up; ZYX Euler angles (roll phi, pitch theta, yaw psi).
"""

from __future__ import annotations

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
    ``trigsimp`` (nine small entries, not a blanket simplify of the model).
    """
    w = euler_rate_matrix(phi, theta)
    det = sp.trigsimp(w.det())
    adj = w.adjugate()
    return adj.applyfunc(lambda e: sp.trigsimp(e) / det)
