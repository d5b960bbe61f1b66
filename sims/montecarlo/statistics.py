"""The statistics of the Monte Carlo study: the recovery criterion, the per-chunk measures,
their reduction and the result.

Recovery criterion (stated once, used everywhere)
    A run is *in the band* at a control instant when every position error is below
    ``settle_position`` (5 cm) and roll, pitch and yaw error below ``settle_angle_deg`` (1 deg)
    (the ZYX angles, read off q in the quaternion form, so the criterion is the same in every form).
    Its settling time is the first instant after which it stays in the band to the end; it
    *recovers* when the state stays finite and the settling time is at most
    duration - hold (hold = min(1 s, duration / 4)), i.e. it has held the band for the last
    ``hold`` seconds at least.  Settling-time percentiles are over the recovered runs.

Reduction (no trajectory is gathered whole)
    Each chunk returns per-sample scalars (parameters, upset, settling time, a badness score),
    the ``worst`` trajectories of the chunk, and per-time-step histograms of the altitude
    error and the tilt on fixed bin edges.  Histograms add up exactly (integer counts), so the
    1 %, 50 % and 99 % envelopes are chunking-independent; their resolution is one bin
    (``envelope_bins`` across the range, e.g. 1 cm and 0.11 deg by default), values outside the
    range fall into under/overflow bins (a quantile there is drawn at the range's edge) and
    non-finite states are left out of the envelope and counted.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from quadgen.sims.montecarlo.design import euler_angles
from quadgen.sims.montecarlo.sampling import Plan
from quadgen.sims.study_configs import MonteCarloConfig


# --- one chunk: its measures and statistics ----------------------------------------------------
@dataclass(frozen=True)
class ChunkResult:
    index: np.ndarray  # (n,) sample indices
    values: np.ndarray  # (n, np) parameters
    initial: np.ndarray  # (n, 6): roll, pitch, yaw [deg], x, y, z offsets [m]
    redraws: np.ndarray  # (n,)
    recovered: np.ndarray  # (n,) bool
    settling: np.ndarray  # (n,) [s], nan if not recovered
    score: np.ndarray  # (n,) badness, inf if diverged
    diverged_at: np.ndarray  # (n,) [s], nan if finite throughout
    final_error: np.ndarray  # (n,) [m] largest position error at the end, inf if diverged
    altitude_hist: np.ndarray  # (points, bins + 2) counts, under/overflow at the ends
    tilt_hist: np.ndarray
    worst: tuple  # ((score, index, altitude (points,), tilt (points,)), ...)


def measures(plan: Plan, states: np.ndarray, functions):
    """Position errors [m], angle errors [rad], altitude error [m] and tilt [deg] per instant."""
    positions = list(plan.positions)
    pos = states[:, :, positions] - plan.x_ref[positions]
    with np.errstate(invalid="ignore"):
        euler = euler_angles(functions, states)
    ang = euler - plan.euler_ref
    phi, theta = euler[:, :, 0], euler[:, :, 1]
    with np.errstate(invalid="ignore", over="ignore"):
        tilt = np.degrees(np.arccos(np.clip(np.cos(phi) * np.cos(theta), -1.0, 1.0)))
    return pos, ang, pos[:, :, 2], tilt


def settle(plan: Plan, pos: np.ndarray, ang: np.ndarray, first: np.ndarray):
    """(recovered, settling time [s] or nan, score) per run; the criterion of the module doc.

    The score is the largest max(|position error| / band, |angle error| / band) over the last
    ``hold`` seconds: below 1 for a recovered run, inf for a diverged one.
    """
    with np.errstate(invalid="ignore"):
        ratio = np.maximum(np.max(np.abs(pos), axis=2) / plan.band[0], np.max(np.abs(ang), axis=2) / plan.band[1])
    ratio[~np.isfinite(ratio)] = np.inf
    outside = ratio >= 1.0
    # first instant from which the run stays in the band: one after its last instant outside
    settled_at = np.where(outside.any(axis=1), plan.steps + 1 - np.argmax(outside[:, ::-1], axis=1), 0)
    recovered = (first < 0) & (settled_at <= plan.steps - plan.hold_steps)
    settling = np.where(recovered, settled_at * plan.control_period, np.nan)
    return recovered, settling, np.max(ratio[:, plan.steps - plan.hold_steps :], axis=1)


def _histogram(values: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """(points, bins + 2) counts of ``values`` (n, points); non-finite values are not counted."""
    bins = np.searchsorted(edges, values, side="right")  # 0: underflow, len(edges): overflow
    out = np.zeros((values.shape[1], edges.size + 1), dtype=np.int64)
    for j in range(values.shape[1]):
        ok = np.isfinite(values[:, j])
        out[j] = np.bincount(bins[ok, j], minlength=edges.size + 1)
    return out


# --- the result -------------------------------------------------------------------------------
@dataclass(frozen=True)
class WorstCase:
    index: int
    score: float  # max over the last hold of max(|position error| / band, |angle error| / band); inf: diverged
    parameters: dict
    initial: dict
    recovered: bool
    settling: float | None
    diverged_at: float | None
    altitude: np.ndarray  # at the envelope instants [m]
    tilt: np.ndarray  # [deg]


@dataclass(frozen=True)
class MonteCarloResult:
    config: MonteCarloConfig
    plan: Plan
    executor: str  # "local" or "dask <address>"
    workers: int
    chunks: int
    seconds: float  # wall time of the rollouts (the cluster's start excluded)
    index: np.ndarray
    values: np.ndarray
    initial: np.ndarray
    redraws: np.ndarray
    recovered: np.ndarray
    settling: np.ndarray
    score: np.ndarray
    diverged_at: np.ndarray
    final_error: np.ndarray
    altitude_hist: np.ndarray
    tilt_hist: np.ndarray
    worst: tuple[WorstCase, ...]
    nominal_altitude: np.ndarray  # the nominal vehicle from the largest upset
    nominal_tilt: np.ndarray
    nominal_settling: float | None
    extras: dict = field(default_factory=dict)

    @property
    def times(self) -> np.ndarray:
        return self.plan.envelope_index * self.plan.control_period

    @property
    def recovery(self) -> float:
        return float(np.mean(self.recovered))

    def settling_percentiles(self) -> dict[str, float | None]:
        s = self.settling[self.recovered]
        return {f"p{q}": (float(np.percentile(s, q)) if s.size else None) for q in (50, 90, 99)}

    def envelope(self, which: str, q: float) -> np.ndarray:
        """Per-instant q-quantile (0..1) of ``altitude`` [m] or ``tilt`` [deg], to one bin."""
        hist, edges = (
            (self.altitude_hist, self.plan.altitude_edges)
            if which == "altitude"
            else (self.tilt_hist, self.plan.tilt_edges)
        )
        cum = np.cumsum(hist, axis=1)
        total = cum[:, -1]
        k = np.array([np.searchsorted(c, q * t, side="left") if t else -1 for c, t in zip(cum, total)])
        centers = np.concatenate([[edges[0]], 0.5 * (edges[1:] + edges[:-1]), [edges[-1]]])
        return np.where(k >= 0, centers[np.clip(k, 0, centers.size - 1)], np.nan)

    def by_decile(self) -> dict[str, dict]:
        """Recovery rate per decile of every spread parameter (its deviation from nominal: relative,
        or in its own unit where it is spread absolutely)."""
        out = {}
        for j, name in enumerate(self.plan.parameter_names):
            if self.plan.spread[j] == 0 and self.plan.absolute[j] == 0:
                continue
            deviation = self.values[:, j] - self.plan.nominal[j]
            rel = deviation if self.plan.absolute[j] else deviation / self.plan.nominal[j]
            edges = np.quantile(rel, np.linspace(0, 1, 11))
            which = np.clip(np.searchsorted(edges, rel, side="right") - 1, 0, 9)
            rates = [float(np.mean(self.recovered[which == d])) if np.any(which == d) else None for d in range(10)]
            known = [r for r in rates if r is not None]
            out[name] = {
                "edges": edges.tolist(),
                "recovery": rates,
                "influence": (max(known) - min(known)) if known else 0.0,
            }
        return out

    def most_influential(self, n: int = 2) -> list[str]:
        table = self.by_decile()
        return sorted(table, key=lambda k: (-table[k]["influence"], self.plan.parameter_names.index(k)))[:n]

    def as_dict(self) -> dict:
        plan = self.plan
        return {
            "samples": int(self.index.size),
            "seed": plan.seed,
            "distribution": plan.distribution,
            "spread": dict(zip(plan.parameter_names, plan.spread.tolist())),
            "absolute_spread": {k: v for k, v in zip(plan.parameter_names, plan.absolute.tolist()) if v},
            "from_identification": None
            if plan.identified is None
            else {
                "file": plan.identified.source,
                "parameters": [plan.parameter_names[i] for i in plan.identified.indices],
                "mean": plan.identified.mean.tolist(),
            },
            "initial": dict(self.config.initial),
            "criterion": {
                "position_m": plan.band[0],
                "angle_deg": math.degrees(plan.band[1]),
                "hold_s": plan.hold_steps * plan.control_period,
                "duration_s": plan.steps * plan.control_period,
            },
            "control_period": plan.control_period,
            "rk4_step": plan.step,
            "recovered": int(np.sum(self.recovered)),
            "recovery": self.recovery,
            "diverged": int(np.sum(np.isfinite(self.diverged_at))),
            "redraws": int(np.sum(self.redraws)),
            "settling_s": self.settling_percentiles(),
            "final_position_error_m": {
                f"p{q}": _finite(np.percentile(self.final_error, q, method="lower")) for q in (50, 90, 99)
            },
            "nominal_settling_s": self.nominal_settling,
            "worst": [
                {
                    "index": w.index,
                    "score": (w.score if math.isfinite(w.score) else None),
                    "recovered": w.recovered,
                    "settling_s": w.settling,
                    "diverged_at": w.diverged_at,
                    "parameters": w.parameters,
                    "initial": w.initial,
                }
                for w in self.worst
            ],
            "by_decile": self.by_decile(),
            "most_influential": self.most_influential(),
            "executor": self.executor,
            "workers": self.workers,
            "chunks": self.chunks,
            "samples_per_second": self.index.size / self.seconds if self.seconds > 0 else None,
        }


def _finite(value) -> float | None:
    return float(value) if math.isfinite(value) else None


class Reducer:
    """Adds chunk results in any order; the outcome is sorted by sample index."""

    def __init__(self):
        self.parts: list[ChunkResult] = []
        self.altitude_hist = None
        self.tilt_hist = None
        self.worst: list = []

    def add(self, part: ChunkResult, keep: int) -> None:
        hist_a, hist_t = part.altitude_hist, part.tilt_hist
        self.altitude_hist = hist_a if self.altitude_hist is None else self.altitude_hist + hist_a
        self.tilt_hist = hist_t if self.tilt_hist is None else self.tilt_hist + hist_t
        self.worst = sorted([*self.worst, *part.worst], key=lambda w: (-w[0], w[1]))[:keep]
        self.parts.append(dataclass_without(part))

    def merged(self) -> dict:
        order = np.argsort(np.concatenate([p.index for p in self.parts]), kind="stable")
        cat = lambda name: np.concatenate([getattr(p, name) for p in self.parts])[order]  # noqa: E731
        return {
            name: cat(name)
            for name in (
                "index",
                "values",
                "initial",
                "redraws",
                "recovered",
                "settling",
                "score",
                "diverged_at",
                "final_error",
            )
        }


def dataclass_without(part: ChunkResult) -> ChunkResult:
    """The part without its histograms and trajectories (already merged)."""
    import dataclasses

    return dataclasses.replace(part, altitude_hist=None, tilt_hist=None, worst=())
