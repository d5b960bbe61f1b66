"""The sampling plan of the Monte Carlo study and the draws of each sample.

Sampling (reproducible whatever the threads, workers or chunks)
    Sample ``i`` draws its parameters from ``default_rng([seed, i, 0])`` and its upset from
    ``default_rng([seed, i, 1])``: nothing depends on the other samples, and a run with another
    spread faces the same upsets.  One number is drawn per model parameter, in
    ``model.parameters`` order, and scaled by that parameter's spread (0 if not listed), so
    adding a key does not change the draws of the others.  ``uniform``: value = nominal
    (1 + s U(-1, 1)), s the half-width; ``normal``: value = nominal (1 + s N(0, 1)), s one sigma.
    A vehicle that is not physical (the checks of a parameter file: a mass, inertia, length or
    motor constant <= 0, principal inertias breaking the triangle inequality Ix + Iy >= Iz, ...)
    is **redrawn** from the same generator, so the result
    stays a function of (seed, i); the distribution is the one conditioned on a physical
    vehicle, and the number of redraws is reported.  With ``--from-identification`` the
    estimates of an identification (:class:`Identified`) are drawn jointly normal from its mean
    and covariance, from ``default_rng([seed, i, 2])``, in place of their spread; an Iz tied by
    an inertia ratio follows the drawn Ix and Iy.  The upset: roll and pitch each uniform in
    [-tilt, tilt], yaw in [-yaw, yaw], x, y, z offsets each uniform in [-offset, offset].

The :class:`Plan` is everything a chunk needs (a few kilobytes, picklable): the parameters,
the spread, the design, the integration step and the criterion's constants.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from quadgen.model.errors import QuadgenError
from quadgen.model.parameters import Parameters
from quadgen.model.signals import SignalKind
from quadgen.sims.montecarlo.design import Design, euler_angles
from quadgen.sims.study_configs import LqrConfig, MonteCarloConfig

MAX_REDRAWS = 1000  # per sample; beyond it the spread is refused as unphysical


# --- the plan: everything a chunk needs, picklable ---------------------------------------------
@dataclass(frozen=True)
class Plan:
    recipe: Parameters  # the flight parameters (picklable), from which a worker builds the model
    digest: str
    parameter_names: tuple[str, ...]
    nominal: np.ndarray  # (np,) SI
    spread: np.ndarray  # (np,) relative
    absolute: np.ndarray  # (np,) absolute, in each parameter's SI unit (0 where it is spread relatively)
    distribution: str
    seed: int
    upset: tuple[float, float, float]  # tilt [rad], offset [m], yaw [rad]
    positions: tuple[int, int, int]  # state indices of x, y, z
    euler_ref: np.ndarray  # (3,) ZYX angles phi, theta, psi of x_ref [rad]
    K: np.ndarray
    x_ref: np.ndarray
    u_ref: np.ndarray
    u_min: np.ndarray
    u_max: np.ndarray
    step: float  # [s] RK4 step
    n_sub: int
    steps: int  # control periods
    control_period: float
    band: tuple[float, float]  # [m], [rad]
    hold_steps: int
    envelope_index: np.ndarray  # control instants of the envelope
    altitude_edges: np.ndarray  # [m] of z - z*
    tilt_edges: np.ndarray  # [deg]
    worst: int
    threads: int
    identified: Identified | None = None


@dataclass(frozen=True)
class Identified:
    """The estimates of ``quadgen identify`` (its identification.json) that are parameters of
    this model: their indices in p, their mean and the Cholesky factor of their covariance (SI),
    and an inertia ratio that ties Iz to them (Iz = ratio (Ix + Iy) / 2) where it did."""

    source: str
    indices: tuple[int, ...]
    mean: np.ndarray
    factor: np.ndarray
    tied_iz: tuple[int, int, int, float] | None  # (Iz, Ix, Iy) indices in p and the ratio

    @classmethod
    def read(cls, path: str, names: tuple[str, ...]) -> Identified:
        import json

        try:
            data = json.loads(open(path, encoding="utf-8").read())
            cov = data["covariance"]
            estimates = data["estimates"]
            fitted, matrix = list(cov["names"]), np.array(cov["matrix"], dtype=float)
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise QuadgenError(
                f"--from-identification {path}: not an identification.json of quadgen identify ({exc})"
            ) from None
        used = [n for n in fitted if n in names]
        if not used:
            raise QuadgenError(
                f"--from-identification {path}: none of its estimates ({', '.join(fitted)}) is a parameter of this model"
            )
        pick = [fitted.index(n) for n in used]
        sub = matrix[np.ix_(pick, pick)]
        try:
            factor = np.linalg.cholesky(0.5 * (sub + sub.T))
        except np.linalg.LinAlgError:
            raise QuadgenError(f"--from-identification {path}: its covariance is not positive definite") from None
        tied = None
        ratio = (data.get("settings") or {}).get("inertia_ratio")
        if ratio and estimates.get("Iz", {}).get("derived") and {"Iz", "Ix", "Iy"} <= set(names):
            tied = (names.index("Iz"), names.index("Ix"), names.index("Iy"), float(ratio))
        mean = np.array([float(estimates[n]["value"]) for n in used])
        return cls(path, tuple(names.index(n) for n in used), mean, factor, tied)

    def draw(self, values: np.ndarray, rng) -> np.ndarray:
        out = values.copy()
        out[list(self.indices)] = self.mean + self.factor @ rng.standard_normal(len(self.indices))
        if self.tied_iz is not None:
            iz, ix, iy, ratio = self.tied_iz
            out[iz] = ratio * (out[ix] + out[iy]) / 2
        return out


def make_plan(config: MonteCarloConfig, design: Design) -> Plan:
    from quadgen.sims import lqr_hover

    model = design.functions.model
    names = tuple(q.name for q in model.parameters)
    spread, absolute = dict(config.spread), dict(config.absolute_spread)
    for flag, given in (("--spread", spread), ("--spread-abs", absolute)):
        unknown = [k for k in given if k not in names]
        if unknown:
            raise QuadgenError(f"{flag}: {unknown[0]!r} is not a parameter of this model; valid: {', '.join(names)}")
    both = [k for k in absolute if spread.get(k)]
    if both:
        raise QuadgenError(f"--spread-abs: {both[0]!r} is spread relatively too (--spread); spread it one way")
    identified = Identified.read(config.from_identification, names) if config.from_identification else None
    if identified is not None:  # the identified parameters are drawn from the identification only
        for index in (*identified.indices, *(identified.tied_iz[:1] if identified.tied_iz else ())):
            spread.pop(names[index], None)
            if absolute.get(names[index]):
                raise QuadgenError(
                    f"--spread-abs: {names[index]!r} is drawn from --from-identification too; spread it one way"
                )
    step, n_sub = lqr_hover.integration_step(  # refuses a step beyond the stable RK4 step or the period
        LqrConfig(config.params, dt=config.dt, control_period=config.control_period), design.max_stable_dt, "--mc-dt"
    )
    steps = int(round(config.duration / config.control_period))
    if steps < 4:
        raise QuadgenError(
            f"--mc-duration {config.duration:g} s: at least 4 control periods of {config.control_period:g} s are needed"
        )
    hold = min(config.hold, config.duration / 4)
    initial = dict(config.initial)
    tilt, offset, yaw = initial.get("tilt", 0.0), initial.get("offset", 0.0), initial.get("yaw", 0.0)
    if tilt >= 90 or yaw > 180:
        raise QuadgenError(
            f"--initial: tilt must be below 90 deg and yaw at most 180 deg (got tilt={tilt:g}, yaw={yaw:g})"
        )
    span_z = 2 * max(offset, 0.05)
    span_tilt = max(3 * tilt, 5.0)
    return Plan(
        recipe=model.params,
        digest=model.params.fingerprint,
        parameter_names=names,
        nominal=np.array([q.value for q in model.parameters]),
        spread=np.array([spread.get(n, 0.0) for n in names]),
        absolute=np.array([absolute.get(n, 0.0) for n in names]),
        distribution=config.distribution,
        seed=config.seed,
        upset=(math.radians(tilt), offset, math.radians(yaw)),
        positions=tuple(model.state_index_of(SignalKind.POSITION, axis=a) for a in "xyz"),
        euler_ref=euler_angles(design.functions, design.x_ref),
        K=design.K,
        x_ref=design.x_ref,
        u_ref=design.u_ref,
        u_min=design.u_min,
        u_max=design.u_max,
        step=step,
        n_sub=n_sub,
        steps=steps,
        control_period=config.control_period,
        band=(config.settle_position, math.radians(config.settle_angle_deg)),
        hold_steps=int(round(hold / config.control_period)),
        envelope_index=np.unique(np.linspace(0, steps, min(config.envelope_points, steps + 1)).round().astype(int)),
        altitude_edges=np.linspace(-span_z, span_z, config.envelope_bins + 1),
        tilt_edges=np.linspace(0.0, span_tilt, config.envelope_bins + 1),
        worst=config.worst,
        threads=config.threads,
        identified=identified,
    )


def physical(model, values) -> bool:
    """Whether ``values`` (in ``model.parameters`` order) pass the physical checks of a parameter
    file (:func:`quadgen.codegen.functions.check_parameter_vector`: masses, inertias, lengths and
    the motor's constants > 0, the principal inertias' triangle inequality; aerodynamic
    coefficients >= 0, the wind of either sign)."""
    from quadgen.codegen.functions import check_parameter_vector

    try:
        check_parameter_vector(model, values)
    except QuadgenError:
        return False
    return True


def draw_sample(plan: Plan, index: int, model) -> tuple[np.ndarray, np.ndarray, int]:
    """(parameters (np,), initial state (nx,), redraws) of sample ``index``; see the module doc.
    ``model`` is the plan's QuadrotorModel (it sets the attitude in its own form)."""
    rng = np.random.default_rng([plan.seed, index, 0])
    identified_rng = np.random.default_rng([plan.seed, index, 2])
    for redraws in range(MAX_REDRAWS):  # noqa: B007 - the count is returned with the sample
        noise = (
            rng.uniform(-1.0, 1.0, plan.nominal.size)
            if plan.distribution == "uniform"
            else rng.standard_normal(plan.nominal.size)
        )
        values = parameter_values(plan, noise)
        if plan.identified is not None:
            values = plan.identified.draw(values, identified_rng)
        if physical(model, values):
            break
    else:
        raise QuadgenError(
            f"--spread: sample {index} found no physical vehicle in {MAX_REDRAWS} draws "
            "(a parameter <= 0 or inertias breaking the triangle inequality); narrow the spread"
        )
    angles, offsets = upset_of(plan, np.random.default_rng([plan.seed, index, 1]).uniform(-1.0, 1.0, 6))
    return values, _initial_state(plan, model, angles, offsets), redraws


def parameter_values(plan: Plan, noise: np.ndarray) -> np.ndarray:
    """nominal (1 + spread noise) + absolute noise, per parameter: the values of a draw from its
    noise (..., np), U(-1, 1) or N(0, 1) per the plan's distribution (the module docstring)."""
    return plan.nominal * (1.0 + plan.spread * noise) + plan.absolute * noise


def upset_of(plan: Plan, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(ZYX angle offsets (..., 3) [rad], position offsets (..., 3) [m]) of the upset from six
    U(-1, 1) numbers r (..., 6): roll and pitch r tilt, yaw r yaw, x, y, z r offset."""
    tilt, offset, yaw = plan.upset
    r = np.asarray(r, float)
    return r[..., :3] * np.array([tilt, tilt, yaw]), offset * r[..., 3:6]


def _initial_state(plan: Plan, model, angles, offsets) -> np.ndarray:
    """x_ref with the ZYX angles of x_ref plus ``angles`` [rad] and the positions plus ``offsets`` [m]."""
    x0 = model.with_attitude(plan.x_ref, *(plan.euler_ref + np.asarray(angles, float)))
    x0[list(plan.positions)] += offsets
    return x0
