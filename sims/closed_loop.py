"""The clipped-LQR closed loop on the compiled C: the one definition the studies fly.

The law, evaluated at every control instant k from the state x_k:

    u_k = clip(u_ref - K e(x_k, x_ref), u_min, u_max)

e = x (-) x_ref the linearisation's error state (:func:`quadgen.codegen.linearize.state_error_function`:
x - x_ref in the Euler forms, the rotation vector of q_ref* q in place of q in the quaternion
form), K (nu, ne) acting on it.  u_k is held over one control period of ``n_sub`` RK4 steps of
``step`` seconds of the compiled model, ``CModel.simulate(x_k, tile(u_k, (n_sub, 1)), step)``,
whose last row is x_{k+1}.  Inputs listed as *dead* (a failed rotor) are held at 0 after the
clip.  A control period whose clip changed the law's input counts as *saturated*.

:class:`ClippedLqr` is the law (its gain, reference, trim input and limits); :func:`run_closed_loop`
flies it, for the lqr study (:mod:`quadgen.sims.lqr_hover`: unclipped and clipped, a moving
reference, dead rotors), the MPC study's comparison (:mod:`quadgen.sims.mpc`) and the rotor
failure (:mod:`quadgen.sims.failure`: the law switched at the detection, the rotor dead from the
failure, a stop once the altitude is lost).  :meth:`ClippedLqr.symbolic` is the same law on
CasADi symbols, with ``fmin``/``fmax`` for the clip: the Monte Carlo study's CasADi backend
builds its closed-loop period from it (:mod:`quadgen.sims.montecarlo.rollout`).

Where the C mirrors it
    The generated C's ``P_simulate_feedback`` (``P_feedback_run`` in
    ``codegen/templates/source.c.j2``) runs this law for n vehicles at once, each with its own
    runtime parameters: ``P_state_error``, K e summed in the order of the error-state index,
    ``fmin(fmax(u_ref - K e, u_min), u_max)``, then ``n_sub`` RK4 steps of ``P_rk4_p``.  It is
    the Monte Carlo's default backend; tests/test_batch.py checks it bit for bit against the
    CasADi period built from :meth:`ClippedLqr.symbolic` and against a Python loop of the law.
    The NumPy law here computes K e as a matrix product (``K @ e``, summed in BLAS's order) and
    clips with ``np.clip``: :func:`run_closed_loop` on the compiled C equals
    ``P_simulate_feedback`` to rounding, not necessarily to the bit (tests/test_closed_loop.py
    compares the two); the lqr, mpc and failure studies' numbers are this NumPy law's.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from quadgen.codegen.c_runtime import NonFiniteState

END_OF_RUN = "end of the run"
NON_FINITE = "non-finite state"


@dataclass(frozen=True)
class ClippedLqr:
    """u = clip(u_ref - K e(x, x_ref), u_min, u_max), e = ``error(x, x_ref)``.

    ``error`` is the model's error-state function (a CasADi Function (x, x_ref) -> e,
    :func:`quadgen.codegen.linearize.state_error_function`); the other fields are NumPy arrays,
    or CasADi symbols for :meth:`symbolic`.
    """

    K: np.ndarray  # (nu, ne) on the error state
    x_ref: np.ndarray  # (nx,) the reference (a trim, or a target)
    u_ref: np.ndarray  # (nu,) the trim input
    u_min: np.ndarray  # (nu,)
    u_max: np.ndarray  # (nu,)
    error: object  # casadi.Function (x, x_ref) -> e

    def unclipped(self, x: np.ndarray, x_ref: np.ndarray | None = None) -> np.ndarray:
        """u_ref - K e(x, x_ref) (a new array); ``x_ref`` in place of the law's own, if given."""
        ref = self.x_ref if x_ref is None else x_ref
        return self.u_ref - self.K @ np.array(self.error(x, ref)).ravel()

    def __call__(
        self, x: np.ndarray, x_ref: np.ndarray | None = None, *, clip: bool = True, dead: Sequence[int] = ()
    ) -> tuple[np.ndarray, bool]:
        """(u, saturated) at state ``x``: the law, clipped unless ``clip`` is False, with the
        ``dead`` inputs then set to 0; ``saturated`` is whether the clip changed any input (a
        dead input does not count)."""
        u = self.unclipped(x, x_ref)
        saturated = False
        if clip:
            clipped = np.clip(u, self.u_min, self.u_max)
            saturated = bool(np.any(clipped != u))
            u = clipped
        u[list(dead)] = 0.0
        return u, saturated

    def symbolic(self, x):
        """The clipped law on CasADi expressions: ``fmin(fmax(u_ref - mtimes(K, e), u_min),
        u_max)``, as the generated C's ``P_simulate_feedback`` computes it."""
        import casadi as ca

        return ca.fmin(ca.fmax(self.u_ref - ca.mtimes(self.K, self.error(x, self.x_ref)), self.u_min), self.u_max)


@dataclass(frozen=True)
class ClosedLoopRun:
    """What :func:`run_closed_loop` flew.

    ``states`` holds x_0 .. x_m, every one finite; ``inputs`` the input of each period flown:
    (m, nu), or (m + 1, nu) when the run ended at a non-finite state (the input of the period
    that diverged is kept).
    """

    states: np.ndarray  # (m + 1, nx)
    inputs: np.ndarray  # (m, nu) or (m + 1, nu)
    saturated: int  # control periods in which the clip changed the law's input
    ended: str  # END_OF_RUN, NON_FINITE, or the reason the stop callback gave
    nonfinite: tuple[int, int] | None = None  # (control period, RK4 step in it) of the first non-finite state


def run_closed_loop(
    cmodel,
    law: ClippedLqr | Callable[[int], ClippedLqr],
    x0: np.ndarray,
    periods: int,
    n_sub: int,
    step: float,
    *,
    reference: Callable[[int], np.ndarray] | None = None,
    clip: bool = True,
    dead: Sequence[int] | Callable[[int], Sequence[int]] = (),
    stop: Callable[[int, np.ndarray], str | None] | None = None,
    on_period: Callable[[int], None] | None = None,
) -> ClosedLoopRun:
    """Fly ``law`` on the compiled model ``cmodel`` (a :class:`~quadgen.codegen.c_runtime.CModel`)
    for ``periods`` control periods of ``n_sub`` RK4 steps of ``step`` [s], from ``x0``.

    Each argument that may change over the run is a constant or a function of the period index
    k: ``law`` (a :class:`ClippedLqr`, or k -> the law flown in period k), ``reference`` (k ->
    x_ref(k), in place of the law's own reference), ``dead`` (the inputs held at 0, or k -> them).
    ``clip`` False flies the unclipped law.  The run ends after ``periods`` periods
    (:data:`END_OF_RUN`), at the first period whose RK4 steps give a non-finite state
    (:data:`NON_FINITE`, the C stops there: that state is not kept, ``nonfinite`` says where), or
    once ``stop(k, x_next)`` returns a reason (a non-empty string) after period k (x_next kept).
    ``on_period(k)`` is called after each period flown to a finite state (a progress bar's count).
    """
    x0 = np.asarray(x0, float)
    law_of = law if callable(law) and not isinstance(law, ClippedLqr) else (lambda k: law)
    dead_of = dead if callable(dead) else (lambda k: dead)
    xs = np.empty((periods + 1, x0.size))
    us = np.empty((periods, cmodel.nu))
    xs[0] = x0
    saturated = 0
    for k in range(periods):
        u, hit = law_of(k)(xs[k], None if reference is None else reference(k), clip=clip, dead=dead_of(k))
        saturated += int(hit)
        us[k] = u
        try:
            xs[k + 1] = cmodel.simulate(xs[k], np.tile(u, (n_sub, 1)), step)[-1]
        except NonFiniteState as exc:  # P_simulate stopped at the first non-finite state
            return ClosedLoopRun(xs[: k + 1], us[: k + 1], saturated, NON_FINITE, (k, exc.step))
        if on_period is not None:
            on_period(k)
        reason = None if stop is None else stop(k, xs[k + 1])
        if reason:
            return ClosedLoopRun(xs[: k + 2], us[: k + 1], saturated, reason)
    return ClosedLoopRun(xs, us, saturated, END_OF_RUN)
