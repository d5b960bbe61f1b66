"""Compile the generated C with the system's C compiler and call it from Python via ctypes.

The shared library (``P.c``, and ``P_batch.c`` where it sits beside it; each source compiled on
its own) and, on the first batch that needs it, a second one of ``P.c`` and ``P_simd.c`` (with
:func:`simd_flags` added for ``P_simd.c`` only) go into a cache
folder keyed by the hash of the sources and headers, the compiler and its flags
(``$XDG_CACHE_HOME/quadgen`` or ``~/.cache/quadgen``; ``QUADGEN_CACHE`` overrides), never into the output folder, so that ``generated/`` stays exactly what
``quadgen build`` writes.  Their objects are cached as well (``objects/`` there), each keyed by
its source, the headers it includes and its flags, so that ``P.c``, in both libraries, is
compiled once.  They are optimised at -O3, or at ``$QUADGEN_HOST_OPT`` (:func:`host_optimization`).
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import json
import os
import re
import shutil
import subprocess
import tempfile
import threading
from collections.abc import Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from quadgen.model.errors import QuadgenError
from quadgen.model.extras import usable_cores

WARNING_FLAGS = ("-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Wconversion", "-Wshadow", "-Wcast-qual", "-Werror")
# The generated C's return codes (P_OK, P_ERR_*): (name, value, meaning), the one source of the
# header's #defines (codegen/c_code.py) and of the messages here.
ERROR_CODES = (
    ("OK", 0, "success"),
    ("ERR_NULL", 1, "a required pointer argument is NULL"),
    ("ERR_DT", 2, "dt is not a finite number > 0"),
    ("ERR_N_STEPS", 3, "n_steps < 0 (the batches: also n < 0, n_periods < 0, n_sub < 1, or ld < n)"),
    ("ERR_NONFINITE", 4, "a computed state is NaN or infinite"),
    ("ERR_PARAMS", 5, "a runtime parameter set fails P_params_check"),
)
_CODE = {name: value for name, value, _ in ERROR_CODES}
STATUS_NONFINITE = _CODE["ERR_NONFINITE"]  # a state computed by P_step or P_simulate is NaN or infinite
STATUS_PARAMS = _CODE["ERR_PARAMS"]  # a runtime parameter set fails P_params_check
# P_BATCH_DONE: the status entry of a batch trajectory that finished with finite states.
BATCH_DONE = -1
# P_simd.h's paths (P_SIMD_AVX2, P_SIMD_SCALAR) by name, and its own return code.
SIMD_PATHS = {"auto": 0, "scalar": 1, "avx2": 2}
SIMD_PATH_NAMES = {1: "scalar", 2: "avx2"}
STATUS_SIMD_PATH = 16  # P_ERR_SIMD_PATH: a path that is not one, or AVX2 where it cannot run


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


# A shared library's flags: LIBRARY_FLAGS as they are for the FMU's binary (codegen/fmu.py, always
# -O3, so that a parameter file gives the same bytes), with the optimisation of
# :func:`host_optimization` for the host libraries (:func:`_library_flags`).
LIBRARY_FLAGS = ("-O3", "-fPIC", "-shared")
DEFAULT_HOST_OPTIMIZATION = "-O3"
# The optimisation levels $QUADGEN_HOST_OPT may choose for the libraries quadgen compiles for itself.
HOST_OPTIMIZATIONS = ("-O0", "-O1", "-O2", "-O3", "-Os")


def host_optimization() -> str:
    """The optimisation flag of the host libraries quadgen compiles and loads (``CModel``, the
    build's verification, the batches): ``$QUADGEN_HOST_OPT`` where it is set, else -O3.

    -O1 compiles the plant and its SIMD kernel with about half the processor time of -O3 (a build
    after a parameter change takes about 17 % less on two cores); its step runs about 2 % and its
    SIMD batches about 15 % slower.  The plant's results (P.c, P_batch.c) are the same bits at
    each level with gcc and clang on x86-64 without FMA flags, where no level reorders or fuses
    floating point (the tests compare -O1 with -O3); the SIMD kernel's (``-ffp-contract=fast``)
    agree within its tolerance of the scalar path.  ``quadgen build`` verifies at the level it
    compiles.  The exported FMU's binary, the benchmark's C harness, identify's CasADi JIT (-O2)
    and the files a user compiles are not affected."""
    level = os.environ.get("QUADGEN_HOST_OPT", "").strip() or DEFAULT_HOST_OPTIMIZATION
    if level not in HOST_OPTIMIZATIONS:
        raise QuadgenError(f"$QUADGEN_HOST_OPT: {level!r} is not one of {', '.join(HOST_OPTIMIZATIONS)}")
    return level


def _library_flags(optimization: str | None) -> tuple[str, ...]:
    """LIBRARY_FLAGS at ``optimization`` (None: :func:`host_optimization`'s)."""
    return (optimization or host_optimization(), *LIBRARY_FLAGS[1:])


def c_compiler() -> str:
    """The system's C compiler: $CC where it is set (one command on PATH, or its path), else cc,
    gcc or clang.  A $CC that is not a command is refused, not passed over."""
    chosen = os.environ.get("CC", "").strip()
    if chosen:
        if shutil.which(chosen) is None:
            raise QuadgenError(f"$CC: {chosen!r} is not a command on PATH (give one compiler command, e.g. CC=clang)")
        return chosen
    for candidate in ("cc", "gcc", "clang"):
        if shutil.which(candidate):
            return candidate
    raise QuadgenError("no C compiler found (set CC, or install gcc or clang)")


def cache_dir() -> Path:
    root = os.environ.get("QUADGEN_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "quadgen"
    )
    return Path(root)


def error_text(prefix: str, status: int) -> str:
    """``QUADROTOR_ERR_DT (2): dt is not a finite number > 0`` for a return code of the C."""
    for name, value, meaning in ERROR_CODES:
        if value == status:
            return f"{prefix.upper()}_{name} ({value}): {meaning.replace('P_', f'{prefix}_')}"
    if status == STATUS_SIMD_PATH:  # P_simd.h's own
        return f"{prefix.upper()}_ERR_SIMD_PATH ({status}): not a path, or AVX2 where this build or CPU lacks it"
    return f"unknown return code {status}"


def compile_check(source: Path, compiler: str | None = None, extra: tuple[str, ...] = ()) -> None:
    """Compile ``source`` to an object file under the strict warning flags; raise on failure,
    naming a copy of the source that outlives the call (the build's staging folder does not)."""
    cc = compiler or c_compiler()
    source = Path(source)
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [cc, *WARNING_FLAGS, *extra, "-c", str(source), "-o", os.path.join(tmp, "check.o")]
        proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        kept = _keep_failed_source(source, source.with_suffix(".h"), cache_dir() / "failed")
        first = (proc.stderr.strip().splitlines() or ["(no output)"])[0].replace(str(source), str(kept))
        raise QuadgenError(f"{kept}: C compilation failed with {cc}: {first}")


def _keep_failed_source(source: Path, header: Path, folder: Path) -> Path:
    """A copy of a source that failed to compile (and its header), in ``folder`` of the cache, so
    that the error names a file that exists: the source itself is often in a temporary folder
    that is gone by the time the message is read."""
    folder.mkdir(parents=True, exist_ok=True)
    kept = folder / source.name
    shutil.copyfile(source, kept)
    if header.exists():
        shutil.copyfile(header, folder / header.name)
    return kept


@functools.lru_cache(maxsize=8)
def compiler_identity(cc: str) -> str:
    """The compiler as the cache key knows it: its resolved path and what ``cc --version`` prints,
    so that an upgraded compiler compiles (and checks the warnings) afresh.  Once per process."""
    path = shutil.which(cc) or cc
    try:
        proc = subprocess.run([path, "--version"], capture_output=True, text=True, timeout=30)
        version = proc.stdout
    except (OSError, subprocess.TimeoutExpired):
        version = ""
    return f"{os.path.realpath(path)}\n{version}"


def batch_source_of(source: Path) -> Path:
    """``P_batch.c`` beside ``P.c``: the host batches (P_simulate_batch, P_simulate_feedback)."""
    source = Path(source)
    return source.with_name(f"{source.stem}_batch.c")


def simd_source_of(source: Path) -> Path:
    """``P_simd.c`` beside ``P.c``: the SoA batches (P_simulate_batch_soa, P_step_batch_soa)."""
    source = Path(source)
    return source.with_name(f"{source.stem}_simd.c")


def is_clang(cc: str) -> bool:
    """Whether ``cc`` is clang (its ``--version`` says so; Apple's ``cc`` is clang too)."""
    return "clang" in compiler_identity(cc).split("\n", 1)[1].lower()


def simd_flags(prefix: str, cc: str | None = None) -> tuple[str, ...]:
    """The flags ``P_simd.c`` is compiled with, added to the others, for ``P_simd.c`` only (never
    ``P.c`` or ``P_batch.c``, which stay bit-identical to CasADi):

    - ``-fopenmp-simd -DP_OMP_SIMD``: its loops over the vehicles of a block are OpenMP SIMD loops
      (no OpenMP runtime; ``-fopenmp`` as well runs its blocks on threads);
    - ``-fno-math-errno``: sqrt is an instruction and sin, cos have no side effect, so that the
      loops vectorise; ``-ffp-contract=fast``: a product and a sum may become one FMA (rounded
      once: the kernel is within its tolerance of the scalar path, not bit-identical); not
      ``-ffast-math``, which would make isfinite always true (the batch's
      non-finite stop) and allow the compiler to reorder the arithmetic;
    - gcc: ``-fno-builtin-sin -fno-builtin-cos``, else gcc fuses sin(a), cos(a) into a scalar
      sincos; the vector variants are declared in the file (``__attribute__((simd))``);
    - clang: ``-fveclib=libmvec``, where clang finds the same vector variants (it vectorises
      sincos pairs itself).
    """
    cc = cc or c_compiler()
    common = ("-fopenmp-simd", f"-D{prefix.upper()}_OMP_SIMD", "-fno-math-errno", "-ffp-contract=fast")
    return (*common, "-fveclib=libmvec") if is_clang(cc) else (*common, "-fno-builtin-sin", "-fno-builtin-cos")


def build_shared_library(
    source: Path | Sequence[Path],
    extra_flags: tuple[str, ...] = (),
    source_flags: Mapping[str, tuple[str, ...]] | None = None,
    optimization: str | None = None,
) -> Path:
    """Compile ``source`` (one file or several, e.g. ``P.c``, ``P_batch.c`` and ``P_simd.c``; each
    one's header beside it) into one cached shared library, named after the first; returns its
    path.  Each source is compiled to its own object with WARNING_FLAGS, LIBRARY_FLAGS,
    ``extra_flags`` and ``source_flags[name]`` (its file name's own, e.g. :func:`simd_flags`),
    then linked with -lm.  LIBRARY_FLAGS's -O3 is ``optimization`` where given, else
    :func:`host_optimization`'s.

    The cache key is the sha256 of every source and header, the compiler
    (:func:`compiler_identity`) and the flags, which include WARNING_FLAGS: a cached library is
    one that compiled cleanly under them with this compiler.  Each object is cached too, keyed
    alike by its own source, the headers it includes and its flags (:func:`_object_key`), so
    that ``P.c``, which both the library of ``P_batch.c`` and that of ``P_simd.c`` hold, is
    compiled once.
    """
    sources = [Path(source)] if isinstance(source, (str, os.PathLike)) else [Path(s) for s in source]
    own = {s.name: tuple((source_flags or {}).get(s.name, ())) for s in sources}
    cc = c_compiler()
    flags = (*WARNING_FLAGS, *_library_flags(optimization), *extra_flags)
    digest = hashlib.sha256()
    parts = [part for s in sources for part in (s.read_bytes(), s.with_suffix(".h").read_bytes())]
    per_source = "\n".join(f"{name}: {' '.join(f)}" for name, f in own.items() if f)
    for part in (*parts, compiler_identity(cc).encode(), " ".join(flags).encode(), per_source.encode()):
        digest.update(part)
        digest.update(b"\0")
    target = cache_dir() / digest.hexdigest()[:24] / f"lib{sources[0].stem}.so"
    if target.exists():
        return target
    target.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=target.parent) as tmp:
        out = Path(tmp) / target.name
        folders = list(dict.fromkeys(s.parent for s in sources))
        objects, failed, stderr = _compile_objects(cc, sources, folders, flags, own, Path(tmp))
        if failed is None:
            proc = subprocess.run(
                [cc, *flags, *(str(o) for o in objects), "-o", str(out), "-lm"], capture_output=True, text=True
            )
            if proc.returncode != 0:
                stderr = proc.stderr.strip()
                failed = next((s for s in sources if str(s) in stderr), sources[0])
        if failed is not None:
            kept = _keep_failed_source(failed, failed.with_suffix(".h"), target.parent)
            for other in sources:  # the files it includes, beside it
                if other != failed:
                    _keep_failed_source(other, other.with_suffix(".h"), target.parent)
            first = (stderr.splitlines() or ["(no output)"])[0].replace(str(failed), str(kept))
            raise QuadgenError(f"{kept}: C compilation failed with {cc}: {first}")
        os.replace(out, target)  # atomic: a concurrent build of the same source is harmless
    return target


def _compile_objects(cc: str, sources, folders, flags, own, tmp: Path):
    """Each source's object, from the object cache (:func:`_object_key`) or compiled into it, the
    missing ones at once (a compiler per core); returns (objects in the order of ``sources``,
    the first source in that order that failed to compile or None, its compiler's stderr)."""
    includes = [f"-I{folder}" for folder in folders]
    objects: list[Path] = []
    jobs = []  # (index in objects, source, its flags, its cache path or None)
    for k, s in enumerate(sources):
        own_flags = (*flags, *own[s.name])
        key = _object_key(s, folders, cc, own_flags)
        cached = None if key is None else cache_dir() / "objects" / f"{key[:24]}_{s.stem}.o"
        if cached is not None and cached.exists():
            objects.append(cached)
            continue
        objects.append(tmp / f"{k}_{s.stem}.o")
        jobs.append((k, s, own_flags, cached))

    def run(job) -> subprocess.CompletedProcess:
        k, s, own_flags, _ = job
        return subprocess.run(
            [cc, *own_flags, *includes, "-c", str(s), "-o", str(objects[k])], capture_output=True, text=True
        )

    with ThreadPoolExecutor(max_workers=max(1, min(len(jobs), usable_cores()))) as pool:
        procs = list(pool.map(run, jobs))
    for (k, s, _, cached), proc in zip(jobs, procs):
        if proc.returncode != 0:
            return objects, s, proc.stderr.strip()
        if cached is not None:  # atomic, as the library (the same file system)
            cached.parent.mkdir(parents=True, exist_ok=True)
            os.replace(objects[k], cached)
            objects[k] = cached
    return objects, None, ""


def compile_objects(
    sources: Sequence[Path],
    extra_flags: tuple[str, ...] = (),
    source_flags: Mapping[str, tuple[str, ...]] | None = None,
    optimization: str | None = None,
) -> None:
    """Compile the objects of :func:`build_shared_library` for ``sources`` into the object cache,
    without linking: a later library of them then only links.  A source that fails to compile is
    left for that library to report (it compiles it again, and raises the one-line error)."""
    sources = [Path(s) for s in sources]
    own = {s.name: tuple((source_flags or {}).get(s.name, ())) for s in sources}
    folders = list(dict.fromkeys(s.parent for s in sources))
    (cache_dir() / "objects").mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=cache_dir() / "objects") as tmp:
        flags = (*WARNING_FLAGS, *_library_flags(optimization), *extra_flags)
        _compile_objects(c_compiler(), sources, folders, flags, own, Path(tmp))


_QUOTED_INCLUDE = re.compile(rb'^[ \t]*#[ \t]*include[ \t]*"([^"\n]+)"', re.M)
_OTHER_INCLUDE = re.compile(rb"^[ \t]*#[ \t]*include[ \t]*[^\s\"<]", re.M)


def _object_key(source: Path, folders: Sequence[Path], cc: str, flags: tuple[str, ...]) -> str | None:
    """The sha256 of one object's compilation: its source, every header it includes with quotes
    (recursively, found as the compiler finds them: beside the including file, then in
    ``folders``, the -I folders), the compiler (:func:`compiler_identity`) and ``flags``.  None,
    so that the object is compiled afresh, where an include is computed (``#include MACRO``) or
    a quoted one is not in those folders."""
    digest = hashlib.sha256()
    for part in (compiler_identity(cc).encode(), " ".join(flags).encode()):
        digest.update(part)
        digest.update(b"\0")
    seen: set[Path] = set()
    pending = [Path(source)]
    while pending:
        path = pending.pop()
        text = path.read_bytes()
        digest.update(f"{len(text)}:".encode())
        digest.update(text)
        if _OTHER_INCLUDE.search(text):
            return None
        for name in _QUOTED_INCLUDE.findall(text):
            name = name.decode()
            found = next((f / name for f in (path.parent, *folders) if (f / name).is_file()), None)
            if found is None:
                return None
            digest.update(f"include {name}\0".encode())
            if found.resolve() not in seen:
                seen.add(found.resolve())
                pending.append(found)
    return digest.hexdigest()


def aligned_empty(shape, dtype, alignment: int = 64) -> np.ndarray:
    """np.empty(shape, dtype), C-contiguous, its first element on an ``alignment``-byte boundary
    (a cache line): P_simd.c's rows then start on whole AVX2 vectors, which it stores without
    first reading the line (non-temporal stores) and loads without a split."""
    dtype = np.dtype(dtype)
    count = int(np.prod(shape, dtype=np.int64))
    raw = np.empty(count * dtype.itemsize + alignment, dtype=np.uint8)
    start = (-raw.ctypes.data) % alignment
    return raw[start : start + count * dtype.itemsize].view(dtype).reshape(shape)


def default_threads() -> int:
    """Threads of the batch calls by default: the cores this process may run on."""
    return usable_cores()


class CModel:
    """The generated functions on NumPy arrays, at C speed.

    Parameters
    ----------
    source : Path
        The generated ``P.c``; ``P.h`` must sit beside it.  Where ``P_batch.c`` (with
        ``P_batch.h``) sits beside it too, it is compiled into the same library, and the batch
        functions are bound; ``batch_source`` names another one.  So is ``P_simd.c`` (with
        ``P_simd.h``, compiled with :func:`simd_flags`), whose SoA batches
        :meth:`simulate_batch` then uses.
    prefix : str
        The C prefix P; ``real`` is "double" or "float".
    n_params : int, optional
        P_NP, the number of runtime parameters (``len(model.parameters)``); needed for the
        ``_p`` and batch functions, which are not bound without it.
    prefetch_simd : bool
        Compile ``P_simd.c``'s object in a thread of its own while ``P.c`` and ``P_batch.c``
        compile, for a caller that will batch (``quadgen build``'s verification): the first
        batch then only links it.  Otherwise it is compiled on that batch (:meth:`_load_simd`).

    Attributes
    ----------
    optimization : str
        The -O flag both libraries are compiled at: :func:`host_optimization`'s when the
        CModel is made.
    """

    def __init__(
        self,
        source: Path,
        prefix: str,
        real: str,
        nx: int,
        nu: int,
        extra_flags: tuple[str, ...] = (),
        n_params: int | None = None,
        n_error: int | None = None,
        batch_source: Path | None = None,
        prefetch_simd: bool = False,
    ):
        source = Path(source)
        batch = batch_source_of(source) if batch_source is None else Path(batch_source)
        simd = simd_source_of(source)
        self.has_batch = batch.is_file()
        self.has_simd = self.has_batch and simd.is_file() and simd.with_suffix(".h").is_file()
        # P_simd.c (with its own P.c) is a library of its own, compiled and loaded on the first
        # call that needs it (_load_simd): most uses of a CModel never batch, and the vector kernel
        # takes longer to compile than the plant.
        # The texts are read now: the folder may be a temporary one, gone by the first batch.
        self._simd_build = None
        self._simd_prefetch: threading.Thread | None = None
        # read once: P_simd.c's library, compiled later, is optimised as the plant's
        self.optimization = host_optimization()
        if self.has_simd:
            texts = {f.name: f.read_bytes() for f in (source, source.with_suffix(".h"), simd, simd.with_suffix(".h"))}
            self._simd_build = ((source.name, simd.name), texts, extra_flags, {simd.name: simd_flags(prefix)})
            if prefetch_simd:
                # not a daemon: a process that exits (a failed build, Ctrl-C) waits for the
                # compiler, whose temporary folder in the cache is then removed
                self._simd_prefetch = threading.Thread(target=self._prefetch_simd)
                self._simd_prefetch.start()
        self.library_path = build_shared_library(
            [source, *([batch] if self.has_batch else [])], extra_flags, optimization=self.optimization
        )
        self._simd_signatures: dict = {}
        self._batch_path = threading.local()  # last_batch_path, per thread
        self._lib = ctypes.CDLL(str(self.library_path))
        self.nx, self.nu = nx, nu
        self.ne = nx if n_error is None else n_error  # P_NE: entries of the error state (nx - 1 with a quaternion)
        self.dtype = np.float64 if real == "double" else np.float32
        ctype = ctypes.c_double if real == "double" else ctypes.c_float
        ptr = ctypes.POINTER(ctype)
        self._ptr = ptr
        p = prefix.lower()
        self.prefix = p
        self._dynamics = self._bind(f"{p}_dynamics", [ptr, ptr, ptr])
        self._step = self._bind(f"{p}_step", [ptr, ptr, ctype, ptr])
        self._jacobian = self._bind(f"{p}_jacobian", [ptr, ptr, ptr, ptr])
        self._simulate = self._bind(f"{p}_simulate", [ptr, ptr, ctypes.c_int, ctype, ptr])
        self._state_error = self._bind(f"{p}_state_error", [ptr, ptr, ptr])
        self.n_params = n_params
        self._raw = {
            "dynamics": self._dynamics,
            "step": self._step,
            "jacobian": self._jacobian,
            "simulate": self._simulate,
            "state_error": self._state_error,
        }
        if n_params is not None:
            # const P_params *: an array of P_NP reals per parameter set (P.c asserts that the
            # struct has no padding), so a C-contiguous (n, P_NP) array is an array of n structs.
            c_int, ip = ctypes.c_int, ctypes.POINTER(ctypes.c_int)
            signatures = {
                "params_check": [ptr],
                "dynamics_p": [ptr, ptr, ptr, ptr],
                "step_p": [ptr, ptr, ctype, ptr, ptr],
                "jacobian_p": [ptr, ptr, ptr, ptr, ptr],
                "simulate_p": [ptr, ptr, c_int, ctype, ptr, ptr],
                "jacobian_params": [ptr, ptr, ptr, ptr],
            }
            batches = {
                "simulate_batch": [c_int, ptr, ptr, c_int, ctype, ptr, ptr, ip],
                "simulate_feedback": [c_int, ptr, ptr, c_int, c_int, ctype, ptr, ptr, ptr, ptr, ptr, ptr, ip],
            }
            # P_batch.c's functions; a folder of quadgen 0.3 has them in P.c itself.
            if self.has_batch or hasattr(self._lib, f"{p}_simulate_batch"):
                signatures.update(batches)
            if self.has_simd:
                self._simd_signatures = dict(
                    simulate_batch_soa=[c_int, c_int, ptr, ptr, c_int, ctype, ptr, c_int, ptr, ip],
                    step_batch_soa=[c_int, c_int, ptr, ptr, ctype, ptr, c_int, ptr, ip],
                    simd_path=[],
                )
            for name, argtypes in signatures.items():
                self._raw[name] = self._bind(f"{p}_{name}", argtypes)
            default = (ctype * n_params).in_dll(self._lib, f"{p}_params_default")
            self._params_default = np.array(default[:], dtype=self.dtype)

    @classmethod
    def from_folder(cls, folder: Path, extra_flags: tuple[str, ...] = ()) -> CModel:
        """The C of a folder written by ``quadgen build``, compiled into the cache.

        The prefix, the real type and the sizes nx, nu are read from the folder's ``model.json``;
        ``P.c`` and ``P.h`` must sit beside it, and ``P_batch.c`` and ``P_batch.h`` (the batches)
        are compiled with them.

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
            raise QuadgenError(
                f"{folder}: no model.json; not a folder written by `quadgen build` "
                f"(write one with `quadgen build --out {folder}`)"
            ) from None
        except (OSError, ValueError) as exc:
            raise QuadgenError(f"{description}: cannot read it as JSON ({exc})") from None
        try:
            prefix, real = data["codegen"]["prefix"], data["codegen"]["real"]
            nx, nu = len(data["states"]), len(data["inputs"])
            n_params = len(data["model_parameters"])
            n_error = len(data.get("error_states") or data["states"])  # 0.2 folders: the Euler forms, e = x - x_ref
        except (KeyError, TypeError):
            raise QuadgenError(
                f"{description}: not a quadgen model description (needs codegen.prefix, "
                "codegen.real, states, inputs and model_parameters)"
            ) from None
        source = folder / f"{prefix}.c"
        if not source.is_file() or not source.with_suffix(".h").is_file():
            raise QuadgenError(f"{folder}: model.json names prefix {prefix!r}, but {prefix}.c or {prefix}.h is missing")
        batch = batch_source_of(source)
        if batch.is_file() != batch.with_suffix(".h").is_file():
            raise QuadgenError(
                f"{folder}: {batch.name} and {batch.with_suffix('.h').name} come together; one is missing"
            )
        return cls(source, prefix, real, nx, nu, extra_flags, n_params, n_error)

    def _bind(self, name, argtypes, lib=None):
        fn = getattr(self._lib if lib is None else lib, name)
        fn.argtypes = argtypes
        fn.restype = ctypes.c_int
        return fn

    def _simd_sources(self, tmp: str) -> list[Path]:
        """P.c and P_simd.c (with their headers) written into the folder ``tmp``."""
        names, texts, _, _ = self._simd_build
        for name, text in texts.items():
            (Path(tmp) / name).write_bytes(text)
        return [Path(tmp) / n for n in names]

    def _prefetch_simd(self) -> None:
        """P_simd.c's object into the object cache (``prefetch_simd``); P.c's is the plant
        library's.  A failure is left for :meth:`_load_simd` to report."""
        _, _, extra_flags, own_flags = self._simd_build
        try:
            with tempfile.TemporaryDirectory(prefix="quadgen-simd-") as tmp:
                compile_objects(self._simd_sources(tmp)[1:], extra_flags, own_flags, self.optimization)
        except (OSError, QuadgenError):
            pass

    def _load_simd(self) -> None:
        """Compile (into the cache) and load P_simd.c's library, once, and bind its functions."""
        if self._simd_build is None or "simd_path" in self._raw:
            return
        if self._simd_prefetch is not None:
            self._simd_prefetch.join()
        _, _, extra_flags, own_flags = self._simd_build
        with tempfile.TemporaryDirectory(prefix="quadgen-simd-") as tmp:
            self.simd_library_path = build_shared_library(
                self._simd_sources(tmp), extra_flags, own_flags, self.optimization
            )
        lib = ctypes.CDLL(str(self.simd_library_path))
        for name, argtypes in self._simd_signatures.items():
            self._raw[name] = self._bind(f"{self.prefix}_{name}", argtypes, lib)
        self._simd_lib = lib

    @property
    def last_batch_path(self) -> str | None:
        """The path of this thread's last batch call (:meth:`simulate_batch`, and the SoA
        batches): "avx2", "scalar" or "batch"; None before the first.  Kept per thread, so that
        threads that share a CModel each read the path of their own call."""
        return getattr(self._batch_path, "name", None)

    def _in(self, a, size: int, what: str) -> np.ndarray:
        arr = np.ascontiguousarray(a, dtype=self.dtype)
        if arr.size != size:
            raise ValueError(f"{what} has {arr.size} elements, expected {size}")
        return arr

    def _p(self, arr):
        return arr.ctypes.data_as(self._ptr)

    def _check(self, status: int, name: str) -> None:
        if status != 0:
            raise QuadgenError(f"{self.prefix}_{name}: {error_text(self.prefix, status)}")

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
            raise NonFiniteState(
                f"step: the new state is not finite ({self._nonfinite_names(out)} NaN or infinite) "
                f"over dt = {dt:g} s: x or u holds a NaN or infinity, or the step diverged "
                "(see P_MAX_STABLE_DT in the header)",
                states=out,
            )
        self._check(status, "step")
        return out

    def jacobian(self, x, u) -> tuple[np.ndarray, np.ndarray]:
        """(A (nx, nx), B (nx, nu)) at (x, u)."""
        x, u = self._in(x, self.nx, "x"), self._in(u, self.nu, "u")
        A = np.empty((self.nx, self.nx), self.dtype)
        B = np.empty((self.nx, self.nu), self.dtype)
        self._check(self._jacobian(self._p(x), self._p(u), self._p(A), self._p(B)), "jacobian")
        return A, B

    def state_error(self, x, x_ref) -> np.ndarray:
        """e = x (-) x_ref (P_state_error), the error state the linearisation and K act on (ne,)."""
        x, x_ref = self._in(x, self.nx, "x"), self._in(x_ref, self.nx, "x_ref")
        e = np.empty(self.ne, self.dtype)
        self._check(self._state_error(self._p(x), self._p(x_ref), self._p(e)), "state_error")
        return e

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
                step=k,
                states=out[: k + 1].copy(),
            )
        self._check(status, "simulate")
        return out

    # --- runtime parameters (P_params) ---------------------------------------------------------
    @property
    def params_default(self) -> np.ndarray:
        """P_params_default as an (np,) array in ``model.parameters`` order (a copy)."""
        self._need_params()
        return self._params_default.copy()

    def _need_params(self) -> None:
        if self.n_params is None:
            raise QuadgenError(
                "this CModel was made without n_params, so its _p and batch functions are not "
                "bound; use CModel.from_folder or compile_functions / compile_model"
            )

    def _params(self, p, n: int | None = None) -> np.ndarray:
        """p as a C-contiguous array of P_real: (np,) for one set, (n, np) for a batch."""
        self._need_params()
        shape = (self.n_params,) if n is None else (n, self.n_params)
        arr = np.ascontiguousarray(p, dtype=self.dtype)
        if arr.shape != shape and not (n is None and arr.size == self.n_params):
            raise ValueError(f"parameters have shape {arr.shape}, expected {shape} (model.parameters order)")
        return arr.reshape(shape)

    def _check_p(self, status: int, name: str) -> None:
        if status == STATUS_PARAMS:
            raise QuadgenError(
                f"{name}: the parameters fail {self.prefix}_params_check (a non-finite value, a mass, inertia "
                "or length <= 0, or inertias that break the triangle inequality); see "
                "check_parameter_vector for the rule by name"
            )
        self._check(status, name)

    def params_check(self, p) -> int:
        """The return code of P_params_check on p (np,): 0 (P_OK) or 5 (P_ERR_PARAMS)."""
        p = self._params(p)
        return int(self._raw["params_check"](self._p(p)))

    def dynamics_p(self, x, u, p) -> np.ndarray:
        """xdot = f(x, u, p); p (np,) in ``model.parameters`` order, SI units."""
        x, u, p = self._in(x, self.nx, "x"), self._in(u, self.nu, "u"), self._params(p)
        out = np.empty(self.nx, self.dtype)
        self._check_p(self._raw["dynamics_p"](self._p(x), self._p(u), self._p(p), self._p(out)), "dynamics_p")
        return out

    def step_p(self, x, u, dt: float, p) -> np.ndarray:
        """x_next after one RK4 call over dt [s] at the parameters p."""
        x, u, p = self._in(x, self.nx, "x"), self._in(u, self.nu, "u"), self._params(p)
        out = np.empty(self.nx, self.dtype)
        status = self._raw["step_p"](self._p(x), self._p(u), dt, self._p(p), self._p(out))
        if status == STATUS_NONFINITE:
            raise NonFiniteState(f"step_p: the new state is not finite ({self._nonfinite_names(out)})", states=out)
        self._check_p(status, "step_p")
        return out

    def jacobian_p(self, x, u, p) -> tuple[np.ndarray, np.ndarray]:
        """(A (nx, nx), B (nx, nu)) at (x, u) and the parameters p."""
        x, u, p = self._in(x, self.nx, "x"), self._in(u, self.nu, "u"), self._params(p)
        A = np.empty((self.nx, self.nx), self.dtype)
        B = np.empty((self.nx, self.nu), self.dtype)
        self._check_p(self._raw["jacobian_p"](self._p(x), self._p(u), self._p(p), self._p(A), self._p(B)), "jacobian_p")
        return A, B

    def jacobian_params(self, x, u, p) -> np.ndarray:
        """d xdot / d p, shape (nx, np), columns in ``model.parameters`` order."""
        x, u, p = self._in(x, self.nx, "x"), self._in(u, self.nu, "u"), self._params(p)
        out = np.empty((self.nx, self.n_params), self.dtype)
        self._check_p(self._raw["jacobian_params"](self._p(x), self._p(u), self._p(p), self._p(out)), "jacobian_params")
        return out

    def simulate_p(self, x0, u, dt: float, p) -> np.ndarray:
        """As :meth:`simulate`, at the parameters p."""
        x0, p = self._in(x0, self.nx, "x0"), self._params(p)
        u = np.ascontiguousarray(np.atleast_2d(u), dtype=self.dtype)
        if u.ndim != 2 or u.shape[1] != self.nu:
            raise ValueError(f"u must have shape (n_steps, {self.nu}), not {u.shape}")
        out = np.empty((u.shape[0] + 1, self.nx), self.dtype)
        status = self._raw["simulate_p"](self._p(x0), self._p(u), u.shape[0], dt, self._p(p), self._p(out))
        if status == STATUS_NONFINITE:
            k = int(np.flatnonzero(~np.all(np.isfinite(out[1:]), axis=1))[0])
            raise NonFiniteState(
                f"simulate_p: step {k} gave a non-finite state; rows 0..{k} are valid (in .states)",
                step=k,
                states=out[: k + 1].copy(),
            )
        self._check_p(status, "simulate_p")
        return out

    # --- batches ---------------------------------------------------------------------------------
    def _batch(self, name: str, n: int, threads: int | None, call) -> np.ndarray:
        """Run ``call(start, stop, status)`` on contiguous slices of the n trajectories, one per
        thread (ctypes releases the GIL during the C call); returns the status array."""
        status = np.full(n, BATCH_DONE, dtype=np.intc)
        workers = max(1, min(int(threads or default_threads()), n or 1))
        bounds = np.linspace(0, n, workers + 1).astype(int)
        slices = [(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:]) if b > a]
        if len(slices) <= 1:
            codes = [call(0, n, status)]
        else:
            with ThreadPoolExecutor(max_workers=len(slices)) as pool:
                codes = list(pool.map(lambda ab: call(ab[0], ab[1], status[ab[0] : ab[1]]), slices))
        for code in codes:
            self._check_p(code, name)
        return status

    def _batch_function(self, name: str):
        self._need_params()
        if name in self._simd_signatures:
            self._load_simd()
        if name not in self._raw:
            raise QuadgenError(
                f"{self.prefix}_{name} is in {self.prefix}_batch.c, which was not compiled into this "
                "library (it is not beside the source); `quadgen build` writes it"
            )
        return self._raw[name]

    @staticmethod
    def _blank_after_stop(states: np.ndarray, status: np.ndarray) -> None:
        """Rows the C did not write (after row k + 1 of a stopped trajectory) become NaN."""
        for i in np.flatnonzero(status >= 0):
            states[i, status[i] + 2 :] = np.nan

    def _batch_params(self, params, n: int):
        if params is None:
            return None
        return self._params(params, n)

    @property
    def simd_path(self) -> str:
        """The path ``simulate_batch`` takes by default: "avx2" (P_simd.c's vector kernel, where
        it is compiled in and the CPU has AVX2 and FMA), "scalar" (P_simd.c without it: P_step_p
        per vehicle) or "batch" (no P_simd.c: P_simulate_batch of P_batch.c)."""
        self._need_params()
        self._load_simd()
        if "simd_path" not in self._raw:
            return "batch"
        return SIMD_PATH_NAMES[int(self._raw["simd_path"]())]

    def simulate_batch(self, x0s, us, dt: float, params=None, threads: int | None = None, path: str = "auto"):
        """n open-loop runs, split across threads: P_simulate_batch_soa of P_simd.c, on its AVX2
        kernel where the CPU runs it, else on its scalar path (P_step_p per vehicle, which equals
        P_simulate_batch of P_batch.c bit for bit); P_simulate_batch itself without P_simd.c.

        Parameters
        ----------
        x0s : (n, nx) array
            Initial states.
        us : (n, n_steps, nu) array
            Inputs, ``us[i, k]`` held over step k of run i.
        dt : float
            Step [s] (P_SUBSTEPS RK4 sub-steps each, as ``step``).
        params : (n, np) array, optional
            Each run's parameters in ``model.parameters`` order, SI units; None for
            P_params_default for all.
        threads : int, optional
            Threads (default: the cores of this process).  The results do not depend on it.
        path : str
            "auto" (:attr:`simd_path`), "avx2" (the vector kernel: within 1e-12 relative of the
            scalar paths after 1,000 steps; QuadgenError where it cannot run), "scalar"
            (P_simd.c's scalar path, P_step_p per vehicle) or "batch" (P_simulate_batch, the
            state as rows of vehicles); the last two are the same bit for bit.  The path taken
            is in :attr:`last_batch_path` afterwards.

        Returns
        -------
        states : (n, n_steps + 1, nx) array
            x0 first.  A run that turned non-finite at step k keeps rows 0..k + 1; its later
            rows are NaN.
        status : (n,) int array
            -1 (P_BATCH_DONE) for a finite run, else the step k of the first non-finite state.
        """
        x0s = np.ascontiguousarray(np.atleast_2d(x0s), dtype=self.dtype)
        n = x0s.shape[0]
        us = np.ascontiguousarray(us, dtype=self.dtype)
        if x0s.shape != (n, self.nx) or us.ndim != 3 or us.shape[0] != n or us.shape[2] != self.nu:
            raise ValueError(f"x0s must be (n, {self.nx}) and us (n, n_steps, {self.nu}); got {x0s.shape}, {us.shape}")
        chosen = self._chosen_path(path)
        p = self._batch_params(params, n)
        if chosen == "batch":
            states, status = self._simulate_batch_rows(x0s, us, dt, p, threads)
        else:
            x_soa = aligned_empty((self.nx, n), self.dtype)
            x_soa[...] = x0s.T
            u_soa = aligned_empty((us.shape[1], self.nu, n), self.dtype)
            u_soa[...] = us.transpose(1, 2, 0)
            out = self.simulate_batch_soa(x_soa, u_soa, dt, p, threads, chosen)
            states = np.ascontiguousarray(out[0].transpose(2, 0, 1))
            status = out[1]
        self._blank_after_stop(states, status)
        self._batch_path.name = chosen
        return states, status

    def _chosen_path(self, path: str) -> str:
        if path not in SIMD_PATHS and path not in ("auto", "batch"):
            raise ValueError(f"path must be 'auto', 'avx2', 'scalar' or 'batch', not {path!r}")
        available = self.simd_path
        if path == "auto":
            return available
        if path != "batch" and available == "batch":
            raise QuadgenError(f"path {path!r}: {self.prefix}_simd.c was not compiled into this library")
        if path == "avx2" and available != "avx2":
            raise QuadgenError(
                f"path 'avx2': {self.prefix}_simd.c's vector kernel cannot run here (a float build, "
                "a compiler without GNU C attributes for x86-64, or a CPU without AVX2 and FMA)"
            )
        return path

    def simulate_batch_soa(
        self, x0, u, dt: float, params=None, threads: int | None = None, path: str = "auto", out=None
    ):
        """P_simulate_batch_soa on structure-of-arrays data, split across threads (each a range
        of columns, ld = n): x0 (nx, n), u (n_steps, nu, n), params (n, np) or None; path
        "auto", "avx2" or "scalar"; ``out`` an array to write the states into (C-contiguous,
        (n_steps + 1, nx, n), of the build's real type), else a new one.  Returns (states, status
        (n,)); the rows a stopped vehicle's column does not get are left as they were.  Sets
        :attr:`last_batch_path`."""
        x0 = np.ascontiguousarray(x0, dtype=self.dtype)
        u = np.ascontiguousarray(u, dtype=self.dtype)
        if x0.ndim != 2 or x0.shape[0] != self.nx or u.ndim != 3 or u.shape[1:] != (self.nu, x0.shape[1]):
            raise ValueError(f"x0 must be ({self.nx}, n) and u (n_steps, {self.nu}, n); got {x0.shape}, {u.shape}")
        chosen = self._chosen_path(path)
        if chosen == "batch":
            raise ValueError("simulate_batch_soa runs P_simd.c: path 'auto', 'avx2' or 'scalar'")
        n, steps = x0.shape[1], u.shape[0]
        p = self._batch_params(params, n)
        shape = (steps + 1, self.nx, n)
        if out is None:
            states = aligned_empty(shape, self.dtype)
        elif out.shape != shape or out.dtype != self.dtype or not out.flags.c_contiguous:
            raise ValueError(f"out must be a C-contiguous {np.dtype(self.dtype).name} array of shape {shape}")
        else:
            states = out
        fn = self._batch_function("simulate_batch_soa")
        code = SIMD_PATHS[chosen]

        def call(a, b, status):
            return fn(
                b - a,
                n,
                self._column(x0, a),
                self._column(u, a),
                steps,
                dt,
                None if p is None else self._p(p[a:b]),
                code,
                self._column(states, a),
                status.ctypes.data_as(ctypes.POINTER(ctypes.c_int)),
            )

        status = self._batch("simulate_batch_soa", n, threads, call)
        self._batch_path.name = chosen
        return states, status

    def step_batch_soa(self, x, u, dt: float, params=None, path: str = "auto"):
        """P_step_batch_soa: one RK4 step of dt [s] for each column of x (nx, n) under u (nu, n);
        returns (x_next (nx, n), status (n,): -1, or 0 where the column is not finite)."""
        x = np.ascontiguousarray(x, dtype=self.dtype)
        u = np.ascontiguousarray(u, dtype=self.dtype)
        if x.ndim != 2 or x.shape[0] != self.nx or u.shape != (self.nu, x.shape[1]):
            raise ValueError(f"x must be ({self.nx}, n) and u ({self.nu}, n); got {x.shape}, {u.shape}")
        chosen = self._chosen_path(path)
        if chosen == "batch":
            raise ValueError("step_batch_soa runs P_simd.c: path 'auto', 'avx2' or 'scalar'")
        n = x.shape[1]
        p = self._batch_params(params, n)
        out = np.empty_like(x)
        status = np.full(n, BATCH_DONE, dtype=np.intc)
        fn = self._batch_function("step_batch_soa")
        code = fn(
            n,
            n,
            self._p(x),
            self._p(u),
            dt,
            None if p is None else self._p(p),
            SIMD_PATHS[chosen],
            self._p(out),
            status.ctypes.data_as(ctypes.POINTER(ctypes.c_int)),
        )
        self._check_p(code, "step_batch_soa")
        self._batch_path.name = chosen
        return out, status

    def _column(self, arr: np.ndarray, a: int):
        """A pointer to column a of the first row of an SoA array (its last axis: the vehicles)."""
        return ctypes.cast(arr.ctypes.data + a * arr.itemsize, self._ptr)

    def _simulate_batch_rows(self, x0s, us, dt: float, p, threads):
        """P_simulate_batch of P_batch.c: (n, n_steps + 1, nx) states, (n,) status."""
        n, steps = x0s.shape[0], us.shape[1]
        states = np.empty((n, steps + 1, self.nx), self.dtype)
        fn = self._batch_function("simulate_batch")

        def call(a, b, status):
            return fn(
                b - a,
                self._p(x0s[a:b]),
                self._p(us[a:b]),
                steps,
                dt,
                None if p is None else self._p(p[a:b]),
                self._p(states[a:b]),
                status.ctypes.data_as(ctypes.POINTER(ctypes.c_int)),
            )

        return states, self._batch("simulate_batch", n, threads, call)

    def simulate_feedback(
        self,
        x0s,
        K,
        x_ref,
        u_ref,
        u_min,
        u_max,
        dt: float,
        n_sub: int,
        n_periods: int,
        params=None,
        threads: int | None = None,
    ):
        """n closed-loop runs (P_simulate_feedback), split across threads.

        u = clip(u_ref - K e, u_min, u_max), e = x (-) x_ref (:meth:`state_error`; x - x_ref in the
        Euler forms), at each control instant, held over ``n_sub`` RK4 steps of ``dt`` [s];
        ``n_periods`` control periods.

        Parameters
        ----------
        x0s : (n, nx) array;  K : (nu, ne);  x_ref : (nx,);  u_ref, u_min, u_max : (nu,)
        params : (n, np) array, optional
            As for :meth:`simulate_batch`.

        Returns
        -------
        states : (n, n_periods + 1, nx) array
            The state at each control instant, x0 first; NaN after a run's stop.
        status : (n,) int array
            -1 for a finite run, else the control period k in which the state first turned
            non-finite (its end state, row k + 1, is the first non-finite row).
        """
        x0s = np.ascontiguousarray(np.atleast_2d(x0s), dtype=self.dtype)
        n = x0s.shape[0]
        if x0s.shape != (n, self.nx):
            raise ValueError(f"x0s must be (n, {self.nx}), not {x0s.shape}")
        K = np.ascontiguousarray(K, dtype=self.dtype)
        if K.shape != (self.nu, self.ne):
            raise ValueError(f"K must be ({self.nu}, {self.ne}) (row-major, u = -K e), not {K.shape}")
        x_ref = self._in(x_ref, self.nx, "x_ref")
        u_ref, u_min, u_max = (
            self._in(a, self.nu, name) for a, name in ((u_ref, "u_ref"), (u_min, "u_min"), (u_max, "u_max"))
        )
        p = self._batch_params(params, n)
        states = np.empty((n, int(n_periods) + 1, self.nx), self.dtype)
        fn = self._batch_function("simulate_feedback")

        def call(a, b, status):
            return fn(
                b - a,
                self._p(x0s[a:b]),
                None if p is None else self._p(p[a:b]),
                int(n_periods),
                int(n_sub),
                dt,
                self._p(K),
                self._p(x_ref),
                self._p(u_ref),
                self._p(u_min),
                self._p(u_max),
                self._p(states[a:b]),
                status.ctypes.data_as(ctypes.POINTER(ctypes.c_int)),
            )

        status = self._batch("simulate_feedback", n, threads, call)
        self._blank_after_stop(states, status)
        return states, status

    def raw(self, name: str):
        """The ctypes function ``P_<name>`` itself (for argument-check tests)."""
        if name in self._simd_signatures:
            self._load_simd()
        return self._raw[name]
