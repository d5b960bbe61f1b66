"""The SIMD batch rows of ``quadgen bench``: P_simd.c's AVX2 kernel against the scalar batch.

Both batches run the same open-loop work: :data:`SIMD_VEHICLES` vehicles, each at its own
parameters (within 5 % of the file's), :data:`SIMD_STEPS` RK4 steps of 1 ms from a tilted,
rotating start, inputs within 1 % of hover at every step.  The scalar batch is
``P_simulate_batch`` of ``P_batch.c`` (the state as rows of vehicles), the SIMD batch
``P_simulate_batch_soa`` of ``P_simd.c`` on its AVX2 path (the state as rows of states), each
called from this thread into an output array allocated once (so that the first touch of its
pages is not timed), every array on a 64-byte boundary, and timed by this thread's CPU time
(``time.thread_time``: the time it waits for a core on a shared machine is not counted).  The timed rounds alternate between them (the machine is shared: each row
is the median of its rounds), and the SIMD batch is also timed on 2 threads (two ranges of
columns, as :meth:`CModel.simulate_batch` splits them) beside the scalar batch on 2 threads (two
ranges of vehicles), both by wall time: on a loaded machine the second shows what a second
thread can give at all.
Every round's result is compared with
the scalar batch's: within 1e-12 relative (tests/test_simd.py).
"""

from __future__ import annotations

import ctypes
import os
import platform
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from quadgen.codegen.c_runtime import aligned_empty

SIMD_VEHICLES = 4_096
SIMD_STEPS = 200
SIMD_ROUNDS = 7
TARGET_SIMD_SPEEDUP = 2.5  # P_simulate_batch_soa (AVX2) against P_simulate_batch, one core each
TARGET_SIMD_SCALING = 1.8  # the SIMD batch from 1 to 2 threads (as the C batch rows)
SIMD_RTOL = 1e-12  # the SIMD batch against the scalar one: per state, max |d| / max(1, |x|)


def cpu_info() -> tuple[str, frozenset[str], int]:
    """(model, flags, cores) of this machine's CPU: the first processor's "model name" and
    "flags" in /proc/cpuinfo (Linux; else the platform module's name and no flags), and the
    cores this process may use."""
    model, flags = platform.processor() or platform.machine(), frozenset()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                key, _, value = line.partition(":")
                if key.strip() == "model name":
                    model = value.strip()
                elif key.strip() == "flags":
                    flags = frozenset(value.split())
                    break
    except OSError:
        pass
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return model, flags, cores


def cpu_description() -> str:
    """The CPU model, its vector flags (AVX2, FMA, AVX-512F) and the cores this process may use:
    "AMD EPYC; avx2 fma; 2 cores"."""
    model, flags, cores = cpu_info()
    vector = " ".join(flag for flag in ("avx2", "fma", "avx512f") if flag in flags) or "no AVX2"
    return f"{model}; {vector}; {cores} cores"


def simd_workload(fns, trim, n: int, steps: int, seed: int = 2):
    """(x0 (n, nx), us (n, steps, nu), params (n, np)) of the module docstring."""
    model = fns.model
    rng = np.random.default_rng(seed)
    x0 = np.tile(trim.x, (n, 1))
    x0[:, :6] += rng.uniform(-0.2, 0.2, (n, 6))
    x0 = np.array([model.with_attitude(x, *rng.uniform(-0.2, 0.2, 2), 0.0) for x in x0])
    x0[:, model.state_index("theta_dot")] = rng.uniform(-0.5, 0.5, n)
    us = np.tile(trim.u, (n, steps, 1)) * rng.uniform(0.99, 1.01, (n, steps, model.nu))
    params = np.tile(fns.default_parameters, (n, 1)) * rng.uniform(0.95, 1.05, (n, len(fns.default_parameters)))
    return x0, us, params


def _aligned_copy(a: np.ndarray) -> np.ndarray:
    """``a`` as a C-contiguous double array on a 64-byte boundary (every array of both batches
    is, so that neither is timed on split loads or stores the other does not have)."""
    out = aligned_empty(a.shape, np.float64)
    out[...] = a
    return out


def simd_batch_rows(report, fns, trim, cmodel, n: int = SIMD_VEHICLES, steps: int = SIMD_STEPS) -> None:
    """Add the rows and targets of the module docstring to ``report`` (a BenchReport);
    ``cmodel`` is the build's :class:`~quadgen.codegen.c_runtime.CModel` (P.c, P_batch.c and
    P_simd.c).  Where the AVX2 kernel cannot run (no AVX2, a float build, no P_simd.c) the rows
    say so, and the target is MISSED with the reason."""
    machine = cpu_description()
    path = cmodel.simd_path
    if path != "avx2":
        report.add("C SIMD batch (P_simulate_batch_soa)", None, "", "", f"no AVX2 path here ({path}); {machine}")
        report.checks.append(
            (
                f"SIMD batch >= {TARGET_SIMD_SPEEDUP:g} x the scalar batch per core (AVX2)",
                False,
                f"not measured: the {path} path is all this build and CPU have ({machine})",
            )
        )
        return
    dt = 1e-3
    x0, us, params = (_aligned_copy(a) for a in simd_workload(fns, trim, n, steps))
    x_soa, u_soa = _aligned_copy(x0.T), _aligned_copy(us.transpose(1, 2, 0))
    rows_out = aligned_empty((n, steps + 1, cmodel.nx), cmodel.dtype)
    soa_out = aligned_empty((steps + 1, cmodel.nx, n), cmodel.dtype)
    status = np.empty(n, dtype=np.intc)
    scalar_batch = cmodel.raw("simulate_batch")
    pointer = cmodel._p

    def scalar_range(a: int, b: int) -> int:
        return scalar_batch(
            b - a,
            pointer(x0[a:b]),
            pointer(us[a:b]),
            steps,
            dt,
            pointer(params[a:b]),
            pointer(rows_out[a:b]),
            status[a:b].ctypes.data_as(ctypes.POINTER(ctypes.c_int)),
        )

    def scalar(threads: int):
        bounds = np.linspace(0, n, threads + 1).astype(int)
        if threads == 1:  # in this thread, whose CPU time is measured
            codes = [scalar_range(0, n)]
        else:
            with ThreadPoolExecutor(max_workers=threads) as pool:
                codes = list(pool.map(scalar_range, bounds[:-1], bounds[1:]))
        if any(codes) or np.any(status != -1):
            raise RuntimeError(f"the scalar batch of the bench failed (codes {codes})")

    def simd(threads: int):
        _, st = cmodel.simulate_batch_soa(x_soa, u_soa, dt, params, threads=threads, path="avx2", out=soa_out)
        if np.any(st != -1):
            raise RuntimeError("the SIMD batch of the bench stopped on a non-finite state")

    runs = {
        "scalar": lambda: scalar(1),
        "simd": lambda: simd(1),
        "scalar2": lambda: scalar(2),
        "simd2": lambda: simd(2),
    }
    for fn in runs.values():  # touch the output pages and warm the caches outside the timing
        fn()
    wall = {name: [] for name in runs}
    cpu = {name: [] for name in runs}
    worst = 0.0
    for _ in range(SIMD_ROUNDS):
        for name, fn in runs.items():
            t0, c0 = time.perf_counter(), time.thread_time()
            fn()
            wall[name].append(time.perf_counter() - t0)
            cpu[name].append(time.thread_time() - c0)
            if name.startswith("simd"):
                got = soa_out.transpose(2, 0, 1)
                worst = max(worst, float(np.max(np.abs(got - rows_out) / np.maximum(1.0, np.abs(rows_out)))))
    # Per core: the CPU time of this thread (the 1-thread runs); across threads: wall time.
    rate = {
        name: n * steps / float(np.median(cpu[name] if name in ("scalar", "simd") else wall[name])) for name in runs
    }
    wall_rate = {name: n * steps / float(np.median(t)) for name, t in wall.items()}
    speedup = rate["simd"] / rate["scalar"]
    scaling, scalar_scaling = (wall_rate[f"{name}2"] / wall_rate[name] for name in ("simd", "scalar"))
    work = f"{n:,} vehicles x {steps:,} steps, median of {SIMD_ROUNDS} interleaved rounds, CPU time"
    report.add(
        "C scalar batch: simulate_batch, 1 thread",
        rate["scalar"],
        "veh-steps/s",
        "1 (baseline)",
        f"{1e9 / rate['scalar']:.1f} ns/veh-step; {work}; {machine}",
    )
    report.add(
        "C SIMD batch: simulate_batch_soa (AVX2), 1 thread",
        rate["simd"],
        "veh-steps/s",
        f"{speedup:.2f} x the scalar batch",
        f"{1e9 / rate['simd']:.1f} ns/veh-step; within {worst:.1e} relative of the scalar batch",
    )
    report.add(
        "C scalar batch: simulate_batch, 2 threads",
        rate["scalar2"],
        "veh-steps/s",
        f"{scalar_scaling:.2f} x 1 thread (wall)",
        f"{1e9 / rate['scalar2']:.1f} ns/veh-step (wall time); the machine's scaling, for the SIMD row below",
    )
    report.add(
        "C SIMD batch: simulate_batch_soa (AVX2), 2 threads",
        rate["simd2"],
        "veh-steps/s",
        f"{scaling:.2f} x 1 thread (wall)",
        f"{1e9 / rate['simd2']:.1f} ns/veh-step (wall time); two ranges of columns",
    )
    report.checks.append(
        (
            f"SIMD batch >= {TARGET_SIMD_SPEEDUP:g} x the scalar batch per core (AVX2)",
            speedup >= TARGET_SIMD_SPEEDUP and worst <= SIMD_RTOL,
            f"{speedup:.2f} x, {rate['simd']:,.0f} vs {rate['scalar']:,.0f} veh-steps/s, "
            f"within {worst:.1e} relative; {machine}",
        )
    )
    report.checks.append(
        (
            f"SIMD batch scales >= {TARGET_SIMD_SCALING:g} x from 1 to 2 threads",
            scaling >= TARGET_SIMD_SCALING,
            f"{scaling:.2f} x; the scalar batch {scalar_scaling:.2f} x in the same rounds",
        )
    )
