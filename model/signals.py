"""Signals of the model: what each state and input is (its kind, axis and rotor), not just its name.

Code outside ``quadgen.model`` finds a signal by what it means, for example
``model.state_index_of(SignalKind.POSITION, axis="z")`` or
``model.input_indices(SignalKind.VOLTAGE)``, never by a number or by a name pattern.  The names
(``z``, ``Omega_1``, ...) stay the public identifiers of docs/conventions.md, the C macros and
``model.json``.

This module is light (SymPy is imported when a symbol is first asked for), so that the
parameter loader can use the input modes that declare these signals.
"""

from __future__ import annotations

import enum
import functools
from dataclasses import dataclass

AXES = ("x", "y", "z")
# Components of a quaternion, scalar first (docs/conventions.md "Quaternion attitude").
QUATERNION_AXES = ("w", "x", "y", "z")


class SignalKind(enum.Enum):
    """What a state, input or input-stage signal is; its unit follows from the kind."""

    POSITION = "position"  # [m], inertial
    VELOCITY = "velocity"  # [m/s], inertial
    ANGLE = "angle"  # [rad], ZYX Euler angle about the body (roll x, pitch y) or inertial (yaw z) axis
    ANGLE_RATE = "angle rate"  # [rad/s], Euler-angle rate, not a body rate
    BODY_RATE = "body rate"  # [rad/s], p, q_r, r in body axes (a state of the quaternion form only)
    ATTITUDE_QUATERNION = "attitude quaternion"  # [1], component w, x, y or z of the unit quaternion body -> inertial
    ROTOR_SPEED = "rotor speed"  # [rad/s], magnitude of a rotor's speed
    CURRENT = "current"  # [A], winding current of a motor
    THRUST = "thrust"  # [N], along +z_B
    FORCE = "force"  # [N], along a body axis (the 6-D wrench, and the input stage of tilted rotors)
    MOMENT = "moment"  # [N m], about a body axis
    MOMENTUM = "momentum"  # [N m s], angular momentum along a body axis (of the rotors)
    VOLTAGE = "voltage"  # [V], motor terminal voltage
    COMMANDED_SPEED = "commanded speed"  # [rad/s], a speed set-point a rotor follows
    MOTOR_COMMAND = "motor command"  # [1], a normalised ESC command in [0, 1] (a Crazyflie's PWM / 65535)


@dataclass(frozen=True)
class Signal:
    """A named state, input or input-stage signal.

    Attributes
    ----------
    name : str
        Public identifier (docs/conventions.md, C index macros, ``model.json``).
    unit : str
        SI unit in pint syntax (``"m/s"``, ``"N*m"``).
    description : str
        What it is, for headers and tables.
    kind : SignalKind
    axis : str or None
        ``"x"``, ``"y"`` or ``"z"`` where the signal has an axis (positions, velocities, the
        angle about that axis, body rates and moments about a body axis, thrust along z_B),
        ``"w"``, ``"x"``, ``"y"`` or ``"z"`` for a quaternion component, else None.
    rotor : int or None
        Rotor index 1..4 where the signal belongs to one rotor, else None.
    """

    name: str
    unit: str
    description: str
    kind: SignalKind
    axis: str | None = None
    rotor: int | None = None

    def __post_init__(self):
        allowed = QUATERNION_AXES if self.kind is SignalKind.ATTITUDE_QUATERNION else AXES
        if self.axis is not None and self.axis not in allowed:
            raise ValueError(f"signal {self.name}: axis {self.axis!r} is not one of {', '.join(allowed)}")

    @functools.cached_property
    def symbol(self):
        """The real SymPy symbol of the same name (equal for every Signal of that name)."""
        import sympy as sp

        return sp.Symbol(self.name, real=True)

    def matches(self, kind: SignalKind, axis: str | None = None, rotor: int | None = None) -> bool:
        """Whether the signal is of ``kind`` and, where given, on ``axis`` and of ``rotor``."""
        return self.kind is kind and (axis is None or self.axis == axis) and (rotor is None or self.rotor == rotor)


def indices(signals, kinds, axis: str | None = None, rotor: int | None = None) -> tuple[int, ...]:
    """Positions in ``signals`` of every signal of one of ``kinds`` (and ``axis``, ``rotor``)."""
    return tuple(i for i, s in enumerate(signals) if any(s.matches(k, axis, rotor) for k in kinds))


def index_of(signals, what: str, kind: SignalKind, axis: str | None = None, rotor: int | None = None) -> int:
    """The position of the one signal of ``kind`` (``axis``, ``rotor``); KeyError if not exactly one."""
    found = indices(signals, (kind,), axis, rotor)
    if len(found) != 1:
        detail = kind.value + (f", axis {axis}" if axis else "") + (f", rotor {rotor}" if rotor else "")
        names = ", ".join(signals[i].name for i in found) or "none"
        raise KeyError(f"not exactly one {what} of kind {detail} (found: {names})")
    return found[0]
