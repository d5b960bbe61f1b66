"""Closed-form vertical kinematics under piecewise-constant acceleration (paper eqs. 20-23).

Used as the independent reference for the paper's vertical studies: with level attitude the
model reduces to z_ddot = T(t)/m - g, piecewise constant when T is.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np

from quadgen.model.errors import QuadgenError


@dataclass(frozen=True)
class ThrustPulse:
    """Total thrust ``thrust`` [N] applied on [t_start, t_end) [s]; zero elsewhere.

    Raises QuadgenError for times or a thrust that are not finite, a start before 0, an end not
    after the start, or a negative thrust (rotors do not reverse).
    """

    t_start: float
    t_end: float
    thrust: float

    def __post_init__(self):
        values = (self.t_start, self.t_end, self.thrust)
        if not all(isinstance(v, numbers.Real) and math.isfinite(v) for v in values):
            raise QuadgenError(f"thrust pulse {values}: times and thrust must be finite numbers")
        if self.t_start < 0 or self.t_end <= self.t_start:
            raise QuadgenError(f"thrust pulse on [{self.t_start:g}, {self.t_end:g}) s: needs 0 <= t_start < t_end")
        if self.thrust < 0:
            raise QuadgenError(f"thrust pulse of {self.thrust:g} N: a thrust is >= 0 (rotors do not reverse)")


@dataclass(frozen=True)
class VerticalMotion:
    """Closed-form vertical motion from rest at z0 under thrust pulses."""

    pulses: tuple[ThrustPulse, ...]
    m: float  # [kg]
    g: float  # [m/s^2]
    z0: float = 0.0  # [m]
    v0: float = 0.0  # [m/s]

    def breakpoints(self, t_end: float) -> np.ndarray:
        """Times [s] where the thrust switches, with 0 and t_end, sorted."""
        ts = {0.0, float(t_end)}
        for p in self.pulses:
            ts.update(t for t in (p.t_start, p.t_end) if 0.0 <= t <= t_end)
        return np.array(sorted(ts))

    def thrust(self, t: float) -> float:
        """Total thrust [N] at time t (pulses add)."""
        return sum(p.thrust for p in self.pulses if p.t_start <= t < p.t_end)

    def acceleration(self, t: float) -> float:
        """z_ddot [m/s^2] = T/m - g (eq. 11 at level attitude)."""
        return self.thrust(t) / self.m - self.g

    def _segments(self, t_end: float):
        """Yield (t0, t1, a, z0, v0) per constant-acceleration segment (eqs. 20, 23)."""
        z, v = self.z0, self.v0
        bps = self.breakpoints(t_end)
        for t0, t1 in zip(bps[:-1], bps[1:]):
            a = self.acceleration(t0)
            yield t0, t1, a, z, v
            dt = t1 - t0
            z, v = z + v * dt + 0.5 * a * dt**2, v + a * dt

    def state(self, t, t_end: float | None = None):
        """(z [m], z_dot [m/s], z_ddot [m/s^2]) at the times t (array-like)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        horizon = float(t.max()) if t_end is None else t_end
        z = np.empty_like(t)
        v = np.empty_like(t)
        a = np.empty_like(t)
        for t0, t1, acc, z0, v0 in self._segments(horizon):
            sel = (t >= t0) & ((t < t1) | (t1 == horizon))
            tau = t[sel] - t0
            z[sel] = z0 + v0 * tau + 0.5 * acc * tau**2  # eq. (23)
            v[sel] = v0 + acc * tau  # eq. (20)
            a[sel] = acc
        return z, v, a

    def apex(self, t_end: float) -> tuple[float, float]:
        """(t_apex [s], z_apex [m]): the highest point on [0, t_end] (eq. 22 at v_f = 0)."""
        best_t, best_z = 0.0, self.z0
        for t0, t1, acc, z0, v0 in self._segments(t_end):
            candidates = [(t1, z0 + v0 * (t1 - t0) + 0.5 * acc * (t1 - t0) ** 2)]
            if acc < 0 < v0 and t0 + (-v0 / acc) <= t1:
                candidates.append((t0 - v0 / acc, z0 - v0**2 / (2 * acc)))
            for tc, zc in candidates:
                if zc > best_z:
                    best_t, best_z = tc, zc
        return best_t, best_z
