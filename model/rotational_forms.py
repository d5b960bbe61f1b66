"""The rotational formulations, as one object per form (docs/conventions.md "The rotational
formulations", "Quaternion attitude"), registered in :data:`ROTATIONAL_FORMS` like the input modes.

Each form owns everything it means:

* its rigid-body states, in order (translation as in eq. 1, then its attitude and rates);
* its attitude matrix R (body to inertial), the body rates omega the aerodynamic terms read, and
  the ZYX Euler angles of a state;
* its attitude equations, from the body moment, the inertia tensor and the rotors' momentum;
* which parameter sets it accepts (called by the loader, :mod:`quadgen.model.parameters`).

The forms:

* ``paper``: Euler's equations (3)-(5) with the body rates p, q, r replaced by the Euler-angle
  rates, plus the gyroscopic torque (6): the form of eqs. (12)-(14), for the paper's '+' or 'x'
  quadrotor with principal axes and without aerodynamic terms.
* ``exact``: omega = W(phi, theta) eta_dot, Euler's equations in the body frame, and
  eta_ddot = W^-1 (omega_dot - W_dot eta_dot); W is singular at theta = +-90 degrees.
* ``quaternion``: attitude q (scalar first, body to inertial) and body rates omega are states;
  q_dot = 1/2 q (0, omega) and Euler's equations in the body frame, with the exact form's torque.

A new form is one more subclass of :class:`RotationalForm` in :data:`ROTATIONAL_FORMS`; the model
(:func:`quadgen.model.quadrotor.build_model`), the loader and the CasADi functions use it through
this interface only.  The module is light: SymPy is imported by the methods that build equations,
so that the parameter loader can import it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from quadgen.model.errors import ParameterError
from quadgen.model.signals import Signal, SignalKind

_P, _V, _A, _R = SignalKind.POSITION, SignalKind.VELOCITY, SignalKind.ANGLE, SignalKind.ANGLE_RATE
RIGID_BODY_STATES = (
    Signal("x", "m", "position x, inertial", _P, "x"),
    Signal("x_dot", "m/s", "velocity x, inertial", _V, "x"),
    Signal("y", "m", "position y, inertial", _P, "y"),
    Signal("y_dot", "m/s", "velocity y, inertial", _V, "y"),
    Signal("z", "m", "altitude z (up), inertial", _P, "z"),
    Signal("z_dot", "m/s", "velocity z, inertial", _V, "z"),
    Signal("phi", "rad", "roll angle", _A, "x"),
    Signal("phi_dot", "rad/s", "roll Euler-angle rate d(phi)/dt, not the body rate p", _R, "x"),
    Signal("theta", "rad", "pitch angle", _A, "y"),
    Signal("theta_dot", "rad/s", "pitch Euler-angle rate d(theta)/dt, not the body rate q", _R, "y"),
    Signal("psi", "rad", "yaw angle", _A, "z"),
    Signal("psi_dot", "rad/s", "yaw Euler-angle rate d(psi)/dt, not the body rate r", _R, "z"),
)
_Q, _W = SignalKind.ATTITUDE_QUATERNION, SignalKind.BODY_RATE
# The rigid-body states of the quaternion form (docs/conventions.md "Quaternion attitude"): translation as
# in eq. (1), then the unit quaternion body -> inertial, then the body rates.
QUATERNION_STATES = (
    *RIGID_BODY_STATES[:6],
    Signal("qw", "1", "attitude quaternion body -> inertial, scalar part", _Q, "w"),
    Signal("qx", "1", "attitude quaternion body -> inertial, x_B part", _Q, "x"),
    Signal("qy", "1", "attitude quaternion body -> inertial, y_B part", _Q, "y"),
    Signal("qz", "1", "attitude quaternion body -> inertial, z_B part", _Q, "z"),
    Signal("omega_x", "rad/s", "body rate p about x_B", _W, "x"),
    Signal("omega_y", "rad/s", "body rate q_r about y_B", _W, "y"),
    Signal("omega_z", "rad/s", "body rate r about z_B", _W, "z"),
)


@dataclass(frozen=True)
class RotationalForm:
    """Base class of the rotational formulations (module docstring).

    Class attributes
    ----------------
    name : str
        The value of ``[model] rotation`` that selects the form.
    states : tuple[Signal, ...]
        The rigid-body states, in order (the input mode's follow).
    inverts_euler_rates : bool
        Whether the equations divide by W(phi, theta), singular at theta = +-90 degrees (the
        flip study stops a run there).
    any_airframe : bool
        Whether the form models any rotor set and inertia tensor (``[[rotor]]`` tables, products
        of inertia); the paper form models the paper's quadrotor only.
    """

    name: ClassVar[str]
    states: ClassVar[tuple[Signal, ...]] = RIGID_BODY_STATES
    inverts_euler_rates: ClassVar[bool] = False
    any_airframe: ClassVar[bool] = True

    # --- validation ------------------------------------------------------------------------
    def validate(self, params, wind=None) -> None:
        """Raise :class:`ParameterError` if the form cannot model ``params`` (none here);
        ``wind`` is the file's ``[aero] wind`` array as written, for messages."""

    # --- kinematics (SymPy); ``s`` maps the state names to their symbols -----------------------
    def attitude_matrix(self, s):
        """R [1], body to inertial, of the attitude states."""
        raise NotImplementedError(f"{type(self).__name__} must give its attitude matrix")

    def body_rates(self, s):
        """omega [rad/s], the body angular velocity in body axes, from the states."""
        raise NotImplementedError(f"{type(self).__name__} must give its body rates")

    def euler_angles(self, s):
        """(phi, theta, psi) [rad], the ZYX Euler angles of the attitude states."""
        raise NotImplementedError(f"{type(self).__name__} must give its Euler angles")

    def attitude_equations(self, s, inertia, moments, rotating_inertia, momentum) -> list:
        """d/dt of the attitude states (after the six of translation), in :attr:`states` order.

        ``inertia`` is the 3 x 3 tensor [kg m^2], ``moments`` the body moment [N m] (rotors,
        aerodynamics, the spin-up reaction), ``rotating_inertia`` and ``momentum`` the rotors'
        angular momentum as their product (J_rot and Omega_r, eq. 8, or a body-axes vector), from
        which the gyroscopic torque -omega x h is formed here.
        """
        raise NotImplementedError(f"{type(self).__name__} must give its attitude equations")


class _EulerAngles(RotationalForm):
    """The two forms whose attitude states are the ZYX angles and their rates (eq. 1)."""

    @staticmethod
    def _angles(s):
        return s["phi"], s["theta"], s["psi"]

    @staticmethod
    def _rates(s):
        import sympy as sp

        return sp.Matrix([s["phi_dot"], s["theta_dot"], s["psi_dot"]])

    def attitude_matrix(self, s):
        from quadgen.model.frames import body_to_inertial

        return body_to_inertial(*self._angles(s))

    def body_rates(self, s):
        """omega = W(phi, theta) eta_dot [rad/s] (docs/conventions.md "Euler-angle rates are not body rates")."""
        from quadgen.model.frames import euler_rate_matrix

        phi, theta, _psi = self._angles(s)
        return euler_rate_matrix(phi, theta) * self._rates(s)

    def euler_angles(self, s):
        import sympy as sp

        return sp.Matrix(self._angles(s))

    def attitude_equations(self, s, inertia, moments, rotating_inertia, momentum) -> list:
        rates = self._rates(s)
        ang = self.angle_accelerations(s, inertia, moments, rotating_inertia, momentum)
        return [rates[0], ang[0], rates[1], ang[1], rates[2], ang[2]]

    def angle_accelerations(self, s, inertia, moments, rotating_inertia, momentum):
        """(phi_ddot, theta_ddot, psi_ddot) [rad/s^2]."""
        raise NotImplementedError


@dataclass(frozen=True)
class PaperForm(_EulerAngles):
    """Eqs. (12)-(14): Euler's equations (3)-(5) with the Euler-angle rates for the body rates and
    the gyroscopic torque (6); the paper's '+' or 'x' quadrotor, principal axes, no aerodynamics."""

    name: ClassVar[str] = "paper"
    any_airframe: ClassVar[bool] = False

    def validate(self, params, wind=None) -> None:
        """The paper form is the paper's quadrotor in still air: no aerodynamic terms (it has no
        body rates to evaluate them with), no ``[[rotor]]`` tables and principal body axes."""
        from quadgen.model.parameters import AERO_COEFFICIENTS, WIND, WIND_KEYS

        v, source = params.values, params.source
        for key in (*AERO_COEFFICIENTS, *WIND_KEYS):
            if v[key] != 0.0:
                named, value = (WIND, list(wind)) if key in WIND_KEYS and wind is not None else (key, v[key])
                raise ParameterError(
                    source,
                    f"aero.{named}",
                    value,
                    'needs rotation = "exact" or "quaternion": the paper form has no body rates to evaluate the '
                    "aerodynamic terms with (docs/conventions.md, Aerodynamic effects)",
                )
        if params.rotors:
            raise ParameterError(
                source,
                "model.rotation",
                "paper",
                f"the paper form (eqs. 12-14) models the paper's plus or x quadrotor only; this file has "
                f'{len(params.rotors)} [[rotor]] tables: set rotation = "exact" or "quaternion"',
            )
        for key in ("Ixy", "Ixz", "Iyz"):
            if v[key] != 0.0:
                raise ParameterError(
                    source,
                    f"body.{key}",
                    v[key],
                    'the paper form (eqs. 12-14) assumes principal body axes: set rotation = "exact" or '
                    '"quaternion" for a tensor with products of inertia',
                )

    def angle_accelerations(self, s, inertia, moments, rotating_inertia, momentum):
        from quadgen.model.rigid_body import euler_equations
        from quadgen.model.rotors import gyroscopic_torque

        omega = self._rates(s)  # the paper's substitution: body rates = Euler-angle rates
        torque = moments + gyroscopic_torque(omega, rotating_inertia, momentum)
        return euler_equations(inertia, omega, torque)


@dataclass(frozen=True)
class ExactForm(_EulerAngles):
    """omega = W eta_dot, Euler's equations in the body frame, eta_ddot = W^-1 (omega_dot - W_dot eta_dot)."""

    name: ClassVar[str] = "exact"
    inverts_euler_rates: ClassVar[bool] = True

    def angle_accelerations(self, s, inertia, moments, rotating_inertia, momentum):
        from quadgen.model.frames import euler_rate_matrix, euler_rate_matrix_inverse
        from quadgen.model.rigid_body import body_rate_acceleration

        phi, theta, _psi = self._angles(s)
        eta_dot = self._rates(s)
        w = euler_rate_matrix(phi, theta)
        omega_dot = body_rate_acceleration(inertia, w * eta_dot, moments, rotating_inertia, momentum)
        w_dot = w.diff(phi) * eta_dot[0] + w.diff(theta) * eta_dot[1]
        return euler_rate_matrix_inverse(phi, theta) * (omega_dot - w_dot * eta_dot)


@dataclass(frozen=True)
class QuaternionForm(RotationalForm):
    """q_dot = 1/2 q (0, omega) and Euler's equations in the body frame (docs/conventions.md
    "Quaternion attitude")."""

    name: ClassVar[str] = "quaternion"
    states: ClassVar[tuple[Signal, ...]] = QUATERNION_STATES

    @staticmethod
    def _quaternion(s):
        return [s[name] for name in ("qw", "qx", "qy", "qz")]

    def attitude_matrix(self, s):
        from quadgen.model.frames import quaternion_to_matrix

        return quaternion_to_matrix(self._quaternion(s))

    def body_rates(self, s):
        import sympy as sp

        return sp.Matrix([s[name] for name in ("omega_x", "omega_y", "omega_z")])

    def euler_angles(self, s):
        from quadgen.model.frames import quaternion_to_euler

        return quaternion_to_euler(self._quaternion(s))

    def attitude_equations(self, s, inertia, moments, rotating_inertia, momentum) -> list:
        from quadgen.model.rigid_body import body_rate_acceleration, quaternion_rate

        omega = [s[name] for name in ("omega_x", "omega_y", "omega_z")]
        return [
            *quaternion_rate(self._quaternion(s), omega),
            *body_rate_acceleration(inertia, omega, moments, rotating_inertia, momentum),
        ]


# Every form, by its ``[model] rotation`` name (the choices of the option, in this order).
ROTATIONAL_FORMS: dict[str, RotationalForm] = {form.name: form for form in (PaperForm(), ExactForm(), QuaternionForm())}


def rotational_form(name: str) -> RotationalForm:
    """The form of a ``[model] rotation`` value."""
    return ROTATIONAL_FORMS[name]
