"""CasADi functions of a derived model: dynamics, exact Jacobians and a fixed-step RK4 step.

Every function has named inputs and outputs and takes the state and input in the model's
order (``model.state_names``, ``model.input_names``):

====================  =================================  ===================================
name                  inputs -> outputs                  meaning
====================  =================================  ===================================
``dynamics``          x, u -> xdot                       f(x, u) with the parameters as constants
``dynamics_p``        x, u, p -> xdot                    f(x, u, p), p in ``model.parameters`` order
``jacobian``          x, u -> A, B                       A = df/dx, B = df/du (algorithmic differentiation)
``jacobian_p``        x, u, p -> A, B                    the same at the parameters p
``jacobian_params``   x, u, p -> dxdot_dp                df/dp (nx x np), algorithmic differentiation
``input_stage``       u -> v                             mixer and residual speed; motor commands: their
                                                         commanded speeds; v = u in the other modes
``state_stage``       x, v -> xdot                       rigid body and motors
``step``              x, u, dt -> x_next                 RK4 over dt [s] in ``substeps`` equal sub-steps
                                                         (quaternion form: q renormalised after each)
``step_p``            x, u, dt, p -> x_next              the same at the parameters p
``rotor_speeds``      x, u -> omega                      rotor speeds [rad/s]
====================  =================================  ===================================

Shapes: x (nx,), u (nu,), p (np,), dt a scalar [s]; A (nx, nx), B (nx, nu), dxdot_dp (nx, np).
The input stage is evaluated once per step, not once per RK4 stage, in ``step`` and ``step_p``
alike.

The runtime parameter vector p holds the parameters of f in ``model.parameters`` order (sorted
by name, each with its SI unit; ``model.json`` lists them as ``model_parameters``).  Its default
is :attr:`ModelFunctions.default_parameters`.  CasADi evaluates any p it is given, so a vector
built by hand should pass :func:`check_parameter_vector` first: a negative mass gives finite,
meaningless numbers, not an error.
"""

from __future__ import annotations

import functools
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np
import sympy as sp

from quadgen.codegen.options import codegen_options
from quadgen.codegen.sympy_to_casadi import to_casadi
from quadgen.model.errors import QuadgenError
from quadgen.model.parameters import INERTIA_KEYS, SPEC_BY_KEY, check_inertia_tensor
from quadgen.model.quadrotor import QuadrotorModel
from quadgen.model.signals import SignalKind

FUNCTION_NAMES = (
    "dynamics",
    "dynamics_p",
    "jacobian",
    "jacobian_p",
    "jacobian_params",
    "input_stage",
    "state_stage",
    "step",
    "step_p",
    "rotor_speeds",
)


@dataclass(frozen=True)
class ModelFunctions:
    """The CasADi functions of one model (see the module docstring for each signature)."""

    model: QuadrotorModel
    dynamics: ca.Function
    dynamics_p: ca.Function
    jacobian: ca.Function
    jacobian_p: ca.Function
    jacobian_params: ca.Function
    input_stage: ca.Function
    state_stage: ca.Function
    step: ca.Function
    step_p: ca.Function
    rotor_speeds: ca.Function
    input_stage_p: ca.Function  # u, p -> v: the input stage with p as an input (not saved)
    state_stage_p: ca.Function  # x, v, p -> xdot: the state stage with p as an input (not saved)

    @property
    def substeps(self) -> int:
        return codegen_options(self.model.params).substeps

    @property
    def parameter_names(self) -> tuple[str, ...]:
        """Names of the entries of p, in order (``model.json``'s ``model_parameters``)."""
        return tuple(q.name for q in self.model.parameters)

    @property
    def default_parameters(self) -> np.ndarray:
        """p of the parameter file, shape (np,), SI units; a new array on every access."""
        return np.array([q.value for q in self.model.parameters], dtype=float)

    def parameter_vector(self, **values: float) -> np.ndarray:
        """The default p with some entries changed by name (SI units), checked.

        ``fns.parameter_vector(m=0.7, Ix=6e-3)``.  Unlike ``Parameters.replace`` nothing is
        derived again: changing ``b`` here does not change ``CT``, and ``b`` does not follow
        a changed ``D``.

        Raises
        ------
        QuadgenError
            For a name that is not a parameter of this model, or a vector that
            :func:`check_parameter_vector` refuses.
        """
        p = self.default_parameters
        names = self.parameter_names
        for name, value in values.items():
            if name not in names:
                raise QuadgenError(
                    f"parameter '{name}' is not a parameter of this model's f; p holds: {', '.join(names)}"
                )
            p[names.index(name)] = value
        return check_parameter_vector(self.model, p)

    def save(self, folder: Path) -> list[Path]:
        """Serialize every function as ``<name>.casadi`` into ``folder``; returns the paths."""
        paths = []
        for name in FUNCTION_NAMES:
            path = Path(folder) / f"{name}.casadi"
            getattr(self, name).save(str(path))
            paths.append(path)
        return paths


def check_parameter_vector(model: QuadrotorModel, p: Sequence[float]) -> np.ndarray:
    """p as a float array of shape (np,), after the physical checks of a parameter file.

    The rules are those that ``load_parameters`` applies to the file's keys, carried over to
    the parameters of f: every entry finite; g, m, Ix, Iy, Iz, l, b, d (and a rotor's own
    rotor<i>_b, rotor<i>_d), R, Ke, Kt > 0;
    J_rot >= 0, and > 0 where the motor is in the model (voltage inputs); L > 0 (it is a
    parameter of f only when the inductance is modelled); Ix, Iy, Iz satisfy the triangle
    inequality of principal inertias (each <= the sum of the other two); the wind w_x, w_y,
    w_z of aerodynamic models may have any sign.

    Raises
    ------
    QuadgenError
        One line naming the entry (index and name), its value with its unit, and the rule.
    """
    names = [q.name for q in model.parameters]
    try:
        values = np.asarray(p, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise QuadgenError(
            f"parameter vector {p!r}: not a vector of numbers; expected {len(names)} "
            f"values in the order {', '.join(names)}"
        ) from None
    if values.size != len(names):
        raise QuadgenError(
            f"parameter vector has {values.size} entries; this model's p has {len(names)}, "
            f"in the order {', '.join(names)}"
        )
    for i, q in enumerate(model.parameters):
        rule = parameter_rule(model, q.name)
        value = float(values[i])
        where = f"p[{i}] = {q.name} = {value!r} {q.unit}"
        if not math.isfinite(value):
            raise QuadgenError(f"{where}: must be finite (not NaN or inf)")
        if rule == "positive" and value <= 0:
            raise QuadgenError(f"{where}: must be > 0 ({q.description})")
        if rule == "non-negative" and value < 0:
            raise QuadgenError(f"{where}: must be >= 0 ({q.description})")
        if rule == "fraction" and not 0 <= value <= 1:
            raise QuadgenError(f"{where}: must be in [0, 1] ({q.description})")
    if all(n in names for n in ("Ix", "Iy", "Iz")):
        entry = {n: float(values[names.index(n)]) for n in INERTIA_KEYS.values() if n in names}
        tensor = np.zeros((3, 3))
        for (i, j), n in INERTIA_KEYS.items():
            tensor[i, j] = tensor[j, i] = entry.get(n, 0.0)

        def error(key, value, reason):
            return QuadgenError(f"p[{names.index(key)}] = {key} = {entry[key]!r} kg*m^2: {reason}")

        # the test of the C's P_params_check: the general one where products are parameters of f
        check_inertia_tensor(tensor, error, general=len(entry) > 3)
    return values.copy()


# The rules of a parameter of f (:func:`parameter_rule`) as data: the C comparison with 0 that
# P_params_check makes (None: finiteness only) and the text the header documents; a "fraction"
# (PX4's THR_MDL_FAC) is also compared with 1 (FRACTION_MAXIMUM).
PARAMETER_RULES = {
    "positive": (">", "> 0"),
    "non-negative": (">=", ">= 0"),
    "fraction": (">=", "in [0, 1]"),
    "finite": (None, "any finite value"),
}
FRACTION_MAXIMUM = 1.0

_OWN_COEFFICIENT = re.compile(r"^rotor\d+_(?=(b|d|J_rot)$)")


def parameter_rule(model: QuadrotorModel, name: str) -> str:
    """ "positive", "non-negative", "fraction" (in [0, 1]) or "finite" (the wind) for one parameter of f (see
    :func:`check_parameter_vector`)."""
    name = _OWN_COEFFICIENT.sub("", name)  # a rotor's own b, d, J_rot (rotor3_b) follow the airframe's rule
    if name in ("b", "d"):  # CT rho D^4 / (2 pi)^2 and CP rho D^5 / (2 pi)^3 of positive keys
        return "positive"
    if name == "J_rot":  # divides the motor's torque balance (voltage inputs); else it scales terms
        return "positive" if model.mode.motor_in_model else "non-negative"
    if name == "L":  # in f only with the inductance modelled, where the file needs L > 0 too
        return "positive"
    if name not in SPEC_BY_KEY or SPEC_BY_KEY[name].signed:
        # the wind and the products of inertia; a [[rotor]] table's coordinates and the wrench
        # modes' allocation (model/quadrotor.py AirframeModel): any finite value
        return "finite"
    spec = SPEC_BY_KEY[name]
    if spec.maximum is not None:
        if spec.maximum == FRACTION_MAXIMUM and not spec.positive:
            return "fraction"
        # a bound no rule here checks: refused, so that check_parameter_vector and the C's
        # P_params_check never pass silently a value the parameter file would refuse
        raise QuadgenError(
            f"parameter {name}: its range ({'> 0' if spec.positive else '>= 0'}, <= {spec.maximum:g}) has no rule "
            "in check_parameter_vector and P_params_check (only [0, 1], a fraction)"
        )
    return "positive" if spec.positive else "non-negative"


def rk4_steps(state_stage, x, v, dt, substeps: int, quaternion: Sequence[int] = ()):
    """Classic RK4 with ``substeps`` equal sub-steps of dt/substeps on xdot = h(x, v).

    ``state_stage`` is any callable (x, v) -> xdot on SX, such as the ``state_stage`` function.
    ``quaternion`` holds the indices of the attitude quaternion (qw, qx, qy, qz) in the
    quaternion form, empty otherwise; q is divided by its norm after every sub-step (docs/conventions.md
    "Quaternion attitude": the ODE keeps |q| = 1, RK4 does not).
    """
    h = dt / substeps
    for _ in range(substeps):
        k1 = state_stage(x, v)
        k2 = state_stage(x + h / 2 * k1, v)
        k3 = state_stage(x + h / 2 * k2, v)
        k4 = state_stage(x + h * k3, v)
        x = x + h / 6 * (k1 + 2 * (k2 + k3) + k4)  # as the C: one multiplication fewer per state
        if quaternion:
            x = normalize_quaternion(x, quaternion)
    return x


def normalize_quaternion(x, quaternion: Sequence[int]):
    """x with the entries at ``quaternion`` divided by their 2-norm (SX or MX column)."""
    idx = list(quaternion)
    q = x[idx]
    inv_norm = 1 / ca.sqrt(ca.dot(q, q))
    parts = [x[i] * inv_norm if i in idx else x[i] for i in range(x.shape[0])]
    return ca.vertcat(*parts)


def build_functions(model: QuadrotorModel) -> ModelFunctions:
    """Translate the model to CasADi SX and build its functions."""
    x = ca.SX.sym("x", model.nx)
    u = ca.SX.sym("u", model.nu)
    # Where the rotor speeds are states there is no input stage, v = u (voltage, speed_command);
    # motor commands' stage is their commanded speeds (InputMode.command_stage).
    stage_symbols = list(model.v) if model.stage else list(model.u)
    v = ca.SX.sym("v", len(stage_symbols))
    p = ca.SX.sym("p", len(model.parameters))
    dt = ca.SX.sym("dt")

    def symbols(with_p: bool) -> dict:
        table = {s: x[i] for i, s in enumerate(model.x)}
        table.update({s: u[i] for i, s in enumerate(model.u)})
        table.update({s: v[i] for i, s in enumerate(stage_symbols)})
        for i, q in enumerate(model.parameters):
            table[q.symbol] = p[i] if with_p else ca.SX(q.value)
        return table

    constants = symbols(with_p=False)
    parameter_symbols = [q.symbol for q in model.parameters]
    stage_expr = to_casadi(model.stage_exprs, constants, parameter_symbols) if model.stage else u
    input_stage = ca.Function("input_stage", [u], [stage_expr], ["u"], ["v"])
    state_stage = ca.Function(
        "state_stage", [x, v], [to_casadi(model.h, constants, parameter_symbols)], ["x", "v"], ["xdot"]
    )

    xdot = state_stage(x, input_stage(u))
    dynamics = ca.Function("dynamics", [x, u], [xdot], ["x", "u"], ["xdot"])

    # The same graphs with p as an input: the stages as functions of p, composed as above.
    with_p = symbols(with_p=True)
    stage_p = to_casadi(model.stage_exprs, with_p, parameter_symbols) if model.stage else u
    input_stage_p = ca.Function("input_stage_p", [u, p], [stage_p], ["u", "p"], ["v"])
    state_stage_p = ca.Function(
        "state_stage_p", [x, v, p], [to_casadi(model.h, with_p, parameter_symbols)], ["x", "v", "p"], ["xdot"]
    )
    xdot_p = state_stage_p(x, input_stage_p(u, p), p)
    dynamics_p = ca.Function("dynamics_p", [x, u, p], [xdot_p], ["x", "u", "p"], ["xdot"])

    jacobian = ca.Function("jacobian", [x, u], [ca.jacobian(xdot, x), ca.jacobian(xdot, u)], ["x", "u"], ["A", "B"])
    jacobian_p = ca.Function(
        "jacobian_p", [x, u, p], [ca.jacobian(xdot_p, x), ca.jacobian(xdot_p, u)], ["x", "u", "p"], ["A", "B"]
    )
    jacobian_params = ca.Function("jacobian_params", [x, u, p], [ca.jacobian(xdot_p, p)], ["x", "u", "p"], ["dxdot_dp"])
    substeps = codegen_options(model.params).substeps
    quaternion = model.state_indices(SignalKind.ATTITUDE_QUATERNION)
    x_next = rk4_steps(state_stage, x, input_stage(u), dt, substeps, quaternion)
    step = ca.Function("step", [x, u, dt], [x_next], ["x", "u", "dt"], ["x_next"])
    v_p = input_stage_p(u, p)
    x_next_p = rk4_steps(lambda xs, vs: state_stage_p(xs, vs, p), x, v_p, dt, substeps, quaternion)
    step_p = ca.Function("step_p", [x, u, dt, p], [x_next_p], ["x", "u", "dt", "p"], ["x_next"])

    speeds = to_casadi(sp.Matrix(list(model.rotor_speeds)), constants, parameter_symbols)
    speeds = ca.substitute(speeds, v, stage_expr)
    rotor_speeds = ca.Function("rotor_speeds", [x, u], [speeds], ["x", "u"], ["omega"])
    return ModelFunctions(
        model,
        dynamics,
        dynamics_p,
        jacobian,
        jacobian_p,
        jacobian_params,
        input_stage,
        state_stage,
        step,
        step_p,
        rotor_speeds,
        input_stage_p,
        state_stage_p,
    )


def load_function(path: Path) -> ca.Function:
    """Load a serialized ``.casadi`` function (no SymPy needed)."""
    return ca.Function.load(str(path))


def euler_function(model: QuadrotorModel) -> ca.Function:
    """``euler``: x -> eta, the ZYX angles (phi, theta, psi) [rad] of the state x.

    In the quaternion form they are read off R(q) (:func:`quadgen.model.frames.quaternion_to_euler`,
    the same expressions as the C's ``P_euler``); in the Euler forms they are the angle states.
    """
    x = ca.SX.sym("x", model.nx)
    table = {s: x[i] for i, s in enumerate(model.x)}
    eta = to_casadi(model.form.euler_angles({s.name: s.symbol for s in model.states}), table)
    return ca.Function("euler", [x], [eta], ["x"], ["eta"])


def attitude_function(model: QuadrotorModel) -> ca.Function:
    """``attitude``: x -> (R, eta, omega): the rotation matrix body -> inertial (3 x 3), the ZYX
    angles [rad] and the body rates [rad/s] in body axes of the state x, each as the model's
    rotational form defines it (:mod:`quadgen.model.rotational_forms`: R(q) and the rate states
    in the quaternion form; R(phi, theta, psi) and W(phi, theta) eta_dot in the Euler forms)."""
    x = ca.SX.sym("x", model.nx)
    table = {s: x[i] for i, s in enumerate(model.x)}
    s = {sig.name: sig.symbol for sig in model.states}
    form = model.form
    outputs = [
        to_casadi(sp.Matrix(e), table) for e in (form.attitude_matrix(s), form.euler_angles(s), form.body_rates(s))
    ]
    return ca.Function("attitude", [x], outputs, ["x"], ["R", "eta", "omega"])


@functools.cache
def _quaternion_product_function() -> ca.Function:
    """``quaternion_product``: (a, b) -> a b, the Hamilton product of
    :func:`quadgen.model.frames.quaternion_product` translated to CasADi (one source)."""
    from quadgen.model.frames import quaternion_product

    a, b = sp.symbols("a0:4", real=True), sp.symbols("b0:4", real=True)
    sa, sb = ca.SX.sym("a", 4), ca.SX.sym("b", 4)
    table = {**{s: sa[i] for i, s in enumerate(a)}, **{s: sb[i] for i, s in enumerate(b)}}
    return ca.Function("quaternion_product", [sa, sb], [to_casadi(quaternion_product(a, b), table)], ["a", "b"], ["ab"])


def quaternion_product_ca(a, b):
    """The Hamilton product a b of two quaternions (w, x, y, z) given as CasADi or numeric 4-vectors."""
    return _quaternion_product_function()(a, b)
