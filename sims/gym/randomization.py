"""Domain randomisation: each reset draws a vehicle (its runtime parameters ``P_params``) and an
upset, as ``quadgen simulate montecarlo`` draws a sample.

The draws are the Monte Carlo's own (:func:`quadgen.sims.montecarlo.sampling.draw_sample` on a
:class:`~quadgen.sims.montecarlo.sampling.Plan` made by its ``make_plan``): one number per model
parameter, value = nominal (1 + s U(-1, 1)) + s_abs U(-1, 1) (``uniform``; N(0, 1) for
``normal``), a vehicle that is not physical redrawn; roll and pitch uniform in +-tilt, yaw in
+-yaw, x, y, z in +-offset about the hover trim.  A draw is a function of its key alone, and each
reset takes its key from the environment's ``np_random`` (``integers(0, 2**63)``), so an episode
is a function of the seed, whatever the threads.

The spread by default (:data:`DEFAULT_SPREAD`, :data:`DEFAULT_SPREAD_ABS`, the parameters the
model has): the Monte Carlo's default spread of mass, inertia, b and d (``MonteCarloConfig``),
the motor's constants R, Ke, Kt and the lag tau by 10 % (as b and d), and the wind w_x, w_y, w_z
of an aerodynamic model by +-1 m/s, +-1 m/s, +-0.5 m/s.

The plan's integration step and sub-steps are the lqr study's (``make_plan`` calls
:func:`quadgen.sims.lqr_hover.integration_step`): the environments use them.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from quadgen.gym.plant import Plant
from quadgen.gym.task import TaskOptions
from quadgen.model.errors import QuadgenError
from quadgen.sims.montecarlo.design import Design
from quadgen.sims.montecarlo.sampling import draw_sample, make_plan
from quadgen.sims.study_configs import ABSOLUTE_SPREAD_RANGE, SPREAD_RANGE, KeyValues, LqrConfig, MonteCarloConfig

MONTE_CARLO_SPREAD = dict(next(f for f in dataclasses.fields(MonteCarloConfig) if f.name == "spread").default)
DEFAULT_SPREAD = {**MONTE_CARLO_SPREAD, "R": 0.1, "Ke": 0.1, "Kt": 0.1, "tau": 0.1}
DEFAULT_SPREAD_ABS = {"w_x": 1.0, "w_y": 1.0, "w_z": 0.5}  # [m/s]
KEY_BOUND = 2**63  # a reset's key is drawn from [0, 2**63)


def nominal_design(plant: Plant, control_period: float) -> Design:
    """The Monte Carlo's nominal design (:func:`quadgen.sims.montecarlo.design.nominal_design`:
    the lqr study's weights and limits, a discrete LQR at the control period) on the plant's
    own functions and trim, without deriving the model again."""
    from quadgen.codegen.linearize import linearize
    from quadgen.sims import lqr_hover

    lin = linearize(plant.functions, plant.trim, dt=control_period)
    Q, R = lqr_hover.weights(plant.model, LqrConfig(plant.params))
    K = lqr_hover.design(lin.Ad, lin.Bd, Q, R)
    return Design(plant.functions, plant.x_trim, plant.u_trim, K, plant.u_min, plant.u_max, plant.max_stable_dt)


def _spread(given: dict | None, default: dict, names, key: str, bounds, where: str) -> dict:
    if given is None:
        return {k: v for k, v in default.items() if k in names}
    for name, value in given.items():
        if name not in names:
            raise QuadgenError(f"{where}: {key}: {name!r} is not a parameter of this model; valid: {', '.join(names)}")
        try:
            bounds.check(value, f"{key}[{name!r}] = {value!r}")
        except Exception as exc:  # argparse.ArgumentTypeError, or a value that is not a number
            raise QuadgenError(f"{where}: {key}[{name!r}] = {value!r}: {exc}") from None
    return dict(given)


class Randomization:
    """The plan of the draws (module docstring) for a plant and the task's options."""

    def __init__(self, plant: Plant, options: TaskOptions, where: str):
        names = tuple(q.name for q in plant.model.parameters)
        spread = _spread(options.spread, DEFAULT_SPREAD, names, "spread", SPREAD_RANGE, where)
        absolute = _spread(options.spread_abs, DEFAULT_SPREAD_ABS, names, "spread_abs", ABSOLUTE_SPREAD_RANGE, where)
        absolute = {k: v for k, v in absolute.items() if not spread.get(k)}
        if not options.randomize:
            spread, absolute = {}, {}
        self.plant = plant
        self.design = nominal_design(plant, options.control_period)
        config = MonteCarloConfig(
            plant.params,
            spread=KeyValues(tuple(spread.items())),
            absolute_spread=KeyValues(tuple(absolute.items())),
            distribution=options.distribution,
            initial=KeyValues(
                (
                    ("tilt", options.initial_tilt_deg),
                    ("offset", options.initial_offset),
                    ("yaw", options.initial_yaw_deg),
                )
            ),
            duration=max(options.time_limit, 4 * options.control_period),
            control_period=options.control_period,
        )
        self.plan = make_plan(config, self.design)
        self.spread, self.absolute = spread, absolute

    @property
    def step(self) -> float:
        """[s] the RK4 step (the lqr study's, :func:`quadgen.sims.lqr_hover.integration_step`)."""
        return self.plan.step

    @property
    def n_sub(self) -> int:
        """RK4 steps per control period."""
        return self.plan.n_sub

    def draw(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """(parameters (np,) in ``model.parameters`` order, SI; initial state (nx,)) of the next
        episode, keyed by one integer drawn from ``rng``."""
        key = int(rng.integers(0, KEY_BOUND))
        values, x0, _redraws = draw_sample(self.plan, key, self.plant.model)
        return values, x0
