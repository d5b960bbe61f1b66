"""Monte Carlo robustness of the hover LQR: thousands of perturbed vehicles in closed loop.

The question is "does my LQR still recover when the mass is 20 % off and the inertia 30 %
off?".  The lqr study's discrete LQR (:func:`quadgen.sims.lqr_hover.design`, the weights of
:class:`~quadgen.sims.study_configs.LqrConfig`, the actuator limits) is designed once on the
nominal vehicle and closes the loop, u = clip(u* - K e, u_min, u_max) every control
period, on every sampled vehicle from a sampled upset; e = x (-) x* is the linearisation's error
state (:func:`quadgen.codegen.linearize.state_error_function`: x - x* in the Euler forms, the
rotation vector of q* q in place of q in the quaternion form).

The study is a package, one concern a module (each imports only those above it):

- :mod:`~quadgen.sims.montecarlo.design`: the nominal design and the model functions, built
  once per process and cached by the parameters' content (the Dask workers rely on it);
- :mod:`~quadgen.sims.montecarlo.sampling`: the plan every chunk is evaluated from, and the draws
  of sample ``i``'s parameters and upset (reproducible whatever the threads, workers or chunks);
- :mod:`~quadgen.sims.montecarlo.rollout`: the closed-loop rollouts, on the generated C's batch
  or as a CasADi ``map`` (the cross-check);
- :mod:`~quadgen.sims.montecarlo.statistics`: the recovery criterion, the per-chunk measures and
  histograms, their reduction and the result;
- :mod:`~quadgen.sims.montecarlo.driver`: one chunk (draw, roll out, reduce: the Dask task) and
  :func:`run`, which designs, samples, rolls out locally or on Dask and reduces;
- :mod:`~quadgen.sims.montecarlo.report`: the summary table and the figure.

This module re-exports their public names: ``quadgen.sims.montecarlo.run``, ``.plot`` and
``.summary_table`` are the study's entry points (:mod:`quadgen.sims.studies`).
"""

from quadgen.sims.montecarlo.design import Design, euler_angles, functions_for, nominal_design
from quadgen.sims.montecarlo.driver import DASK_THRESHOLD, chunks_of, evaluate_chunk, run
from quadgen.sims.montecarlo.report import plot, summary_table
from quadgen.sims.montecarlo.rollout import c_model_for, rollout_feedback
from quadgen.sims.montecarlo.sampling import MAX_REDRAWS, Identified, Plan, draw_sample, make_plan, physical
from quadgen.sims.montecarlo.statistics import (
    ChunkResult,
    MonteCarloResult,
    Reducer,
    WorstCase,
    dataclass_without,
    measures,
    settle,
)

__all__ = [
    "DASK_THRESHOLD",
    "MAX_REDRAWS",
    "ChunkResult",
    "Design",
    "Identified",
    "MonteCarloResult",
    "Plan",
    "Reducer",
    "WorstCase",
    "c_model_for",
    "chunks_of",
    "dataclass_without",
    "draw_sample",
    "euler_angles",
    "evaluate_chunk",
    "functions_for",
    "make_plan",
    "measures",
    "nominal_design",
    "physical",
    "plot",
    "rollout_feedback",
    "run",
    "settle",
    "summary_table",
]
