"""The rollout backends of the Monte Carlo study: n perturbed vehicles in closed loop.

:func:`rollout_feedback` has plain NumPy arguments and results, so that the batched C runtime
can replace the CasADi implementation behind it: the default backend is the generated C's
``P_simulate_feedback``, compiled once per process (:func:`c_model_for`); ``backend="casadi"``
runs the same closed loop as a CasADi ``map``, its law
:meth:`quadgen.sims.closed_loop.ClippedLqr.symbolic`.  tests/test_batch.py checks that the two
agree bit for bit.  The compiled models and the mapped CasADi periods are cached per process
(module-level dictionaries, keyed by the parameters' fingerprint).
"""

from __future__ import annotations

import numpy as np

from quadgen.model.signals import SignalKind
from quadgen.sims.closed_loop import ClippedLqr

_ROLLOUTS: dict[tuple, object] = {}  # the mapped CasADi closed loops, per shape


def rollout_feedback(
    functions, x0s, params_matrix, K, x_ref, u_ref, u_min, u_max, dt, n_sub, steps, threads: int = 1, backend: str = "c"
):
    """Closed-loop rollouts of n vehicles, each with its own parameters.

    Every control period: u = clip(u_ref - K e, u_min, u_max), e = x (-) x_ref (the error state
    of :func:`quadgen.codegen.linearize.state_error_function`), then ``n_sub`` steps
    of ``dt`` [s], each as the generated ``step`` (and ``P_step``) does it: ``substeps`` RK4
    sub-steps (:func:`quadgen.codegen.functions.rk4_steps`) on ``dynamics_p``.

    The default backend is the generated C's ``P_simulate_feedback`` (compiled once per model
    into the content-addressed cache, :func:`quadgen.codegen.compiled.compile_functions`); the
    trajectories are independent, so the result does not depend on ``threads``.  ``backend=
    "casadi"`` runs the same closed loop as a CasADi ``map`` (the cross-check of
    tests/test_batch.py: the two agree bit for bit in double).

    Parameters
    ----------
    functions : ModelFunctions
        Its ``dynamics_p`` (x, u, p -> xdot) and ``model.parameters`` order.
    x0s : (n, nx) array
        Initial states.
    params_matrix : (n, np) array
        Every vehicle's parameters, in ``functions.model.parameters`` order, SI units.
    K : (nu, ne) array;  x_ref : (nx,);  u_ref, u_min, u_max : (nu,)
    dt : float
        RK4 step [s];  ``n_sub`` steps make one control period.
    steps : int
        Control periods.
    threads : int
        Evaluation threads.
    backend : "c" or "casadi"

    Returns
    -------
    states : (n, steps + 1, nx) array
        The state at every control instant, x0 first.  NaN or inf once a run diverged.
    first_nonfinite : (n,) int array
        Index of the first control instant with a non-finite state, -1 if none.
    """
    if backend == "casadi":
        return _rollout_casadi(functions, x0s, params_matrix, K, x_ref, u_ref, u_min, u_max, dt, n_sub, steps, threads)
    if backend != "c":
        raise ValueError(f"rollout backend {backend!r}: expected 'c' or 'casadi'")
    x0s = np.atleast_2d(np.asarray(x0s, float))
    n = x0s.shape[0]
    params = np.atleast_2d(np.asarray(params_matrix, float)).reshape(n, -1)
    states, status = c_model_for(functions).simulate_feedback(
        x0s, K, x_ref, u_ref, u_min, u_max, float(dt), int(n_sub), int(steps), params=params, threads=int(threads)
    )
    # The C's status is the control period k whose end state (row k + 1) first turned non-finite.
    first = np.where(status >= 0, status + 1, -1).astype(int)
    return states, first


_C_MODELS: dict[str, object] = {}  # Parameters.fingerprint -> CModel, one compile per process


def c_model_for(functions):
    """The generated C of ``functions`` (without trim constants, which the rollouts do not use),
    compiled into the cache once per process (keyed by the parameters' content, not by object id,
    which Python reuses)."""
    key = functions.model.params.fingerprint
    if key not in _C_MODELS:
        from quadgen.codegen.compiled import compile_functions

        _C_MODELS[key] = compile_functions(
            functions, None, None, "not solved for the Monte Carlo rollouts, which do not use it"
        )
    return _C_MODELS[key]


def _rollout_casadi(functions, x0s, params_matrix, K, x_ref, u_ref, u_min, u_max, dt, n_sub, steps, threads):
    """The closed loop as a CasADi ``map`` over the n vehicles, one call per control period."""
    x0s = np.atleast_2d(np.asarray(x0s, float))
    n, nx = x0s.shape
    key = (functions.model.params.fingerprint, float(dt), int(n_sub), n, int(threads))
    if key not in _ROLLOUTS:
        _ROLLOUTS.clear()  # one chunk shape at a time (the last chunk may be shorter)
        _ROLLOUTS[key] = _casadi_period(functions, dt, n_sub).map(n, "thread", threads)
    period = _ROLLOUTS[key]
    column = lambda a: np.asarray(a, float).reshape(-1, 1)  # noqa: E731 - broadcast to all vehicles
    fixed = (
        np.asarray(params_matrix, float).T,
        np.asarray(K, float),
        column(x_ref),
        column(u_ref),
        column(u_min),
        column(u_max),
    )
    states = np.empty((n, steps + 1, nx))
    states[:, 0] = x0s
    x = x0s.T
    for k in range(steps):  # one call per control period for all n vehicles (faster than mapaccum)
        x = period(x, *fixed)
        states[:, k + 1] = np.asarray(x).T
    bad = ~np.all(np.isfinite(states), axis=2)
    first = np.where(bad.any(axis=1), bad.argmax(axis=1), -1)
    return states, first


def _casadi_period(functions, dt, n_sub):
    """One vehicle over one control period: (x, p, K, x_ref, u_ref, u_min, u_max) -> x_next."""
    import casadi as ca

    from quadgen.codegen.functions import rk4_steps
    from quadgen.codegen.linearize import state_error_function

    model = functions.model
    x = ca.SX.sym("x", model.nx)
    p = ca.SX.sym("p", len(model.parameters))
    error = state_error_function(model)
    K = ca.SX.sym("K", model.nu, error.size1_out(0))
    x_ref, u_ref = ca.SX.sym("x_ref", model.nx), ca.SX.sym("u_ref", model.nu)
    u_min, u_max = ca.SX.sym("u_min", model.nu), ca.SX.sym("u_max", model.nu)
    u = ClippedLqr(K, x_ref, u_ref, u_min, u_max, error).symbolic(x)
    stage = lambda xs, us: functions.dynamics_p(xs, us, p)  # noqa: E731 - u is constant over a step
    quaternion = model.state_indices(SignalKind.ATTITUDE_QUATERNION)  # renormalised after each sub-step, as P_step
    x_next = x
    for _ in range(n_sub):
        x_next = rk4_steps(stage, x_next, u, dt, functions.substeps, quaternion)
    return ca.Function(
        "closed_loop_period",
        [x, p, K, x_ref, u_ref, u_min, u_max],
        [x_next],
        ["x", "p", "K", "x_ref", "u_ref", "u_min", "u_max"],
        ["x_next"],
    )
