"""Linearisation at the trim point: A, B by algorithmic differentiation, ZOH discretisation,
eigenvalues, controllability and the largest stable RK4 step.

In the quaternion form the linearisation is on the tangent space (docs/conventions.md "Linearisation
on the tangent space"): q = q_bar Exp(delta), delta [rad] in body axes, and the error state replaces the
four quaternion entries by delta_x, delta_y, delta_z (:func:`error_states`): 12 rigid-body
entries (translation, delta, omega), then the mode's states.  With q_bar fixed, q_dot =
1/2 q (0, omega) gives omega = J_r(delta) delta_dot, so delta_dot = J_r(delta)^-1 omega.
A and B are the derivatives of e_dot at e = 0, and only first-order terms in delta enter them:
Exp(delta) = (1, delta/2) + O(|delta|^2), and delta_dot = 2 vec(q_bar* q_dot) + O(|delta|^2 |omega|)
(both sides are omega + delta x omega / 2 to first order).  These two first-order forms are
used, so CasADi differentiates polynomials (no |delta| at 0) and the result is exact.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np
import scipy.io
import scipy.linalg

from quadgen.codegen.functions import ModelFunctions, quaternion_product_ca
from quadgen.codegen.output_paths import write_atomically
from quadgen.codegen.trim import TrimResult
from quadgen.model.errors import QuadgenError, QuadgenWarning
from quadgen.model.extras import require
from quadgen.model.signals import SignalKind


@dataclass(frozen=True)
class LinearModel:
    """xdot ~ A dx + B du at (x, u); with dt also x[k+1] ~ Ad x[k] + Bd u[k] (zero-order hold).

    dx = x - x*, du = u - u* are deviations from the operating point.  Shapes: x (nx,),
    u (nu,), A and Ad (nx, nx), B and Bd (nx, nu).  ``state_units`` and ``input_units`` give the
    SI unit of each state and input (``m``, ``rad/s``, ``V``, ...), in the order of the names.
    """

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
    state_units: tuple[str, ...] = ()
    input_units: tuple[str, ...] = ()
    x_names: tuple[str, ...] = ()  # names of the entries of x where they differ from state_names (quaternion form)

    def as_dict(self) -> dict:
        out = {
            "state_names": list(self.state_names),
            "input_names": list(self.input_names),
            "x": self.x.tolist(),
            "u": self.u.tolist(),
            "A": self.A.tolist(),
            "B": self.B.tolist(),
            "eigenvalues": [[float(e.real), float(e.imag)] for e in self.eigenvalues],
            "controllability_rank": self.controllability_rank,
            "max_stable_dt": None if not np.isfinite(self.max_stable_dt) else self.max_stable_dt,
            "state_units": list(self.state_units),
            "input_units": list(self.input_units),
        }
        if self.dt is not None:
            out.update(dt=self.dt, Ad=self.Ad.tolist(), Bd=self.Bd.tolist())
        if self.x_names:
            out["x_names"] = list(self.x_names)
        return out

    def save(self, path: Path) -> None:
        """Write ``.npz`` or MATLAB ``.mat`` (by suffix): A, B, x, u, eigenvalues, the names and
        units of the states and inputs, and with dt also dt, Ad, Bd.

        In ``.mat`` the names and units are cell arrays of char (column, nx-by-1 and nu-by-1),
        which MATLAB's ``ss`` takes as ``'StateName'``, ``'StateUnit'``, ...; in ``.npz`` they are
        arrays of str.  x and u are row vectors in ``.mat`` (savemat writes 1-D arrays so).
        """
        path = Path(path)
        data = {"A": self.A, "B": self.B, "x": self.x, "u": self.u, "eigenvalues": self.eigenvalues}
        if self.dt is not None:
            data.update(dt=self.dt, Ad=self.Ad, Bd=self.Bd)
        labels = {
            "state_names": self.state_names,
            "input_names": self.input_names,
            "state_units": self.state_units,
            "input_units": self.input_units,
        }
        if path.suffix == ".npz":
            arrays = {**data, **{k: np.array(v, dtype=str) for k, v in labels.items()}}
            write_atomically(path, lambda handle: np.savez(handle, **arrays))
        elif path.suffix == ".mat":
            # An object array becomes a MATLAB cell array (a str array would become a padded char matrix).
            cells = {k: np.array(list(v), dtype=object).reshape(-1, 1) for k, v in labels.items()}
            write_atomically(path, lambda handle: scipy.io.savemat(handle, {**data, **cells}))
        else:
            raise QuadgenError(f"linearisation file {path}: unknown suffix '{path.suffix}'; use .npz or .mat")

    def to_control(self, discrete: bool = False, dt: float | None = None, name: str | None = None):
        """This model as a ``control.StateSpace`` (python-control >= 0.10), with y = x.

        Parameters
        ----------
        discrete : bool
            False (default): the continuous (A, B, I, 0).  True: the zero-order-hold
            (Ad, Bd, I, 0) with the sample time ``self.dt`` [s]; needs a model linearised with dt.
        dt : float, optional
            Sample time [s]: discretise (ZOH) at this dt, whether or not the model has Ad, Bd.
        name : str, optional
            The system's name in python-control (default: python-control's ``sys[i]``).

        The states, inputs and outputs are named as in ``state_names`` and ``input_names``
        (outputs = states), so ``sys.find_state("z")`` and ``sys["z", "Omega_1"]`` work.  The
        names carry no units: python-control's signal patterns (``x[0:3]``, ``sys.signal``) expect
        plain identifiers.  The units are in ``state_units`` and ``input_units``.

        Raises
        ------
        QuadgenError
            When python-control is missing or older than 0.10, or ``discrete=True`` without
            Ad, Bd, or dt is not a finite number > 0.
        """
        control = require("control", "to_control")
        if tuple(int(v) for v in control.__version__.split(".")[:2]) < (0, 10):
            raise QuadgenError(
                f"to_control needs python-control >= 0.10, found {control.__version__}: pip install -U control"
            )
        if dt is not None:
            if not (np.isfinite(dt) and dt > 0):
                raise QuadgenError(f"to_control(dt={dt!r}): must be a finite number > 0 [s]")
            A, B = zoh_discretize(self.A, self.B, dt)
            timebase = dt
        elif discrete:
            if self.Ad is None:
                raise QuadgenError(
                    "to_control(discrete=True): this model has no Ad, Bd; linearise with "
                    "dt (linearize(fns, trim, dt=...)) or pass to_control(dt=...)"
                )
            A, B, timebase = self.Ad, self.Bd, self.dt
        else:
            A, B, timebase = self.A, self.B, 0
        n, m = B.shape
        names = list(self.state_names)
        return control.ss(
            A,
            B,
            np.eye(n),
            np.zeros((n, m)),
            timebase,
            states=names,
            outputs=names,
            inputs=list(self.input_names),
            name=name,
        )


# The largest entry of a usable ZOH model: beyond it the rounding of its entries exceeds 1e-8 in
# the states' own units (double epsilon 2.2e-16 x 4.5e7).
ZOH_GROWTH_LIMIT = 1e-8 / np.finfo(float).eps
# An uncontrollable mode whose real part is not below -this x |W^T A W| counts as not stable
# (not_stabilizable_reason; eigenvalues at 0 are found apart, their spread is larger).
STABILIZABLE_MARGIN = 1e-9


def zoh_discretize(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation: expm([[A, B], [0, 0]] dt) = [[Ad, Bd], [0, I]].

    Entry (i, j) of expm(M) is a sum over the paths from j to i in the graph of M (the series
    sum_k M^k dt^k / k!); where no path exists it is 0 exactly, and is written 0 here: expm's Padé
    solve spreads rounding into such entries (at dt = 1e9 s the hover's Ad[x, phi] came out -127.7).
    """
    n, m = B.shape
    block = np.zeros((n + m, n + m))
    block[:n, :n] = A
    block[:n, n:] = B
    e = scipy.linalg.expm(block * dt)
    e[~_reachable(block != 0)] = 0.0
    return e[:n, :n], e[:n, n:]


def _reachable(pattern: np.ndarray) -> np.ndarray:
    """R[i, j]: whether i is reached from j along the non-zero entries of ``pattern`` (or i = j)."""
    reach = pattern | np.eye(len(pattern), dtype=bool)
    while True:  # square until closed: at most log2(n) products
        step = (reach.astype(np.int64) @ reach.astype(np.int64)) > 0
        if np.array_equal(step, reach):
            return reach
        reach = step


def zoh_growth_warning(Ad: np.ndarray, Bd: np.ndarray, dt: float) -> str | None:
    """Why a ZOH model over ``dt`` [s] is not usable, or None: its entries grow beyond
    ZOH_GROWTH_LIMIT (integrator chains grow as dt^k / k!, unstable modes as exp(lambda dt)), so
    that one step predicts far outside the linearisation and its rounding exceeds 1e-8 of the
    states' own units."""
    largest = float(max(np.max(np.abs(Ad)), np.max(np.abs(Bd)) if Bd.size else 0.0))
    if largest <= ZOH_GROWTH_LIMIT:
        return None
    return (
        f"dt = {dt:g} s: the discrete model's entries reach {largest:.3g} (integrator chains and unstable "
        f"modes grow over the step), so its rounding, {largest * np.finfo(float).eps:.2g} in the states' units, "
        "swamps small couplings and one step predicts far outside the linearisation; choose a shorter dt"
    )


def controllable_dimension(A: np.ndarray, B: np.ndarray) -> int:
    """Dimension of the controllable subspace (= rank of [B, AB, ..., A^(n-1) B]).

    Computed by orthogonal Krylov iteration (the staircase idea), which stays well conditioned
    where the powers A^k B of a stiff A (motor modes ~1e4 1/s) would not.  Rank decisions use
    the tolerance n * eps * max(|A|, |B|) on the singular values, after normalising columns.
    """
    return int(_controllable_basis(A, B).shape[1])


def uncontrollable_eigenvalues(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """The eigenvalues of the modes that no input reaches (continuous time): those of W^T A W,
    W an orthonormal basis of the complement of the controllable subspace V, which A leaves
    invariant (in the basis [V W], A is block upper triangular: Kalman's decomposition).
    The pair can be stabilised (an LQR exists) only where each has a negative real part."""
    block = _uncontrollable_block(A, B)
    return np.linalg.eigvals(block) if block.size else np.zeros(0, complex)


def _uncontrollable_block(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """W^T A W of :func:`uncontrollable_eigenvalues` ((n - r) x (n - r))."""
    basis = _controllable_basis(A, B)
    rest = scipy.linalg.null_space(basis.T) if basis.shape[1] else np.eye(A.shape[0])
    return rest.T @ A @ rest


def not_stabilizable_reason(A: np.ndarray, B: np.ndarray) -> str | None:
    """Why no feedback stabilises (A, B) (continuous time), or None: its uncontrollable modes at 0
    or with a real part not below -STABILIZABLE_MARGIN |A| (an integrator of a stopped rotor's
    attitude, eigenvalue 0, is one).  Stable uncontrollable modes (a stopped rotor's own speed
    lag) are no obstacle.

    A k-fold eigenvalue 0 (a chain of k integrators) comes out of the eigenvalue solver spread
    over a circle of radius about eps^(1/k) |A_u| (1.5e-8 |A_u| for a double integrator, half of
    it on the stable side), A_u = W^T A W the uncontrollable part: every eigenvalue of A_u within
    10 eps^(1/k) |A_u| of 0, k its size, is counted as 0."""
    block = _uncontrollable_block(A, B)
    eig = np.linalg.eigvals(block) if block.size else np.zeros(0, complex)
    scale = max(np.linalg.norm(block, 2), np.finfo(float).tiny) if block.size else 1.0
    zero = 10.0 * np.finfo(float).eps ** (1.0 / max(eig.size, 1)) * scale
    at_zero = np.abs(eig) <= zero
    bad = eig[at_zero | (eig.real >= -STABILIZABLE_MARGIN * scale)]
    if bad.size == 0:
        return None

    def text(e: complex) -> str:
        if abs(e) <= zero:
            return "0"
        return f"{e.real + 0.0:.3g}" + (f"{e.imag:+.3g}j" if abs(e.imag) > zero else "")

    shown = ", ".join(sorted({text(e) for e in bad}))
    rank = A.shape[0] - eig.size
    plural = "s" if len({text(e) for e in bad}) > 1 else ""
    return (
        f"no feedback can stabilise it: {bad.size} mode{'s' if bad.size > 1 else ''} that no input reaches "
        f"at eigenvalue{plural} {shown} (controllability rank {rank} of {A.shape[0]})"
    )


def _controllable_basis(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """An orthonormal basis (n x r) of the controllable subspace (:func:`controllable_dimension`)."""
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
    return basis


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


def error_states(model) -> tuple[tuple[str, str, int | None], ...]:
    """(name, unit, state index or None) of each entry of the linearisation's error state.

    The state itself in the Euler forms.  In the quaternion form the entry qw becomes
    delta_x, delta_y, delta_z [rad] (index None: a rotation vector in body axes) and qx, qy, qz
    are dropped; every other entry keeps its name, unit and place.
    """
    out = []
    for i, s in enumerate(model.states):
        if s.kind is SignalKind.ATTITUDE_QUATERNION:
            if s.axis == "w":
                out += [(f"delta_{a}", "rad", None) for a in "xyz"]
            continue
        out.append((s.name, s.unit, i))
    return tuple(out)


def state_error_function(model) -> ca.Function:
    """``state_error``: (x, x_ref) -> e, the error state of :func:`error_states` of x about x_ref.

    The Euler forms: e = x - x_ref.  The quaternion form: every entry but the attitude is
    x - x_ref, and the attitude error is delta = 2 sgn(w_e) vec(q_e) [rad], q_e = q_ref* q,
    in body axes: the rotation vector of q_e to first order (q_e = Exp(delta) = (1, delta/2) +
    O(|delta|^2)), the same first-order form the linearisation uses, so u = u_ref - K e with K
    designed on A, B is that design's law.  The sign picks the shorter of the two rotations
    that q_e and -q_e describe.  One source: the Python studies call this function, Monte
    Carlo's CasADi rollout embeds it, and the C's ``P_state_error`` is emitted from it.
    """
    x, x_ref = ca.SX.sym("x", model.nx), ca.SX.sym("x_ref", model.nx)
    quaternion = list(model.state_indices(SignalKind.ATTITUDE_QUATERNION))
    delta = []
    if quaternion:
        q_ref_conjugate = ca.vertcat(*[x_ref[i] for i in quaternion]) * np.array([1.0, -1.0, -1.0, -1.0])
        q_e = quaternion_product_ca(q_ref_conjugate, ca.vertcat(*[x[i] for i in quaternion]))
        delta = [ca.copysign(2.0, q_e[0]) * q_e[k] for k in (1, 2, 3)]
    entries = []
    for _, _, i in error_states(model):
        entries.append(delta.pop(0) if i is None else x[i] - x_ref[i])
    return ca.Function("state_error", [x, x_ref], [ca.vertcat(*entries)], ["x", "x_ref"], ["e"])


def state_error(model, x, x_ref) -> np.ndarray:
    """The error state e of x about x_ref (:func:`state_error_function`); x may be (nx,) or (n, nx)."""
    x = np.asarray(x, float)
    rows = np.atleast_2d(x)
    fn = state_error_function(model)
    e = np.array(fn.map(rows.shape[0])(rows.T, np.asarray(x_ref, float))).T
    return e[0] if x.ndim == 1 else e


def tangent_jacobian(functions: ModelFunctions, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of the error state at (x, u) in the quaternion form (module docstring).

    A is (ne x ne), B (ne x nu), ne = nx - 1, in the order of :func:`error_states`.
    """
    model = functions.model
    entries = error_states(model)
    quaternion = list(model.state_indices(SignalKind.ATTITUDE_QUATERNION))
    q_bar = np.asarray(x, float)[quaternion]
    e = ca.SX.sym("e", len(entries))
    du = ca.SX.sym("du", model.nu)
    deltas = [k for k, (_, _, i) in enumerate(entries) if i is None]
    delta = ca.vertcat(*[e[k] for k in deltas])
    parts = [ca.SX(float(v)) for v in np.asarray(x, float)]
    for k, (_, _, i) in enumerate(entries):
        if i is not None:
            parts[i] = parts[i] + e[k]
    q = quaternion_product_ca(q_bar, ca.vertcat(1, delta / 2))
    for k, i in enumerate(quaternion):
        parts[i] = q[k]
    xdot = functions.dynamics(ca.vertcat(*parts), ca.DM(np.asarray(u, float)) + du)
    delta_dot = 2 * quaternion_product_ca(q_bar * np.array([1, -1, -1, -1]), xdot[quaternion])[1:4]
    rates, j = [], 0
    for _, _, i in entries:
        if i is None:
            rates.append(delta_dot[j])
            j += 1
        else:
            rates.append(xdot[i])
    e_dot = ca.vertcat(*rates)
    fn = ca.Function("tangent_jacobian", [e, du], [ca.jacobian(e_dot, e), ca.jacobian(e_dot, du)])
    A, B = fn(np.zeros(len(entries)), np.zeros(model.nu))
    return np.array(A), np.array(B)


def linearize(functions: ModelFunctions, trim: TrimResult, dt: float | None = None) -> LinearModel:
    """Linearise at the trim point; with ``dt`` [s] also discretise (ZOH).

    In the quaternion form A and B are those of the 12-entry error state (translation, delta,
    omega, then the mode's states; :func:`error_states`); ``x`` stays the 13-entry trim state,
    named by ``x_names``.  The columns of B of the trim's failed rotors are zero.
    """
    model = functions.model
    if model.state_indices(SignalKind.ATTITUDE_QUATERNION):
        A, B = tangent_jacobian(functions, trim.x, trim.u)
    else:
        A, B = (np.array(m) for m in functions.jacobian(trim.x, trim.u))
    # + 0.0 turns a signed zero into 0.0: a product with a zero rate at the trim (p q (Ix - Iy)/Iz
    # differentiated) is -0.0, which means nothing in a Jacobian and would print as "-0.0".
    A, B = A + 0.0, B + 0.0
    failed = trim.allocation.failed_rotors if trim.allocation else ()
    if failed:  # a failed rotor's input acts on nothing (docs/conventions.md "Trim with N rotors")
        B = B.copy()
        B[:, [k for k, s in enumerate(model.inputs) if s.rotor in failed]] = 0.0
    eigenvalues = np.linalg.eigvals(A)
    # Repeated zero eigenvalues of chains of integrators scatter by ~sqrt(eps)|A| in rounding.
    zero_tol = np.sqrt(np.finfo(float).eps) * max(np.linalg.norm(A, 2), 1.0)
    eigenvalues = np.where(np.abs(eigenvalues) <= zero_tol, 0.0, eigenvalues)
    order = np.lexsort((eigenvalues.imag, eigenvalues.real))
    eigenvalues = eigenvalues[order]
    Ad = Bd = None
    if dt is not None:
        if not (np.isfinite(dt) and dt > 0):
            raise QuadgenError(f"discretisation step dt = {dt!r}: must be a finite number > 0 [s]")
        Ad, Bd = zoh_discretize(A, B, dt)
        growth = zoh_growth_warning(Ad, Bd, dt)
        if growth is not None:
            warnings.warn(f"{model.params.source}: {growth}", QuadgenWarning, stacklevel=2)
    if (trim.state_names, trim.input_names) != (model.state_names, model.input_names):
        raise QuadgenError(
            "linearize: the trim point was solved for another model "
            f"(states {', '.join(trim.state_names)}; this model has {', '.join(model.state_names)})"
        )
    entries = error_states(model)
    x_names = () if len(entries) == model.nx else trim.state_names
    return LinearModel(
        tuple(n for n, _, _ in entries),
        trim.input_names,
        trim.x,
        trim.u,
        A,
        B,
        eigenvalues,
        controllable_dimension(A, B),
        rk4_max_stable_dt(eigenvalues, zero_tol),
        dt,
        Ad,
        Bd,
        tuple(unit for _, unit, _ in entries),
        tuple(s.unit for s in model.inputs),
        x_names,
    )
