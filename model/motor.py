"""The BN12 brushless DC motor with its propeller as load (docs/conventions.md, "Motor model", Table III).

Electrical: L di/dt = V - R i - Ke Omega; with the inductance neglected, i = (V - Ke Omega)/R.
Mechanical: J Omega_dot = Kt i - d Omega^2, J the whole rotating inertia of one rotor.
"""

from __future__ import annotations

import sympy as sp


def current_without_inductance(voltage, speed, R, Ke) -> sp.Expr:
    """Winding current [A] when L is neglected: i = (V - Ke Omega) / R."""
    return (voltage - Ke * speed) / R


def current_rate(voltage, current, speed, R, L, Ke) -> sp.Expr:
    """di/dt [A/s] = (V - R i - Ke Omega) / L."""
    return (voltage - R * current - Ke * speed) / L


def speed_rate(current, speed, Kt, d, J) -> sp.Expr:
    """dOmega/dt [rad/s^2] = (Kt i - d Omega^2) / J."""
    return (Kt * current - d * speed**2) / J
