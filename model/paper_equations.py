"""The paper's printed equations and values, transcribed once, each under its number.

This module is a transcription of Idrissi & Annaz as printed, errors included; it is not the
model.  The conformance report (:mod:`quadgen.model.conformance`) compares it with the
derivation.  Reading of the paper's notation:

* Symbols carry quadgen's names: ``phi_dot`` for the paper's phi-dot, and so on.
* ``U1..U4`` in (9)-(14) are the mixer outputs of (7) (U2, U3 in N, multiplied by l).
* The ``Omega`` of (12)-(13) is the residual speed ``Omega_r`` of (8); the paper's ``J_r``
  is the only rotating inertia it names, quadgen's ``J_rot``.
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp


def _s(name: str) -> sp.Symbol:
    return sp.Symbol(name, real=True)


phi, theta, psi = _s("phi"), _s("theta"), _s("psi")
phi_dot, theta_dot, psi_dot = _s("phi_dot"), _s("theta_dot"), _s("psi_dot")
U1, U2, U3, U4 = (_s(f"U{i}") for i in range(1, 5))
O1, O2, O3, O4 = (_s(f"Omega_{i}") for i in range(1, 5))
Omega_r = _s("Omega_r")
m, g, l, b, d = _s("m"), _s("g"), _s("l"), _s("b"), _s("d")
Ix, Iy, Iz, J_r = _s("Ix"), _s("Iy"), _s("Iz"), _s("J_rot")
CT, CP, rho, D = _s("CT"), _s("CP"), _s("rho"), _s("D")

c, s = sp.cos, sp.sin

#: Eq. (2): R_0^1(phi, theta, psi), inertial to body.
EQ2_ROTATION = sp.Matrix(
    [
        [c(theta) * c(psi), c(theta) * s(psi), -s(theta)],
        [s(phi) * s(theta) * c(psi) - c(phi) * s(psi), s(phi) * s(theta) * s(psi) + c(phi) * c(psi), s(phi) * c(theta)],
        [c(phi) * s(theta) * c(psi) + s(phi) * s(psi), c(phi) * s(theta) * s(psi) - s(phi) * c(psi), c(phi) * c(theta)],
    ]
)

#: Eq. (7): the thrust control inputs.
EQ7_INPUTS = {
    "U1": b * (O1**2 + O2**2 + O3**2 + O4**2),
    "U2": b * (-(O2**2) + O4**2),
    "U3": b * (-(O1**2) + O3**2),
    "U4": d * (-(O1**2) + O2**2 - O3**2 + O4**2),
}

#: Eq. (8): residual propeller speed.
EQ8_RESIDUAL_SPEED = -O1 + O2 - O3 + O4

#: Eqs. (9)-(14), accelerations, as printed.
EQ9_14_ACCELERATIONS = {
    "9": (c(phi) * s(theta) * c(psi) - s(phi) * s(psi)) * U1 / m,
    "10": (c(phi) * s(theta) * s(psi) + s(phi) * c(psi)) * U1 / m,
    "11": -g + c(phi) * c(theta) * U1 / m,
    "12": (theta_dot * psi_dot * (Iz - Iy) - J_r * theta_dot * Omega_r + l * U2) / Ix,
    "13": (phi_dot * psi_dot * (Ix - Iz) + J_r * phi_dot * Omega_r + l * U3) / Iy,
    "14": (phi_dot * theta_dot * (Iy - Ix) + U4) / Iz,
}

#: The state derivative each of (9)-(14) gives.
EQ9_14_STATE = {"9": "x_dot", "10": "y_dot", "11": "z_dot", "12": "phi_dot", "13": "theta_dot", "14": "psi_dot"}


@dataclass(frozen=True)
class PrintedValue:
    """A number as printed (kept as text, so that its precision is known) and its formula."""

    text: str
    formula: sp.Expr

    @property
    def value(self) -> float:
        return float(self.text)

    @property
    def half_unit_in_last_digit(self) -> float:
        """Half a unit in the last printed digit, relative to the value: the rounding bound."""
        mantissa = self.text.lower().split("e")[0]
        decimals = len(mantissa.split(".")[1]) if "." in mantissa else 0
        exponent = int(self.text.lower().split("e")[1]) if "e" in self.text.lower() else 0
        return 0.5 * 10.0 ** (exponent - decimals) / abs(self.value)


#: Eqs. (16)/(18) and (17)/(19): thrust and drag factors.
EQ18_B = PrintedValue("6.317e-4", CT * rho * D**4)
EQ19_D = PrintedValue("1.61e-4", CP * rho * D**5)


@dataclass(frozen=True)
class PrintedFigure:
    """A figure quoted in section IV for the 19.8 N, 2 s study; ``about`` marks a reading."""

    name: str
    text: str
    unit: str
    about: bool

    @property
    def value(self) -> float:
        return float(self.text)


SECTION4_THRUST = 19.8  # N, total, section IV second study
SECTION4_BURN = 2.0  # s
SECTION4_END = 16.0  # s
SECTION4_APEX = PrintedFigure("apex height", "209", "m", about=True)
SECTION4_Z_END = PrintedFigure("z at 16 s", "-134.49", "m", about=False)
