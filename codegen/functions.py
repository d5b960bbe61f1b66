"""CasADi functions of a derived model: dynamics, exact Jacobians and a fixed-step RK4 step.

Every function has named inputs and outputs and takes the state and input in the model's
order (``model.state_names``, ``model.input_names``):

=================  =================================  =====================================
name               inputs -> outputs                  meaning
=================  =================================  =====================================
``dynamics``       x, u -> xdot                       f(x, u) with the parameters as constants
``dynamics_p``     x, u, p -> xdot                    f(x, u, p), p in ``model.parameters`` order
``jacobian``       x, u -> A, B                       A = df/dx, B = df/du (algorithmic differentiation)
``input_stage``    u -> v                             mixer and residual speed (v = u in voltage mode)
``state_stage``    x, v -> xdot                       rigid body and motors
``step``           x, u, dt -> x_next                 RK4 over dt [s] in ``substeps`` equal sub-steps
``rotor_speeds``   x, u -> omega                      rotor speeds [rad/s]
=================  =================================  =====================================

The input stage is evaluated once per step, not once per RK4 stage.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import sympy as sp

from quadgen.codegen.sympy_to_casadi import to_casadi
from quadgen.model.quadrotor import QuadrotorModel

FUNCTION_NAMES = ("dynamics", "dynamics_p", "jacobian", "input_stage", "state_stage", "step", "rotor_speeds")


@dataclass(frozen=True)
class ModelFunctions:
    """The CasADi functions of one model (see the module docstring for each signature)."""

    model: QuadrotorModel
    dynamics: ca.Function
    dynamics_p: ca.Function
    jacobian: ca.Function
    input_stage: ca.Function
    state_stage: ca.Function
    step: ca.Function
    rotor_speeds: ca.Function

    @property
    def substeps(self) -> int:
        return self.model.params.codegen.substeps

    def save(self, folder: Path) -> list[Path]:
        """Serialize every function as ``<name>.casadi`` into ``folder``; returns the paths."""
        paths = []
        for name in FUNCTION_NAMES:
            path = Path(folder) / f"{name}.casadi"
            getattr(self, name).save(str(path))
            paths.append(path)
        return paths


def rk4_steps(state_stage: ca.Function, x, v, dt, substeps: int):
    """Classic RK4 with ``substeps`` equal sub-steps of dt/substeps on xdot = h(x, v)."""
    h = dt / substeps
    for _ in range(substeps):
        k1 = state_stage(x, v)
        k2 = state_stage(x + h / 2 * k1, v)
        k3 = state_stage(x + h / 2 * k2, v)
        k4 = state_stage(x + h * k3, v)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def build_functions(model: QuadrotorModel) -> ModelFunctions:
    """Translate the model to CasADi SX and build its functions."""
    x = ca.SX.sym("x", model.nx)
    u = ca.SX.sym("u", model.nu)
    # In voltage mode the rotor speeds are states and there is no input stage: v = u.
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
    stage_expr = to_casadi(model.stage_exprs, constants) if model.stage else u
    input_stage = ca.Function("input_stage", [u], [stage_expr], ["u"], ["v"])
    state_stage = ca.Function("state_stage", [x, v], [to_casadi(model.h, constants)], ["x", "v"], ["xdot"])

    xdot = state_stage(x, input_stage(u))
    dynamics = ca.Function("dynamics", [x, u], [xdot], ["x", "u"], ["xdot"])

    with_p = symbols(with_p=True)
    stage_p = to_casadi(model.stage_exprs, with_p) if model.stage else u
    h_p = to_casadi(model.h, with_p)
    xdot_p = ca.substitute(h_p, v, stage_p)
    dynamics_p = ca.Function("dynamics_p", [x, u, p], [xdot_p], ["x", "u", "p"], ["xdot"])

    jacobian = ca.Function("jacobian", [x, u], [ca.jacobian(xdot, x), ca.jacobian(xdot, u)],
                           ["x", "u"], ["A", "B"])
    x_next = rk4_steps(state_stage, x, input_stage(u), dt, model.params.codegen.substeps)
    step = ca.Function("step", [x, u, dt], [x_next], ["x", "u", "dt"], ["x_next"])

    speeds = to_casadi(sp.Matrix(list(model.rotor_speeds)), constants)
    speeds = ca.substitute(speeds, v, stage_expr)
    rotor_speeds = ca.Function("rotor_speeds", [x, u], [speeds], ["x", "u"], ["omega"])
    return ModelFunctions(model, dynamics, dynamics_p, jacobian, input_stage, state_stage, step, rotor_speeds)


def load_function(path: Path) -> ca.Function:
    """Load a serialized ``.casadi`` function (no SymPy needed)."""
    return ca.Function.load(str(path))
