"""Linearisation at the trim point: A, B by algorithmic differentiation, ZOH discretisation,
eigenvalues, controllability and the largest stable RK4 step."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.io
import scipy.linalg

from quadgen.codegen.functions import ModelFunctions
from quadgen.codegen.trim import TrimResult
from quadgen.model.errors import QuadgenError


@dataclass(frozen=True)
class LinearModel:
    """xdot ~ A dx + B du at (x, u); with dt also x[k+1] ~ Ad x[k] + Bd u[k] (zero-order hold)."""

    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    x: np.ndarray
    u: np.ndarray
    A: np.ndarray
    B: np.ndarray
    eigenvalues: np.ndarray
    controllability_rank: int
    max_stable_dt: float  # [s]; inf when no mode limits RK4
    dt: float | None = None
    Ad: np.ndarray | None = None
    Bd: np.ndarray | None = None

    def as_dict(self) -> dict:
        out = {
            "state_names": list(self.state_names), "input_names": list(self.input_names),
            "x": self.x.tolist(), "u": self.u.tolist(), "A": self.A.tolist(), "B": self.B.tolist(),
            "eigenvalues": [[float(e.real), float(e.imag)] for e in self.eigenvalues],
            "controllability_rank": self.controllability_rank,
            "max_stable_dt": None if not np.isfinite(self.max_stable_dt) else self.max_stable_dt,
        }
        if self.dt is not None:
            out.update(dt=self.dt, Ad=self.Ad.tolist(), Bd=self.Bd.tolist())
        return out

    def save(self, path: Path) -> None:
        """Write ``.npz`` or MATLAB ``.mat`` (by suffix) with A, B, x, u, names, and Ad, Bd."""
        path = Path(path)
        data = {"A": self.A, "B": self.B, "x": self.x, "u": self.u, "eigenvalues": self.eigenvalues,
                "state_names": np.array(self.state_names, dtype=object),
                "input_names": np.array(self.input_names, dtype=object)}
        if self.dt is not None:
            data.update(dt=self.dt, Ad=self.Ad, Bd=self.Bd)
        if path.suffix == ".npz":
            data["state_names"] = np.array(self.state_names)
            data["input_names"] = np.array(self.input_names)
            np.savez(path, **data)
        elif path.suffix == ".mat":
            scipy.io.savemat(path, data)
        else:
            raise QuadgenError(f"--save {path}: unknown suffix '{path.suffix}'; use .npz or .mat")


def zoh_discretize(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation: expm([[A, B], [0, 0]] dt) = [[Ad, Bd], [0, I]]."""
    n, m = B.shape
    block = np.zeros((n + m, n + m))
    block[:n, :n] = A
    block[:n, n:] = B
    e = scipy.linalg.expm(block * dt)
    return e[:n, :n], e[:n, n:]


def controllable_dimension(A: np.ndarray, B: np.ndarray) -> int:
    """Dimension of the controllable subspace (= rank of [B, AB, ..., A^(n-1) B]).

    Computed by orthogonal Krylov iteration (the staircase idea), which stays well conditioned
    where the powers A^k B of a stiff A (motor modes ~1e4 1/s) would not.  Rank decisions use
    the tolerance n * eps * max(|A|, |B|) on the singular values, after normalising columns.
    """
    n = A.shape[0]
    tol = n * np.finfo(float).eps
    basis = scipy.linalg.orth(B / max(np.linalg.norm(B), 1e-300), rcond=tol)
    scale = max(np.linalg.norm(A, 2), 1e-300)
    while basis.shape[1] < n:
        candidate = np.hstack([basis, (A / scale) @ basis])
        grown = scipy.linalg.orth(candidate, rcond=tol)
        if grown.shape[1] == basis.shape[1]:
            break
        basis = grown
    return int(basis.shape[1])


def rk4_amplification(z: complex) -> complex:
    """RK4's stability function R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24."""
    return 1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24


def rk4_max_stable_dt(eigenvalues: np.ndarray, zero_tol: float) -> float:
    """Largest dt with |R(dt lambda)| <= 1 for every stable or oscillatory mode [s].

    Modes with Re(lambda) > 0 are unstable in the model itself and impose no step limit; modes
    with |lambda| <= zero_tol are integrators (R = 1).  For each other mode the boundary along
    the ray dt * lambda is found by bisection on |R| - 1 (real negative axis: dt = 2.785/|lambda|).
    """
    limit = np.inf
    for lam in eigenvalues:
        if abs(lam) <= zero_tol or lam.real > zero_tol:
            continue
        direction = lam / abs(lam)
        # RK4's region reaches |z| <= 2.83 on the imaginary axis and 2.79 on the real axis.
        lo, hi = 0.0, 3.0
        while abs(rk4_amplification(hi * direction)) <= 1.0:
            hi *= 2.0
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            if abs(rk4_amplification(mid * direction)) <= 1.0:
                lo = mid
            else:
                hi = mid
            if hi - lo <= 1e-15 * hi:
                break
        limit = min(limit, lo / abs(lam))
    return float(limit)


def linearize(functions: ModelFunctions, trim: TrimResult, dt: float | None = None) -> LinearModel:
    """Linearise at the trim point; with ``dt`` [s] also discretise (ZOH)."""
    A, B = (np.array(m) for m in functions.jacobian(trim.x, trim.u))
    eigenvalues = np.linalg.eigvals(A)
    # Repeated zero eigenvalues of chains of integrators scatter by ~sqrt(eps)|A| in rounding.
    zero_tol = np.sqrt(np.finfo(float).eps) * max(np.linalg.norm(A, 2), 1.0)
    eigenvalues = np.where(np.abs(eigenvalues) <= zero_tol, 0.0, eigenvalues)
    order = np.lexsort((eigenvalues.imag, eigenvalues.real))
    eigenvalues = eigenvalues[order]
    Ad = Bd = None
    if dt is not None:
        if not (np.isfinite(dt) and dt > 0):
            raise QuadgenError(f"--dt {dt!r}: must be a finite number > 0 [s]")
        Ad, Bd = zoh_discretize(A, B, dt)
    return LinearModel(trim.state_names, trim.input_names, trim.x, trim.u, A, B, eigenvalues,
                       controllable_dimension(A, B), rk4_max_stable_dt(eigenvalues, zero_tol), dt, Ad, Bd)
