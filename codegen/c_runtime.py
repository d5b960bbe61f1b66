"""Compile the generated C with the system's C compiler and call it from Python via ctypes.

The shared library goes into a cache folder keyed by the hash of the source and the
compiler flags (``$XDG_CACHE_HOME/quadgen`` or ``~/.cache/quadgen``; ``QUADGEN_CACHE``
overrides), never into the output folder, so that ``generated/`` stays exactly what
``quadgen build`` writes.
"""

from __future__ import annotations

import ctypes
import hashlib
import json
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from quadgen.model.errors import QuadgenError

WARNING_FLAGS = ("-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror")
# The generated C's P_ERR_NONFINITE: a state computed by P_step or P_simulate is NaN or infinite.
STATUS_NONFINITE = 4


class NonFiniteState(QuadgenError):
    """The C returned P_ERR_NONFINITE: a computed state is NaN or infinite.

    Attributes
    ----------
    step : int or None
        ``simulate``: index k of the first step whose result (row k + 1) is not finite.
    states : np.ndarray or None
        ``simulate``: the valid rows 0..k, shape (k + 1, nx); ``step``: the non-finite x_next.
    """

    def __init__(self, message: str, step: int | None = None, states: np.ndarray | None = None):
        super().__init__(message)
        self.step = step
        self.states = states

LIBRARY_FLAGS = ("-O3", "-fPIC", "-shared")


def c_compiler() -> str:
    """The system's C compiler: $CC, else cc, gcc or clang."""
    for candidate in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if candidate and shutil.which(candidate):
            return candidate
    raise QuadgenError("no C compiler found (set CC, or install gcc or clang)")


def cache_dir() -> Path:
    root = os.environ.get("QUADGEN_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "quadgen")
    return Path(root)


def compile_check(source: Path, compiler: str | None = None, extra: tuple[str, ...] = ()) -> None:
    """Compile ``source`` to an object file under the strict warning flags; raise on failure."""
    cc = compiler or c_compiler()
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [cc, *WARNING_FLAGS, *extra, "-c", str(source), "-o", os.path.join(tmp, "check.o")]
        proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        first = (proc.stderr.strip().splitlines() or ["(no output)"])[0]
        raise QuadgenError(f"{source}: C compilation failed with {cc}: {first}")


def build_shared_library(source: Path, extra_flags: tuple[str, ...] = ()) -> Path:
    """Compile ``source`` (its header beside it) into a cached shared library; returns its path."""
    source = Path(source)
    header = source.with_suffix(".h")
    cc = c_compiler()
    flags = (*WARNING_FLAGS, *LIBRARY_FLAGS, *extra_flags)
    digest = hashlib.sha256()
    for part in (source.read_bytes(), header.read_bytes(), cc.encode(), " ".join(flags).encode()):
        digest.update(part)
        digest.update(b"\0")
    target = cache_dir() / digest.hexdigest()[:24] / f"lib{source.stem}.so"
    if target.exists():
        return target
    target.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=target.parent) as tmp:
        out = Path(tmp) / target.name
        cmd = [cc, *flags, f"-I{source.parent}", str(source), "-o", str(out), "-lm"]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            first = (proc.stderr.strip().splitlines() or ["(no output)"])[0]
            raise QuadgenError(f"{source}: C compilation failed with {cc}: {first}")
        os.replace(out, target)  # atomic: a concurrent build of the same source is harmless
    return target


class CModel:
    """The four generated functions on NumPy arrays, at C speed.

    Parameters
    ----------
    source : Path
        The generated ``P.c``; ``P.h`` must sit beside it.
    prefix : str
        The C prefix P; ``real`` is "double" or "float".
    """

    def __init__(self, source: Path, prefix: str, real: str, nx: int, nu: int, extra_flags: tuple[str, ...] = ()):
        self.library_path = build_shared_library(Path(source), extra_flags)
        self._lib = ctypes.CDLL(str(self.library_path))
        self.nx, self.nu = nx, nu
        self.dtype = np.float64 if real == "double" else np.float32
        ctype = ctypes.c_double if real == "double" else ctypes.c_float
        ptr = ctypes.POINTER(ctype)
        self._ptr = ptr
        p = prefix.lower()
        self._dynamics = self._bind(f"{p}_dynamics", [ptr, ptr, ptr])
        self._step = self._bind(f"{p}_step", [ptr, ptr, ctype, ptr])
        self._jacobian = self._bind(f"{p}_jacobian", [ptr, ptr, ptr, ptr])
        self._simulate = self._bind(f"{p}_simulate", [ptr, ptr, ctypes.c_int, ctype, ptr])

    @classmethod
    def from_folder(cls, folder: Path, extra_flags: tuple[str, ...] = ()) -> "CModel":
        """The C of a folder written by ``quadgen build``, compiled into the cache.

        The prefix, the real type and the sizes nx, nu are read from the folder's ``model.json``;
        ``P.c`` and ``P.h`` must sit beside it.

        Raises
        ------
        QuadgenError
            If the folder has no readable ``model.json`` or it lacks the codegen options, states
            or inputs, or the C source is missing.
        """
        folder = Path(folder)
        description = folder / "model.json"
        try:
            data = json.loads(description.read_text())
        except FileNotFoundError:
            raise QuadgenError(f"{folder}: no model.json; not a folder written by `quadgen build` "
                               f"(write one with `quadgen build --out {folder}`)") from None
        except (OSError, ValueError) as exc:
            raise QuadgenError(f"{description}: cannot read it as JSON ({exc})") from None
        try:
            prefix, real = data["codegen"]["prefix"], data["codegen"]["real"]
            nx, nu = len(data["states"]), len(data["inputs"])
        except (KeyError, TypeError):
            raise QuadgenError(f"{description}: not a quadgen model description (needs codegen.prefix, "
                               "codegen.real, states and inputs)") from None
        source = folder / f"{prefix}.c"
        if not source.is_file() or not source.with_suffix(".h").is_file():
            raise QuadgenError(f"{folder}: model.json names prefix {prefix!r}, but {prefix}.c or {prefix}.h "
                               "is missing")
        return cls(source, prefix, real, nx, nu, extra_flags)

    def _bind(self, name, argtypes):
        fn = getattr(self._lib, name)
        fn.argtypes = argtypes
        fn.restype = ctypes.c_int
        return fn

    def _in(self, a, size: int, what: str) -> np.ndarray:
        arr = np.ascontiguousarray(a, dtype=self.dtype)
        if arr.size != size:
            raise ValueError(f"{what} has {arr.size} elements, expected {size}")
        return arr

    def _p(self, arr):
        return arr.ctypes.data_as(self._ptr)

    @staticmethod
    def _check(status: int, name: str) -> None:
        if status != 0:
            raise QuadgenError(f"{name} returned error code {status}")

    @staticmethod
    def _nonfinite_names(row: np.ndarray) -> str:
        return ", ".join(f"x[{i}]" for i in np.flatnonzero(~np.isfinite(row)))

    def dynamics(self, x, u) -> np.ndarray:
        """xdot = f(x, u); x (nx,), u (nu,)."""
        x, u = self._in(x, self.nx, "x"), self._in(u, self.nu, "u")
        out = np.empty(self.nx, self.dtype)
        self._check(self._dynamics(self._p(x), self._p(u), self._p(out)), "dynamics")
        return out

    def step(self, x, u, dt: float) -> np.ndarray:
        """x_next after one RK4 call over dt [s]."""
        x, u = self._in(x, self.nx, "x"), self._in(u, self.nu, "u")
        out = np.empty(self.nx, self.dtype)
        status = self._step(self._p(x), self._p(u), dt, self._p(out))
        if status == STATUS_NONFINITE:
            raise NonFiniteState(f"step: the new state is not finite ({self._nonfinite_names(out)} NaN or infinite) "
                                 f"over dt = {dt:g} s: x or u holds a NaN or infinity, or the step diverged "
                                 "(see P_MAX_STABLE_DT in the header)", states=out)
        self._check(status, "step")
        return out

    def jacobian(self, x, u) -> tuple[np.ndarray, np.ndarray]:
        """(A (nx, nx), B (nx, nu)) at (x, u)."""
        x, u = self._in(x, self.nx, "x"), self._in(u, self.nu, "u")
        A = np.empty((self.nx, self.nx), self.dtype)
        B = np.empty((self.nx, self.nu), self.dtype)
        self._check(self._jacobian(self._p(x), self._p(u), self._p(A), self._p(B)), "jacobian")
        return A, B

    def simulate(self, x0, u, dt: float) -> np.ndarray:
        """States (n_steps + 1, nx) from x0 under u (n_steps, nu), each held over one step.

        Raises
        ------
        NonFiniteState
            If step k gave a NaN or infinite state; ``.step`` is k and ``.states`` the valid
            rows 0..k (row 0 is x0), so the valid part of a diverging run is kept.
        """
        x0 = self._in(x0, self.nx, "x0")
        u = np.ascontiguousarray(np.atleast_2d(u), dtype=self.dtype)
        if u.ndim != 2 or u.shape[1] != self.nu:
            raise ValueError(f"u must have shape (n_steps, {self.nu}), not {u.shape}")
        n = u.shape[0]
        out = np.empty((n + 1, self.nx), self.dtype)
        status = self._simulate(self._p(x0), self._p(u), n, dt, self._p(out))
        if status == STATUS_NONFINITE:
            # The C stopped at step k: rows 1..k are finite, row k + 1 is not, later rows are unwritten.
            k = int(np.flatnonzero(~np.all(np.isfinite(out[1:]), axis=1))[0])
            raise NonFiniteState(
                f"simulate: step {k} (t = {k * dt:g} s to {(k + 1) * dt:g} s, dt = {dt:g} s) gave a non-finite state "
                f"({self._nonfinite_names(out[k + 1])} NaN or infinite); rows 0..{k} are valid (in .states): "
                "x0 or u holds a NaN or infinity, or the run diverged (see P_MAX_STABLE_DT in the header)",
                step=k, states=out[: k + 1].copy())
        self._check(status, "simulate")
        return out

    def raw(self, name: str):
        """The ctypes function ``P_<name>`` itself (for argument-check tests)."""
        return {"dynamics": self._dynamics, "step": self._step, "jacobian": self._jacobian,
                "simulate": self._simulate}[name]
