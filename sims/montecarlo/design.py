"""The nominal design of the Monte Carlo study and the model functions a process builds once.

The lqr study's discrete LQR (:func:`quadgen.sims.lqr_hover.design`) is designed once, on the
nominal vehicle (:func:`nominal_design`).  The parameters travel pickled (in the
:class:`~quadgen.sims.montecarlo.sampling.Plan`); every process (the client, each Dask worker)
builds the model functions from them once and caches them by the parameters' fingerprint
(:func:`functions_for`), as it caches the mapped Euler-angle function of :func:`euler_angles`.
These caches are module-level: one per process, never shared.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from quadgen.sims.study_configs import LqrConfig

if TYPE_CHECKING:
    from quadgen.sims.montecarlo.sampling import Plan


# --- the nominal design (the lqr study's) ------------------------------------------------------
@dataclass(frozen=True)
class Design:
    """The nominal vehicle, its hover trim and the discrete LQR designed on it."""

    functions: object  # quadgen.codegen.functions.ModelFunctions
    x_ref: np.ndarray  # (nx,) hover trim state
    u_ref: np.ndarray  # (nu,) hover trim input
    K: np.ndarray  # (nu, ne), on the error state
    u_min: np.ndarray  # (nu,)
    u_max: np.ndarray  # (nu,)
    max_stable_dt: float  # [s] the nominal model's largest stable RK4 step at hover


def nominal_design(params, control_period: float) -> Design:
    """The lqr study's design: its weights (:func:`quadgen.sims.lqr_hover.weights` with
    :class:`LqrConfig`'s defaults) and its actuator limits, on the nominal vehicle."""
    from quadgen.codegen.functions import build_functions
    from quadgen.codegen.linearize import linearize
    from quadgen.codegen.trim import solve_hover
    from quadgen.model.quadrotor import build_model
    from quadgen.sims import lqr_hover

    flight = lqr_hover._flight_params(params)
    fns = build_functions(build_model(flight))
    model = fns.model
    trim = solve_hover(fns)
    lin = linearize(fns, trim, dt=control_period)
    lqr_hover.require_lqr(lin, trim, flight.source)
    Q, R = lqr_hover.weights(model, LqrConfig(flight))
    K = lqr_hover.design(lin.Ad, lin.Bd, Q, R)
    u_min, u_max = lqr_hover.actuator_limits(flight, model)
    _remember(flight, fns)
    return Design(fns, np.asarray(trim.x, float), np.asarray(trim.u, float), K, u_min, u_max, lin.max_stable_dt)


# --- the parameters travel pickled; workers rebuild and cache the model by its fingerprint ------
_FUNCTIONS: dict[str, object] = {}  # Parameters.fingerprint -> ModelFunctions, one build per process


def _remember(params, fns) -> None:
    _FUNCTIONS[params.fingerprint] = fns


def functions_for(plan: Plan):
    """The plan's model functions, built once per process (about 1 s) and cached by content."""
    if plan.digest not in _FUNCTIONS:
        from quadgen.codegen.functions import build_functions
        from quadgen.model.quadrotor import build_model

        _FUNCTIONS[plan.digest] = build_functions(build_model(plan.recipe))
    return _FUNCTIONS[plan.digest]


_EULER: dict[tuple[str, int], object] = {}  # (Parameters.fingerprint, n) -> the mapped euler function


def euler_angles(functions, states: np.ndarray) -> np.ndarray:
    """The ZYX angles phi, theta, psi [rad] of states (..., nx), as (..., 3): the angle states in
    the Euler forms, read off q in the quaternion form (:func:`quadgen.codegen.functions.euler_function`)."""
    from quadgen.codegen.functions import euler_function

    states = np.asarray(states, float)
    rows = states.reshape(-1, states.shape[-1])
    key = (functions.model.params.fingerprint, rows.shape[0])
    if key not in _EULER:
        if len(_EULER) > 8:
            _EULER.clear()
        _EULER[key] = euler_function(functions.model).map(rows.shape[0])
    return np.array(_EULER[key](rows.T)).T.reshape(*states.shape[:-1], 3)
