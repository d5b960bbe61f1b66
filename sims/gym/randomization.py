"""Domain randomisation: each reset draws a vehicle (its runtime parameters ``P_params``) and an
upset, as ``quadgen simulate montecarlo`` draws a sample.

The spread, the distribution, the upset and the integration step are a Monte Carlo
:class:`~quadgen.sims.montecarlo.sampling.Plan` (its ``make_plan``), and a draw is its formulas
(:func:`~quadgen.sims.montecarlo.sampling.parameter_values`,
:func:`~quadgen.sims.montecarlo.sampling.upset_of`): one number per model parameter, value =
nominal (1 + s U(-1, 1)) + s_abs U(-1, 1) (``uniform``; N(0, 1) in place of U for ``normal``);
roll and pitch uniform in +-tilt, yaw in +-yaw, x, y, z in +-offset about the hover trim.
A vehicle that is not physical (``P_params_check``: the rules of ``check_parameter_vector``,
which the Monte Carlo's ``physical`` applies) is redrawn.

Where the draws come from
    The Monte Carlo keys each sample's generator by (seed, sample); an environment draws from
    its own ``np_random`` instead, in this order at each reset: the parameters' np numbers, the
    upset's 6, the redraws of a vehicle that was not physical, then (waypoint) the goal's 3.
    An episode is so a function of the environment's seed and of the episodes before it,
    whatever the number of environments, their order or the threads; and the rows that reset
    together are computed as arrays (only the per-generator draws loop in Python), which keeps
    the autoreset of thousands of environments cheap.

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
from quadgen.sims.montecarlo.sampling import MAX_REDRAWS, make_plan, parameter_values, upset_of
from quadgen.sims.study_configs import ABSOLUTE_SPREAD_RANGE, SPREAD_RANGE, KeyValues, LqrConfig, MonteCarloConfig

MONTE_CARLO_SPREAD = dict(next(f for f in dataclasses.fields(MonteCarloConfig) if f.name == "spread").default)
DEFAULT_SPREAD = {**MONTE_CARLO_SPREAD, "R": 0.1, "Ke": 0.1, "Kt": 0.1, "tau": 0.1}
DEFAULT_SPREAD_ABS = {"w_x": 1.0, "w_y": 1.0, "w_z": 0.5}  # [m/s]


def nominal_design(plant: Plant, control_period: float) -> Design:
    """The Monte Carlo's nominal design (:func:`quadgen.sims.montecarlo.design.nominal_design`:
    the lqr study's weights and limits, a discrete LQR at the control period) on the plant's
    own functions and trim, without deriving the model again."""
    from quadgen.codegen.linearize import linearize
    from quadgen.sims import lqr_hover

    lin = linearize(plant.functions, plant.trim, dt=control_period)
    lqr_hover.require_lqr(lin, plant.trim, plant.params.source)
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
        both = sorted(set(options.spread or {}) & set(options.spread_abs or {}))
        if both:
            raise QuadgenError(
                f"{where}: {', '.join(both)}: in both spread and spread_abs; give each parameter one spread"
            )
        if options.spread_abs is not None:  # an absolute spread asked for replaces a default relative one
            spread = {k: v for k, v in spread.items() if k not in absolute}
        else:  # the defaults: the relative spread of a parameter wins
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

    def draw(self, rngs) -> tuple[np.ndarray, np.ndarray]:
        """(parameters (m, np) in ``model.parameters`` order, SI; initial states (m, nx)) of the
        next episode of each of the m generators ``rngs`` (module docstring).

        The loops over generators only draw (one call each, and one per redraw); the formulas,
        the physical check and the attitude run on the m rows at once.  U(-1, 1) is taken as
        2 d - 1 from d = ``random()``, the numbers ``uniform(-1, 1)`` gives (it computes
        -1 + 2 d), at less than half its cost per call.
        """
        plan, plant = self.plan, self.plant
        m, size = len(rngs), plan.nominal.size
        normal = plan.distribution == "normal"
        noise, r = np.empty((m, size)), np.empty((m, 6))
        if normal:
            for k, rng in enumerate(rngs):
                noise[k] = rng.standard_normal(size)
                r[k] = 2.0 * rng.random(6) - 1.0
        else:
            block = np.empty((m, size + 6))
            for k, rng in enumerate(rngs):
                block[k] = rng.random(size + 6)
            block = 2.0 * block - 1.0
            noise[:], r[:] = block[:, :size], block[:, size:]
        values = parameter_values(plan, noise)
        redraw = np.flatnonzero(~plant.physical_rows(values))
        for _ in range(MAX_REDRAWS):
            if redraw.size == 0:
                break
            again = np.array(
                [rngs[k].standard_normal(size) if normal else 2.0 * rngs[k].random(size) - 1.0 for k in redraw]
            )
            values[redraw] = parameter_values(plan, again)
            redraw = redraw[~plant.physical_rows(values[redraw])]
        if redraw.size:
            raise QuadgenError(
                f"spread: no physical vehicle in {MAX_REDRAWS} draws (a parameter <= 0 or inertias "
                "breaking the triangle inequality); narrow the spread"
            )
        angles, offsets = upset_of(plan, r)
        x0 = plant.with_attitudes(np.tile(plan.x_ref, (m, 1)), plan.euler_ref + angles)
        x0[:, list(plan.positions)] += offsets
        return values, x0
