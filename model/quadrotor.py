"""The assembled quadrotor model: named states, inputs, parameters and xdot = f(x, u, p).

The model is built in two stages, so that work depending only on the inputs is done once:

1. the **input stage** ``v = g(u, p)``: in speed and wrench modes, the mixer (eq. 7) gives the
   total thrust and the body moments, and eq. (8) the residual rotor speed.  Where the rotor
   speeds are states (voltage and speed-command inputs) there is no input stage and ``v`` is
   empty, but for motor commands, whose stage is the commanded speeds
   ``Omega_full sqrt(f u^2 + (1 - f) u)`` (:meth:`InputMode.command_stage`).
2. the **state stage** ``xdot = h(x, v, p)``: rigid body (eqs. 9-14) and the input mode's own
   states (the motors, or the rotor-speed lag).  Where the rotor speeds are states, the body
   moment includes the reaction to their acceleration, -J_rot sum(s_i Omega_i_dot) z_B.

``f = h(x, g(u, p), p)`` is the composition.  State order is that of eq. (1), then rotor
speeds, then winding currents (docs/conventions.md "State vector", "Input modes").
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import sympy as sp

from quadgen.model import aero, rotors
from quadgen.model.frames import euler_to_quaternion
from quadgen.model.input_modes import InputMode
from quadgen.model.parameters import SPEC_BY_KEY, Parameters
from quadgen.model.rotational_forms import RotationalForm
from quadgen.model.signals import Signal, SignalKind, index_of, indices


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


# The input stage v = g(u, p) of the modes that have one (InputMode.has_input_stage).
STAGE_SIGNALS = (
    Signal("T", "N", "total thrust, eq. (7) U1", SignalKind.THRUST, "z"),
    Signal("tau_x", "N*m", "roll moment", SignalKind.MOMENT, "x"),
    Signal("tau_y", "N*m", "pitch moment", SignalKind.MOMENT, "y"),
    Signal("tau_z", "N*m", "yaw moment", SignalKind.MOMENT, "z"),
    Signal("Omega_r", "rad/s", "residual rotor speed, eq. (8)", SignalKind.ROTOR_SPEED),
)

# The input stage of an airframe with tilted rotors: the force and moment in body axes, and the
# rotors' angular momentum over J_rot (docs/conventions.md "Airframes: any rotor set").
TILTED_STAGE_SIGNALS = (
    *(Signal(f"force_{a}", "N", f"rotor force along {a}_B", SignalKind.FORCE, a) for a in "xyz"),
    *STAGE_SIGNALS[1:4],
    *(
        Signal(f"Omega_r_{a}", "rad/s", f"sum_i s_i Omega_i a_i, {a}_B component", SignalKind.ROTOR_SPEED, a)
        for a in "xyz"
    ),
)


# The input stage where the rotors' rotating inertias differ (a [[rotor]] table gives its own J):
# the wrench as above, then the rotors' angular momentum itself (rotors.common_inertia).
MOMENTUM_SIGNALS = tuple(
    Signal(
        f"h_r_{a}",
        "N*m*s",
        f"rotors' angular momentum sum_i J_i s_i Omega_i a_i, {a}_B component",
        SignalKind.MOMENTUM,
        a,
    )
    for a in "xyz"
)


def stage_signals(airframe: AirframeModel) -> tuple[Signal, ...]:
    """The input-stage signals of an airframe: the wrench ([T, tau] for rotors along z_B, else
    [F; tau]) and the rotors' momentum (Omega_r, its vector over a common J, or the momentum)."""
    if airframe.common_inertia is None:
        return (*(STAGE_SIGNALS[:4] if airframe.axial else TILTED_STAGE_SIGNALS[:6]), *MOMENTUM_SIGNALS)
    return STAGE_SIGNALS if airframe.axial else TILTED_STAGE_SIGNALS


def aero_stage_signals(n_rotors: int) -> tuple[Signal, ...]:
    """With aerodynamic effects (Parameters.aero) the state stage needs the rotor speeds too: in
    the modes with an input stage they join it, after the stage signals."""
    return tuple(
        Signal(f"Omega_s_{i}", "rad/s", f"speed of rotor {i} (input stage)", SignalKind.ROTOR_SPEED, rotor=i)
        for i in range(1, n_rotors + 1)
    )


# Parameters of f that are not primary file keys: (name, unit, description, value getter).
_DERIVED_SYMBOLS = {
    "b": ("N*s^2", "thrust factor per (rad/s)^2, eq. (16) with n in rev/s", lambda p: p.b),
    "d": ("N*m*s^2", "drag-torque factor per (rad/s)^2, eq. (17) with n in rev/s", lambda p: p.d),
    "J_rot": ("kg*m^2", "rotating inertia of one rotor, Jr + propeller J", lambda p: p.J_rot),
}


@dataclass(frozen=True)
class AirframeModel:
    """The rotors of a derivation with the matrices the input modes need (:mod:`quadgen.model.rotors`).

    Attributes
    ----------
    rotors : tuple[rotors.Rotor, ...]
        Each with its b, d and J: the airframe's symbols, or its own parameters.
    b, d : sp.Symbol
        The airframe's thrust and drag-torque factors per (rad/s)^2 [N s^2, N m s^2].
    params : Parameters
        The file's values, for the allocation of ``[[rotor]]`` airframes.
    geometry_symbols : tuple[rotors.GeometrySymbol, ...]
        The parameters the rotor tables introduce (empty for the shorthand frames): coordinates,
        and the coefficients of rotors that have their own.
    """

    rotors: tuple
    b: sp.Symbol
    d: sp.Symbol
    params: Parameters
    geometry_symbols: tuple = ()

    @classmethod
    def of(cls, params: Parameters, sym: dict) -> AirframeModel:
        if params.is_shorthand_frame:
            return cls(rotors.rotor_layout(params.options.frame, sym["l"]), sym["b"], sym["d"], params)
        layout, symbols = rotors.table_layout(params.rotors, params.rotor_coefficients)
        return cls(layout, sym["b"], sym["d"], params, symbols)

    @property
    def n_rotors(self) -> int:
        return len(self.rotors)

    @property
    def axial(self) -> bool:
        """Every rotor along +z_B: the wrench is [T, tau], the rotors' momentum J_rot Omega_r z_B."""
        return rotors.is_axial(self.rotors)

    @property
    def common_inertia(self) -> sp.Expr | None:
        """The rotating inertia every rotor shares (``J_rot``), or None (:func:`quadgen.model.rotors.common_inertia`)."""
        return rotors.common_inertia(self.rotors)

    @property
    def rotating_inertia(self) -> sp.Expr:
        """The factor of :meth:`momentum` in the rotors' angular momentum: the common J, or 1
        where the momentum carries each rotor's own J."""
        common = self.common_inertia
        return sp.Integer(1) if common is None else common

    @functools.cached_property
    def wrench_matrix(self) -> sp.Matrix:
        """W (6 x N): [F; tau] = W Omega^2 (:func:`quadgen.model.rotors.wrench_matrix`)."""
        return rotors.wrench_matrix(self.rotors)

    @functools.cached_property
    def mixer(self) -> sp.Matrix:
        """M (4 x N) with [T, tau] = M Omega^2 for rotors along z_B (paper eq. 7); W otherwise."""
        return rotors.mixer_matrix(self.rotors) if self.axial else self.wrench_matrix

    @property
    def wrench_rows(self) -> sp.Matrix:
        """The matrix the input stage applies to Omega^2: M (axial) or W (tilted rotors)."""
        return self.mixer

    @functools.cached_property
    def effectiveness(self) -> sp.Matrix:
        """E (6 x N) = d[F; tau]/d(b_i Omega_i^2) (:func:`quadgen.model.rotors.effectiveness_matrix`)."""
        return rotors.effectiveness_matrix(self.rotors)

    @property
    def scalar_momentum(self) -> bool:
        """Whether the rotors' momentum is the one number Omega_r (eq. 8): rotors along z_B with a
        common J; otherwise it is a body-axes vector (:meth:`momentum`)."""
        return self.axial and self.common_inertia is not None

    def momentum(self, speeds):
        """The rotors' angular momentum over :attr:`rotating_inertia`: Omega_r (rotors along z_B,
        eq. 8) or the vector sum_i s_i Omega_i a_i [rad/s] with a common J; the momentum
        sum_i J_i s_i Omega_i a_i [N m s] where the rotors' J differ."""
        if self.scalar_momentum:
            return rotors.residual_rotor_speed(self.rotors, speeds)
        return rotors.rotor_momentum_direction(self.rotors, speeds)

    def allocation(self, inputs) -> sp.Matrix:
        """A (N x len(inputs)) with Omega^2 = A U, the wrench modes' allocation (:class:`WrenchMode`);
        ``inputs`` are the mode's input signals (4: [T, tau] along z_B; 6: [F; tau]).

        The paper's four rotors: M^-1, symbolic.  ``[[rotor]]`` airframes: the minimum-norm
        right inverse W^T (W W^T)^-1 of the controlled rows of W at the file's values, computed
        in exact rational arithmetic from the binary values (a symmetric geometry gives exact
        zeros), each non-zero entry the parameter ``alloc<i>_<input>``.
        """
        from quadgen.model.input_modes import inverse_mixer

        if self.params.is_shorthand_frame:
            return inverse_mixer(sp.ImmutableMatrix(self.mixer))
        return self._table_allocation(tuple(inputs))[0]

    def allocation_symbols(self, inputs) -> tuple:
        """The ``alloc<i>_<input>`` parameters of :meth:`allocation` (none for the shorthand frames)."""
        return () if self.params.is_shorthand_frame else self._table_allocation(tuple(inputs))[1]

    @functools.cached_property
    def _allocations(self) -> dict:
        return {}

    def values(self, exact: bool = False) -> dict:
        """The file's value of b, d, l and each geometry symbol (floats, or with ``exact`` the
        rationals of their binary values), to evaluate the matrices above."""
        p, number = self.params, (sp.Rational if exact else float)
        table = {self.b: number(p.b), self.d: number(p.d), rotors.ROTATING_INERTIA: number(p.J_rot)}
        table.update({sp.Symbol(g.name, real=True): number(g.value) for g in self.geometry_symbols})
        if p.is_shorthand_frame:
            table[sp.Symbol("l", real=True)] = number(p["l"])
        return table

    def _table_allocation(self, inputs):
        if inputs in self._allocations:
            return self._allocations[inputs]
        w = self.wrench_matrix.xreplace(self.values(exact=True))
        if self.axial:
            w = w[2:6, :]
        right_inverse = w.T * (w * w.T).inv()
        if not self.axial and len(inputs) == 4:  # the 4-D wrench on tilted rotors: F_x = F_y = 0
            right_inverse = right_inverse[:, 2:6]
        entries, symbols = [], []
        for i in range(right_inverse.rows):
            row = []
            for j, signal in enumerate(inputs):
                value = right_inverse[i, j]
                if value == 0:
                    row.append(sp.Integer(0))
                    continue
                name = f"alloc{i + 1}_{signal.name}"
                what = f"allocation: Omega_{i + 1}^2 per unit {signal.name} (minimum norm, at the file's geometry)"
                symbols.append(rotors.GeometrySymbol(name, f"1/({signal.unit}*s^2)", what, float(value)))
                row.append(sp.Symbol(name, real=True))
            entries.append(row)
        self._allocations[inputs] = (sp.ImmutableMatrix(entries), tuple(symbols))
        return self._allocations[inputs]

    def parameter_symbols(self, mode) -> tuple:
        """Every parameter this airframe may put in f: the geometry, and the allocation of a
        wrench mode (the ``used`` filter of :func:`build_model` keeps those that appear)."""
        from quadgen.model.input_modes import WrenchMode

        extra = self.allocation_symbols(mode.inputs()) if isinstance(mode, WrenchMode) else ()
        return (*self.geometry_symbols, *extra)


@dataclass(frozen=True)
class QuadrotorModel:
    """A derived quadrotor model.

    Attributes
    ----------
    params : Parameters
        The parameter file the model was derived from.
    mode : InputMode
        The input mode (``params.options.mode``): its inputs, its states, its limits.
    states, inputs : tuple[Signal, ...]
        In the order of docs/conventions.md.
    parameters : tuple[ModelParameter, ...]
        Every parameter symbol appearing in f, sorted by name, with its value.
    stage : tuple[Signal, ...]
        The input-stage signals v: the wrench where it depends on the inputs only, the commanded
        speeds of motor commands (InputMode.command_stage); empty in the other modes whose rotor
        speeds are states (v = u).
    stage_exprs : sp.Matrix
        v = g(u, p).
    h : sp.Matrix
        xdot = h(x, v, p).
    moments_of_rotors : sp.Matrix
        [T, tau_x, tau_y, tau_z] from the rotor speeds (eq. 7 with eqs. 15-17), for reports.
    mixer : sp.Matrix
        M with [T, tau] = M Omega^2 (rotors along z_B), or W with [F; tau] = W Omega^2.
    rotor_speeds : tuple[sp.Expr, ...]
        Omega_i in terms of x and u (inputs, states, or the allocation in wrench mode).
    airframe : AirframeModel
        The rotors, the wrench and effectiveness matrices and the allocation.
    """

    params: Parameters
    mode: InputMode
    states: tuple[Signal, ...]
    inputs: tuple[Signal, ...]
    parameters: tuple[ModelParameter, ...]
    stage: tuple[Signal, ...]
    stage_exprs: sp.Matrix
    h: sp.Matrix
    mixer: sp.Matrix
    rotor_speeds: tuple[sp.Expr, ...]
    airframe: AirframeModel | None = None

    @property
    def form(self) -> RotationalForm:
        """The rotational formulation (``params.options.form``): its states, attitude and equations."""
        return self.params.options.form

    @property
    def effectiveness(self) -> sp.Matrix:
        """E (6 x N) = d[F; tau]/d(b Omega_i^2), body axes: the control-allocation matrix."""
        return self.airframe.effectiveness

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
        """Index of a state by its public name (docs/conventions.md); prefer the kind for logic."""
        return self.state_names.index(name)

    def input_index(self, name: str) -> int:
        """Index of an input by its public name; prefer the kind for logic."""
        return self.input_names.index(name)

    # --- signals by kind, axis and rotor ----------------------------------------------------
    def state_indices(self, *kinds: SignalKind, axis: str | None = None, rotor: int | None = None) -> tuple[int, ...]:
        """Indices of every state of one of ``kinds`` (and on ``axis``, of ``rotor``), in order."""
        return indices(self.states, kinds, axis, rotor)

    def state_index_of(self, kind: SignalKind, axis: str | None = None, rotor: int | None = None) -> int:
        """Index of the one state of ``kind`` on ``axis`` / of ``rotor``; KeyError if not exactly one.

        ``model.state_index_of(SignalKind.POSITION, axis="z")`` is the altitude z [m].
        """
        return index_of(self.states, "state", kind, axis, rotor)

    def states_of_kind(self, *kinds: SignalKind) -> tuple[Signal, ...]:
        """The states of one of ``kinds``, in order."""
        return tuple(self.states[i] for i in self.state_indices(*kinds))

    def input_indices(self, *kinds: SignalKind, axis: str | None = None, rotor: int | None = None) -> tuple[int, ...]:
        """Indices of every input of one of ``kinds`` (and on ``axis``, of ``rotor``), in order."""
        return indices(self.inputs, kinds, axis, rotor)

    def input_index_of(self, kind: SignalKind, axis: str | None = None, rotor: int | None = None) -> int:
        """Index of the one input of ``kind`` on ``axis`` / of ``rotor``; KeyError if not exactly one."""
        return index_of(self.inputs, "input", kind, axis, rotor)

    def with_attitude(self, x, phi: float, theta: float, psi: float):
        """A copy of the state ``x`` (a float array) with the attitude of the ZYX angles phi, theta,
        psi [rad]: the angles themselves in the Euler forms, the unit quaternion
        q = q_z(psi) q_y(theta) q_x(phi) in the quaternion form (docs/conventions.md "Quaternion
        attitude").  Rates and every other state are kept.

        ``model.with_attitude(np.zeros(model.nx), 0, 0, 0)`` is the level vehicle at rest at the origin.
        """
        import numpy as np

        out = np.array(x, dtype=float)
        quaternion = self.state_indices(SignalKind.ATTITUDE_QUATERNION)
        if quaternion:
            out[list(quaternion)] = _numeric_euler_to_quaternion()(phi, theta, psi)
        else:
            for axis, angle in zip("xyz", (phi, theta, psi)):
                out[self.state_index_of(SignalKind.ANGLE, axis=axis)] = angle
        return out

    @property
    def mode_state_indices(self) -> tuple[int, ...]:
        """Indices of the states the input mode adds (rotor speeds, currents), in order."""
        return tuple(range(len(self.form.states), self.nx))

    @property
    def parameter_values(self) -> dict[sp.Symbol, float]:
        return {q.symbol: q.value for q in self.parameters}

    # --- equations -------------------------------------------------------------------------
    @functools.cached_property
    def f(self) -> sp.Matrix:
        """xdot = f(x, u, p): the state stage with the input stage substituted."""
        return self.h.xreplace(dict(zip(self.v, self.stage_exprs)))


@functools.cache
def _numeric_euler_to_quaternion():
    """(phi, theta, psi) [rad] -> the 4 floats of :func:`quadgen.model.frames.euler_to_quaternion`."""
    angles = sp.symbols("phi theta psi", real=True)
    return sp.lambdify(angles, list(euler_to_quaternion(*angles)), modules="math")


def build_model(params: Parameters) -> QuadrotorModel:
    """Derive the model of one configuration from first principles (see module docstring).

    The input mode (:mod:`quadgen.model.input_modes`) gives the inputs, its states and their
    equations, the rotor speeds and the wrench; the rigid body is the same for every mode.
    """
    opts = params.options
    mode = opts.mode
    states = [*opts.form.states, *mode.states()]
    inputs = list(mode.inputs())
    sym = {name: _sym(name) for name in (*SPEC_BY_KEY, *_DERIVED_SYMBOLS)}
    s = {sig.name: sig.symbol for sig in states}

    airframe = AirframeModel.of(params, sym)
    layout = airframe.rotors
    sym.update((g.name, _sym(g.name)) for g in airframe.parameter_symbols(mode))
    mixer = airframe.mixer

    # Input stage: force (thrust), moments and the rotors' momentum, where they depend on u only.
    speeds = mode.rotor_speeds(airframe)
    wrench = mode.wrench(airframe, speeds)
    momentum = airframe.momentum(speeds)
    n_force = 1 if airframe.axial else 3  # T along z_B, or F in body axes
    aero_speeds = speeds
    if mode.has_input_stage:
        stage = stage_signals(airframe)
        stage_exprs = wrench.col_join(sp.Matrix([momentum]) if airframe.scalar_momentum else momentum)
        if params.aero:
            aero_stage = aero_stage_signals(airframe.n_rotors)
            stage += aero_stage
            stage_exprs = stage_exprs.col_join(sp.Matrix(speeds))
            aero_speeds = tuple(sig.symbol for sig in aero_stage)
        force = sp.Matrix([sig.symbol for sig in stage[:n_force]])
        moments = sp.Matrix([sig.symbol for sig in stage[n_force : n_force + 3]])
        if airframe.scalar_momentum:
            momentum = stage[n_force + 3].symbol
        else:
            momentum = sp.Matrix([g.symbol for g in stage[n_force + 3 : n_force + 6]])
    else:
        stage = mode.command_stage()
        stage_exprs = sp.Matrix(mode.command_stage_exprs(sym)) if stage else sp.Matrix(0, 1, [])
        force, moments = wrench[:n_force, 0], wrench[n_force : n_force + 3, 0]
    thrust = force[0] if airframe.axial else None

    # The mode's own states (rotor speeds, currents).  Where the rotor speeds are states their
    # rates are known, and the reaction to spinning a rotor up or down, -J_rot sum(s_i Omega_i_dot a_i),
    # joins the body moment (docs/conventions.md "Rotor angular momentum and the spin-up
    # reaction"; in the paper form a yaw torque like the drag reaction, in the exact form a body torque).
    if stage and not mode.has_input_stage:  # the mode's equations in its command stage's symbols
        mode_rates = mode.staged_state_equations([sig.symbol for sig in stage], speeds, sym, airframe)
    else:
        mode_rates = mode.state_equations(speeds, sym, airframe)
    speed_rates = sorted(
        (
            (sig.rotor, rate)
            for sig, rate in zip(mode.states(), mode_rates, strict=True)
            if sig.kind is SignalKind.ROTOR_SPEED
        ),
        key=lambda pair: pair[0],
    )
    if speed_rates:
        moments = moments + rotors.spin_up_reaction(layout, [rate for _, rate in speed_rates])

    inertia = _inertia_tensor(params, sym)
    form = opts.form
    r_bi = form.attitude_matrix(s)  # body -> inertial
    gravity = sp.Matrix([0, 0, sym["g"]])
    lin = (r_bi[:, 2] * thrust if airframe.axial else r_bi * force) / sym["m"] - gravity  # eqs. (9)-(11)
    if params.aero:  # docs/conventions.md "Aerodynamic effects", at the form's body rates
        extra = _aero_wrench(layout, aero_speeds, r_bi, s, sym, form.body_rates(s))
        lin = lin + r_bi * extra.force / sym["m"]
        moments = moments + extra.moment
    attitude = form.attitude_equations(s, inertia, moments, airframe.rotating_inertia, momentum)

    h = [s["x_dot"], lin[0], s["y_dot"], lin[1], s["z_dot"], lin[2], *attitude]
    h += mode_rates
    h = sp.Matrix(h)

    used = (h.free_symbols | stage_exprs.free_symbols) & set(sym.values())
    extra = {g.name: g for g in airframe.parameter_symbols(mode)}
    parameters = tuple(
        _model_parameter(name, symbol, params, extra) for name, symbol in sorted(sym.items()) if symbol in used
    )
    return QuadrotorModel(
        params=params,
        mode=mode,
        states=tuple(states),
        inputs=tuple(inputs),
        parameters=parameters,
        stage=stage,
        stage_exprs=stage_exprs,
        h=h,
        mixer=mixer,
        rotor_speeds=tuple(speeds),
        airframe=airframe,
    )


def translational_lift_along_z(model: QuadrotorModel) -> sp.Expr:
    """sum_i k_h (|v_i|^2 - (v_i . a_i)^2) a_i,z [N]: the translational lift's part of the thrust
    along z_B at the model's state (docs/conventions.md "Aerodynamic effects"), 0 without
    aerodynamic terms; v_i is rotor i's air-relative velocity, with the form's body rates."""
    if not model.params.aero:
        return sp.Integer(0)
    s = {sig.name: sig.symbol for sig in model.states}
    sym = {name: _sym(name) for name in ("k_h", "w_x", "w_y", "w_z")}
    form = model.form
    v_a = aero.air_velocity(
        form.attitude_matrix(s),
        sp.Matrix([s["x_dot"], s["y_dot"], s["z_dot"]]),
        sp.Matrix([sym["w_x"], sym["w_y"], sym["w_z"]]),
    )
    omega = form.body_rates(s)
    total = sp.Integer(0)
    for rotor in model.airframe.rotors:
        v_i = aero.rotor_velocity(v_a, omega, rotor.position)
        total += aero.translational_lift(v_i, sym["k_h"], rotor.axis) * rotor.axis[2]
    return total


def _inertia_tensor(params: Parameters, sym: dict) -> sp.Matrix:
    """diag(Ix, Iy, Iz), with the products of inertia Ixy, Ixz, Iyz [kg m^2] where the file gives
    them non-zero (each then a parameter of f)."""
    tensor = sp.diag(sym["Ix"], sym["Iy"], sym["Iz"])
    for (i, j), key in (((0, 1), "Ixy"), ((0, 2), "Ixz"), ((1, 2), "Iyz")):
        if params[key] != 0.0:
            tensor[i, j] = tensor[j, i] = sym[key]
    return tensor


def _aero_wrench(layout, speeds, r_bi, s, sym, body_rates) -> aero.AeroWrench:
    """The aerodynamic force and moment in body axes (docs/conventions.md "Aerodynamic effects") of a
    vehicle with attitude ``r_bi`` (body -> inertial) and body rates ``body_rates`` [rad/s]."""
    v_a = aero.air_velocity(
        r_bi, sp.Matrix([s["x_dot"], s["y_dot"], s["z_dot"]]), sp.Matrix([sym["w_x"], sym["w_y"], sym["w_z"]])
    )
    return aero.aero_wrench(layout, speeds, v_a, body_rates, aero.AeroCoefficients.from_symbols(sym))


def _model_parameter(name: str, symbol: sp.Symbol, params: Parameters, extra: dict) -> ModelParameter:
    if name in extra:  # the geometry of [[rotor]] tables and the wrench modes' allocation
        g = extra[name]
        return ModelParameter(name, g.unit, g.description, symbol, g.value)
    if name in _DERIVED_SYMBOLS:
        unit, description, getter = _DERIVED_SYMBOLS[name]
        return ModelParameter(name, unit, description, symbol, float(getter(params)))
    spec = SPEC_BY_KEY[name]
    return ModelParameter(name, spec.unit, spec.description, symbol, float(params[name]))
