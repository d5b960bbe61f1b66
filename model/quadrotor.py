"""The assembled quadrotor model: named states, inputs, parameters and xdot = f(x, u, p).

The model is built in two stages, so that work depending only on the inputs is done once:

1. the **input stage** ``v = g(u, p)``: in speed and wrench modes, the mixer (eq. 7) gives the
   total thrust and the body moments, and eq. (8) the residual rotor speed.  In voltage mode
   the rotor speeds are states, so there is no input stage and ``v`` is empty.
2. the **state stage** ``xdot = h(x, v, p)``: rigid body (eqs. 9-14) and, in voltage mode,
   the motors.

``f = h(x, g(u, p), p)`` is the composition.  State order is that of eq. (1), then rotor
speeds, then winding currents (MODEL.md "State and inputs").
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import sympy as sp

from quadgen.model import motor, rotors
from quadgen.model.parameters import Parameters, SPEC_BY_KEY
from quadgen.model.rigid_body import angular_acceleration, translational_acceleration

INPUT_MODES = ("wrench", "speed", "voltage")
FRAMES = ("plus", "x")


@dataclass(frozen=True)
class Signal:
    """A named state, input or intermediate signal with its unit."""

    name: str
    unit: str
    description: str
    symbol: sp.Symbol


@dataclass(frozen=True)
class ModelParameter:
    """A parameter symbol of f with its SI value and unit."""

    name: str
    unit: str
    description: str
    symbol: sp.Symbol
    value: float


def _sym(name: str) -> sp.Symbol:
    return sp.Symbol(name, real=True)


_RIGID_BODY_STATES = (
    ("x", "m", "position x, inertial"), ("x_dot", "m/s", "velocity x, inertial"),
    ("y", "m", "position y, inertial"), ("y_dot", "m/s", "velocity y, inertial"),
    ("z", "m", "altitude z (up), inertial"), ("z_dot", "m/s", "velocity z, inertial"),
    ("phi", "rad", "roll angle"), ("phi_dot", "rad/s", "roll Euler-angle rate d(phi)/dt, not the body rate p"),
    ("theta", "rad", "pitch angle"), ("theta_dot", "rad/s", "pitch Euler-angle rate d(theta)/dt, not the body rate q"),
    ("psi", "rad", "yaw angle"), ("psi_dot", "rad/s", "yaw Euler-angle rate d(psi)/dt, not the body rate r"),
)

_INPUTS = {
    "wrench": (("U1", "N", "total thrust"), ("U2", "N*m", "roll moment about x_B"),
               ("U3", "N*m", "pitch moment about y_B"), ("U4", "N*m", "yaw moment about z_B")),
    "speed": tuple((f"Omega_{i}", "rad/s", f"speed of rotor {i}") for i in range(1, 5)),
    "voltage": tuple((f"V_{i}", "V", f"voltage of motor {i}") for i in range(1, 5)),
}

# Parameters of f that are not primary file keys: (name, unit, description, value getter).
_DERIVED_SYMBOLS = {
    "b": ("N*s^2", "thrust factor per (rad/s)^2, eq. (16) with n in rev/s", lambda p: p.b),
    "d": ("N*m*s^2", "drag-torque factor per (rad/s)^2, eq. (17) with n in rev/s", lambda p: p.d),
    "J_rot": ("kg*m^2", "rotating inertia of one rotor, Jr + propeller J", lambda p: p.J_rot),
}


@dataclass(frozen=True)
class QuadrotorModel:
    """A derived quadrotor model.

    Attributes
    ----------
    params : Parameters
        The parameter file the model was derived from.
    states, inputs : tuple[Signal, ...]
        In MODEL.md's order.
    parameters : tuple[ModelParameter, ...]
        Every parameter symbol appearing in f, sorted by name, with its value.
    stage : tuple[Signal, ...]
        The input-stage signals v (empty in voltage mode).
    stage_exprs : sp.Matrix
        v = g(u, p).
    h : sp.Matrix
        xdot = h(x, v, p).
    moments_of_rotors : sp.Matrix
        [T, tau_x, tau_y, tau_z] from the rotor speeds (eq. 7 with eqs. 15-17), for reports.
    mixer : sp.Matrix
        M with [T, tau] = M Omega^2.
    rotor_speeds : tuple[sp.Expr, ...]
        Omega_i in terms of x and u (inputs, states, or the inverted mixer in wrench mode).
    """

    params: Parameters
    states: tuple[Signal, ...]
    inputs: tuple[Signal, ...]
    parameters: tuple[ModelParameter, ...]
    stage: tuple[Signal, ...]
    stage_exprs: sp.Matrix
    h: sp.Matrix
    mixer: sp.Matrix
    rotor_speeds: tuple[sp.Expr, ...]

    # --- names and symbols ---------------------------------------------------------------
    @property
    def state_names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.states)

    @property
    def input_names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.inputs)

    @property
    def x(self) -> sp.Matrix:
        return sp.Matrix([s.symbol for s in self.states])

    @property
    def u(self) -> sp.Matrix:
        return sp.Matrix([s.symbol for s in self.inputs])

    @property
    def p(self) -> sp.Matrix:
        return sp.Matrix([q.symbol for q in self.parameters])

    @property
    def v(self) -> sp.Matrix:
        return sp.Matrix([s.symbol for s in self.stage])

    @property
    def nx(self) -> int:
        return len(self.states)

    @property
    def nu(self) -> int:
        return len(self.inputs)

    def symbol(self, name: str) -> sp.Symbol:
        """The symbol of a state, input, stage signal or parameter, by name."""
        for group in (self.states, self.inputs, self.stage, self.parameters):
            for item in group:
                if item.name == name:
                    return item.symbol
        raise KeyError(name)

    def state_index(self, name: str) -> int:
        return self.state_names.index(name)

    def input_index(self, name: str) -> int:
        return self.input_names.index(name)

    @property
    def parameter_values(self) -> dict[sp.Symbol, float]:
        return {q.symbol: q.value for q in self.parameters}

    # --- equations -------------------------------------------------------------------------
    @functools.cached_property
    def f(self) -> sp.Matrix:
        """xdot = f(x, u, p): the state stage with the input stage substituted."""
        return self.h.xreplace(dict(zip(self.v, self.stage_exprs)))


def build_model(params: Parameters) -> QuadrotorModel:
    """Derive the model of one configuration from first principles (see module docstring)."""
    opts = params.options
    states = [Signal(n, u, d, _sym(n)) for n, u, d in _RIGID_BODY_STATES]
    if opts.inputs == "voltage":
        states += [Signal(f"Omega_{i}", "rad/s", f"speed of rotor {i}", _sym(f"Omega_{i}")) for i in range(1, 5)]
        if opts.inductance:
            states += [Signal(f"i_{i}", "A", f"winding current of motor {i}", _sym(f"i_{i}")) for i in range(1, 5)]
    inputs = [Signal(n, u, d, _sym(n)) for n, u, d in _INPUTS[opts.inputs]]

    sym = {name: _sym(name) for name in (*SPEC_BY_KEY, *_DERIVED_SYMBOLS)}
    s = {sig.name: sig.symbol for sig in (*states, *inputs)}

    layout = rotors.rotor_layout(opts.frame, sym["l"])
    mixer = rotors.mixer_matrix(layout, sym["b"], sym["d"])

    # Input stage: thrust, moments and residual rotor speed.
    stage_names = (("T", "N", "total thrust, eq. (7) U1"), ("tau_x", "N*m", "roll moment"),
                   ("tau_y", "N*m", "pitch moment"), ("tau_z", "N*m", "yaw moment"),
                   ("Omega_r", "rad/s", "residual rotor speed, eq. (8)"))
    if opts.inputs == "voltage":
        speeds = tuple(s[f"Omega_{i}"] for i in range(1, 5))
        wrench = mixer * sp.Matrix([w**2 for w in speeds])
        omega_r = rotors.residual_rotor_speed(layout, speeds)
        stage, stage_exprs = (), sp.Matrix(0, 1, [])
        thrust, moments = wrench[0], wrench[1:4, 0]
    else:
        if opts.inputs == "speed":
            speeds = tuple(s[f"Omega_{i}"] for i in range(1, 5))
            wrench_exprs = mixer * sp.Matrix([w**2 for w in speeds])
        else:  # wrench: rotor speeds from the inverted mixer, for the gyroscopic term
            wrench_exprs = sp.Matrix([s[f"U{i}"] for i in range(1, 5)])
            squares = mixer.inv().applyfunc(sp.cancel) * wrench_exprs
            speeds = tuple(sp.sqrt(q) for q in squares)
        stage = tuple(Signal(n, u, d, _sym(n)) for n, u, d in stage_names)
        stage_exprs = sp.Matrix([*wrench_exprs, rotors.residual_rotor_speed(layout, speeds)])
        thrust = stage[0].symbol
        moments = sp.Matrix([sig.symbol for sig in stage[1:4]])
        omega_r = stage[4].symbol

    phi, theta, psi = s["phi"], s["theta"], s["psi"]
    rates = (s["phi_dot"], s["theta_dot"], s["psi_dot"])
    lin = translational_acceleration(phi, theta, psi, thrust, sym["m"], sym["g"])
    inertia = sp.diag(sym["Ix"], sym["Iy"], sym["Iz"])
    ang = angular_acceleration(opts.rotation, (phi, theta, psi), rates, inertia, moments, sym["J_rot"], omega_r)

    h = [s["x_dot"], lin[0], s["y_dot"], lin[1], s["z_dot"], lin[2],
         rates[0], ang[0], rates[1], ang[1], rates[2], ang[2]]
    if opts.inputs == "voltage":
        volts = [s[f"V_{i}"] for i in range(1, 5)]
        if opts.inductance:
            currents = [s[f"i_{i}"] for i in range(1, 5)]
        else:
            currents = [motor.current_without_inductance(v, w, sym["R"], sym["Ke"]) for v, w in zip(volts, speeds)]
        h += [motor.speed_rate(i, w, sym["Kt"], sym["d"], sym["J_rot"]) for i, w in zip(currents, speeds)]
        if opts.inductance:
            h += [motor.current_rate(v, i, w, sym["R"], sym["L"], sym["Ke"])
                  for v, i, w in zip(volts, currents, speeds)]
    h = sp.Matrix(h)

    used = (h.free_symbols | stage_exprs.free_symbols) & set(sym.values())
    parameters = tuple(_model_parameter(name, symbol, params) for name, symbol in sorted(sym.items()) if symbol in used)
    return QuadrotorModel(
        params=params, states=tuple(states), inputs=tuple(inputs), parameters=parameters,
        stage=stage, stage_exprs=stage_exprs, h=h, mixer=mixer, rotor_speeds=tuple(speeds),
    )


def _model_parameter(name: str, symbol: sp.Symbol, params: Parameters) -> ModelParameter:
    if name in _DERIVED_SYMBOLS:
        unit, description, getter = _DERIVED_SYMBOLS[name]
        return ModelParameter(name, unit, description, symbol, float(getter(params)))
    spec = SPEC_BY_KEY[name]
    return ModelParameter(name, spec.unit, spec.description, symbol, float(params[name]))
