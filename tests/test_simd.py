"""The structure-of-arrays batches of P_simd.c: P_simulate_batch_soa and P_step_batch_soa.

The AVX2 kernel evaluates the graphs of the ``_p`` forms four vehicles at a time, with glibc's
vector sin and cos (libmvec, within 4 ulp of libm's) in place of libm's, a division by a
parameter as a product with its reciprocal (computed once per block), and FMA contraction; the
RK4 update is the scalar path's (codegen/templates/rk4.j2).  So it is not bit-identical to the
scalar batch, and the tolerance is the issue's: after 1,000 RK4 steps, for every state s,

    max over vehicles and steps of |x_simd - x_scalar| / max(1, |x_scalar|) <= 1e-12

(a difference of 1e-12 of the state where it is above 1 in magnitude, absolute below).  The
scalar path of P_simd.c calls P_step_p per vehicle and step, so it equals P_simulate_batch of
P_batch.c bit for bit.
"""

import ctypes
import math
import subprocess

import numpy as np
import pytest

from helpers import ALL_CONFIGURATIONS, REPRESENTATIVE_CONFIGURATION, sweep
from quadgen.codegen.build import VERIFY_DT_NO_TRIM, scaled_parameters, verify_dt
from quadgen.codegen.c_runtime import BATCH_DONE, STATUS_SIMD_PATH, WARNING_FLAGS, simd_flags
from quadgen.codegen.linearize import linearize
from quadgen.codegen.options import codegen_options
from quadgen.codegen.trim import limit_violation, solve_trim
from quadgen.model.errors import QuadgenError
from quadgen.sims.bench_simd import cpu_info

SIMD_RTOL = 1e-12  # the norm of the module docstring, after SWEEP_STEPS steps


HAS_AVX2_FMA = {"avx2", "fma"} <= cpu_info()[1]  # where the kernel runs (x86-64 Linux)
needs_avx2 = pytest.mark.skipif(not HAS_AVX2_FMA, reason="this CPU has no AVX2 and FMA: no vector kernel to test")
SWEEP_STEPS = 1_000
SWEEP_VEHICLES = 6  # one block, not a multiple of the vector width (4): the loop's remainder runs too


def relative_difference(got: np.ndarray, want: np.ndarray) -> np.ndarray:
    """Per state (last axis): max |got - want| / max(1, |want|) over every other axis."""
    axes = tuple(range(got.ndim - 1))
    return np.max(np.abs(got - want) / np.maximum(1.0, np.abs(want)), axis=axes)


def _vehicles(fns, trim, n: int, steps: int, seed: int = 5):
    """n vehicles around the trim: each state perturbed (angles and rates by 0.2 rad, rad/s;
    the quaternion renormalised), each input within 1 % of the trim at every step, each
    parameter within 5 % of the file's value (the triangle inequality of the inertias holds)."""
    model = fns.model
    rng = np.random.default_rng(seed)
    x0 = np.tile(trim.x, (n, 1)) + rng.uniform(-0.2, 0.2, (n, model.nx))
    for i in model.mode_state_indices:  # rotor speeds, currents: relative, as the build's points
        x0[:, i] = trim.x[i] * rng.uniform(0.98, 1.02, n)
    from quadgen.model.signals import SignalKind

    quaternion = list(model.state_indices(SignalKind.ATTITUDE_QUATERNION))
    if quaternion:
        x0[:, quaternion] /= np.linalg.norm(x0[:, quaternion], axis=1, keepdims=True)
    us = np.tile(trim.u, (n, steps, 1)) * rng.uniform(0.99, 1.01, (n, steps, model.nu))
    us = np.array([model.mode.realisable_inputs(model, u_i, trim.rotors[0].speed, rng) for u_i in us])
    # each vehicle's own parameters, within 2 % (a fraction, thrust_model_factor, kept at most 1)
    params = scaled_parameters(model, fns.default_parameters, rng.uniform(0.98, 1.02, (n, len(fns.default_parameters))))
    return x0, us, params


def _step(fns, trim) -> float:
    """dt [s]: 1 ms, or half the RK4 limit of a P_step call below it (the build's verify_dt)."""
    substeps = codegen_options(fns.model.params).substeps
    if limit_violation(fns.model.params, trim):
        return VERIFY_DT_NO_TRIM
    return min(1e-3, verify_dt(linearize(fns, trim), substeps))


@pytest.fixture(scope="module")
def paper(compiled):
    fns, c = compiled(**REPRESENTATIVE_CONFIGURATION[0])
    return fns, c, solve_trim(fns)


@pytest.mark.parametrize("config", sweep(ALL_CONFIGURATIONS, covering=REPRESENTATIVE_CONFIGURATION))
def test_avx2_within_1e_12_of_the_scalar_batch_after_1000_steps(config, compiled):
    fns, c = compiled(**config)
    if not HAS_AVX2_FMA:
        pytest.skip("this CPU has no AVX2 and FMA: P_simd.c takes its scalar path (tested below)")
    assert c.simd_path == "avx2", "this machine has AVX2 and FMA; the double build must take the vector kernel"
    trim = solve_trim(fns)
    x0, us, params = _vehicles(fns, trim, SWEEP_VEHICLES, SWEEP_STEPS)
    dt = _step(fns, trim)
    want, want_status = c.simulate_batch(x0, us, dt, params, threads=1, path="batch")
    got, status = c.simulate_batch(x0, us, dt, params, threads=1)
    assert c.last_batch_path == "avx2"
    assert list(want_status) == [BATCH_DONE] * SWEEP_VEHICLES and list(status) == list(want_status)
    worst = relative_difference(got, want)
    assert np.all(worst <= SIMD_RTOL), dict(zip((s.name for s in fns.model.states), worst))
    assert np.max(np.abs(want[:, -1] - want[:, 0])) > 1e-3  # the vehicles moved
    # The scalar path of P_simd.c is P_simulate_batch's arithmetic, bit for bit.
    scalar, scalar_status = c.simulate_batch(x0, us, dt, params, threads=1, path="scalar")
    assert c.last_batch_path == "scalar"
    np.testing.assert_array_equal(scalar, want)
    np.testing.assert_array_equal(scalar_status, want_status)


@pytest.mark.parametrize("n", [1, 3, 5, 4097])
@needs_avx2
def test_any_number_of_vehicles(paper, n):
    """Blocks of 32 vehicles, lanes of 4: n = 1, 3, 5 leave a partial vector, 4097 a block of one."""
    fns, c, trim = paper
    steps = 20
    x0, us, params = _vehicles(fns, trim, n, steps, seed=n)
    want, _ = c.simulate_batch(x0, us, 1e-3, params, threads=1, path="batch")
    got, status = c.simulate_batch(x0, us, 1e-3, params, threads=2, path="avx2")
    assert list(status) == [BATCH_DONE] * n
    assert np.all(relative_difference(got, want) <= SIMD_RTOL)
    again, _ = c.simulate_batch(x0, us, 1e-3, params, threads=1, path="avx2")
    np.testing.assert_array_equal(again, got)  # the threads (ranges of columns) do not change it
    alone, _ = c.simulate_batch(x0[-1:], us[-1:], 1e-3, params[-1:], threads=1, path="avx2")
    np.testing.assert_array_equal(alone[0], got[-1])  # nor where a vehicle sits in its block


@pytest.mark.parametrize("path", [pytest.param("avx2", marks=needs_avx2), "scalar"])
def test_a_non_finite_vehicle_stops_and_the_others_go_on(paper, path):
    """As P_simulate_batch: a NaN input over step 7 stops vehicle 1 at 7 (rows 0..7 valid, row 8
    not finite, later rows not written), an infinite start stops vehicle 3 at 0; the rest of its
    block of vehicles goes on as in the scalar batch."""
    fns, c, trim = paper
    x0, us, params = _vehicles(fns, trim, 6, 30)
    us[1, 7, 2] = np.nan
    x0[3, 0] = np.inf
    want, want_status = c.simulate_batch(x0, us, 1e-3, params, threads=1, path="batch")
    got, status = c.simulate_batch(x0, us, 1e-3, params, threads=1, path=path)
    assert list(want_status) == [BATCH_DONE, 7, BATCH_DONE, 0, BATCH_DONE, BATCH_DONE]
    np.testing.assert_array_equal(status, want_status)
    assert np.all(np.isfinite(got[1, :8])) and not np.all(np.isfinite(got[1, 8]))
    assert np.all(np.isnan(got[1, 9:])) and np.all(np.isnan(got[3, 2:]))
    finite = [0, 2, 4, 5]
    assert np.all(relative_difference(got[finite], want[finite]) <= SIMD_RTOL)
    assert np.all(relative_difference(got[1, :8], want[1, :8]) <= SIMD_RTOL)


@needs_avx2
def test_step_batch_soa_is_one_step_of_the_rollout(paper):
    fns, c, trim = paper
    x0, us, params = _vehicles(fns, trim, 7, 1)
    x_soa, u_soa = np.ascontiguousarray(x0.T), np.ascontiguousarray(us[:, 0].T)
    rows, _ = c.simulate_batch_soa(x_soa, us.transpose(1, 2, 0), 1e-3, params, path="avx2")
    x_next, status = c.step_batch_soa(x_soa, u_soa, 1e-3, params, path="avx2")
    np.testing.assert_array_equal(x_next, rows[1])
    assert list(status) == [BATCH_DONE] * 7
    scalar, _ = c.step_batch_soa(x_soa, u_soa, 1e-3, params, path="scalar")
    for i in range(7):
        np.testing.assert_array_equal(scalar[:, i], c.step_p(x0[i], us[i, 0], 1e-3, params[i]))
    u_soa[2, 4] = np.inf
    _, status = c.step_batch_soa(x_soa, u_soa, 1e-3, params, path="avx2")
    assert list(status) == [BATCH_DONE] * 4 + [0] + [BATCH_DONE] * 2


def test_argument_errors_and_the_path_code(paper):
    fns, c, trim = paper
    fn = c.raw("simulate_batch_soa")
    x0 = np.ascontiguousarray(np.tile(trim.x, (4, 1)).T)
    u = np.ascontiguousarray(np.tile(trim.u, (2, 4, 1)).transpose(0, 2, 1))
    out = np.zeros((3, fns.model.nx, 4))
    status = np.zeros(4, dtype=np.intc)

    def call(n, ld, path, dt=1e-3):
        return fn(
            n, ld, c._p(x0), c._p(u), 2, dt, None, path, c._p(out), status.ctypes.data_as(ctypes.POINTER(ctypes.c_int))
        )

    assert call(4, 4, 0) == 0 and list(status) == [BATCH_DONE] * 4
    assert call(4, 3, 0) == 3  # ld < n: P_ERR_N_STEPS
    assert call(4, 4, 7) == STATUS_SIMD_PATH
    assert call(4, 4, 0, dt=math.nan) == 2
    with pytest.raises(ValueError, match="path must be"):
        c.simulate_batch(x0.T, np.tile(trim.u, (4, 2, 1)), 1e-3, path="sse")


def test_float_builds_take_the_scalar_path(compiled):
    """The vector kernel is compiled in double builds only: a float build's P_simd.c has the
    scalar path alone, says so, and refuses the AVX2 path."""
    fns, c = compiled(**REPRESENTATIVE_CONFIGURATION[0], real="float")
    assert c.simd_path == "scalar"
    trim = solve_trim(fns)
    x0, us, params = _vehicles(fns, trim, 5, 20)
    got, status = c.simulate_batch(x0, us, 1e-3, params)
    assert c.last_batch_path == "scalar" and list(status) == [BATCH_DONE] * 5
    want, _ = c.simulate_batch(x0, us, 1e-3, params, path="batch")
    np.testing.assert_array_equal(got, want)
    with pytest.raises(QuadgenError, match="cannot run here"):
        c.simulate_batch(x0, us, 1e-3, params, path="avx2")


def _undefined(library) -> set[str]:
    out = subprocess.run(["nm", "-D", "--undefined-only", str(library)], capture_output=True, text=True, check=True)
    return {line.split()[-1].split("@")[0] for line in out.stdout.splitlines() if line.strip()}


@needs_avx2
def test_the_library_calls_libmvec(paper):
    """The AVX2 kernel calls the 4-lane vector sin and cos of libmvec (not a scalar sincos); the
    plant's own library (P.c, P_batch.c), built without P_simd.c until a batch needs it, does not."""
    _, c, _ = paper
    assert c.simd_path == "avx2"  # loads P_simd.c's library
    assert {"_ZGVdN4v_sin", "_ZGVdN4v_cos"} <= _undefined(c.simd_library_path)
    assert not {"_ZGVdN4v_sin", "_ZGVdN4v_cos"} & _undefined(c.library_path)


@pytest.mark.slow
@needs_avx2
def test_clang_compiles_the_file_warning_free_and_vectorises_it(paper, tmp_path):
    """clang compiles P_simd.c under the strict warnings with its own flags (-fveclib=libmvec),
    and its AVX2 function calls the same vector sin and cos."""
    fns, _, _ = paper
    from quadgen.codegen.c_code import generate_c

    sources = generate_c(fns, None, None, "not needed here")
    sources.write(tmp_path)

    obj = tmp_path / "simd.o"
    subprocess.run(
        ["clang", *WARNING_FLAGS, "-O3", *simd_flags("quadrotor", "clang"), "-c", str(tmp_path / "quadrotor_simd.c")]
        + ["-o", str(obj)],
        check=True,
        capture_output=True,
        text=True,
    )
    symbols = subprocess.run(["nm", str(obj)], capture_output=True, text=True, check=True).stdout
    assert "_ZGVdN4v_sin" in symbols and "_ZGVdN4v_cos" in symbols


@needs_avx2
def test_bench_rows_compare_the_two_batches_measured_in_the_same_run(paper):
    """quadgen bench's SIMD rows (sims/bench_simd.py) on a small workload: the scalar and SIMD
    rates, their ratio as printed, the agreement, the 2-thread row and both targets, with the CPU."""
    import re

    from quadgen.sims.bench_simd import cpu_description, simd_batch_rows
    from quadgen.sims.benchmark import BenchReport

    fns, c, trim = paper
    report = BenchReport()
    simd_batch_rows(report, fns, trim, c, n=64, steps=10)
    scalar, simd, scalar_two, two = report.rows
    assert scalar.name.startswith("C scalar batch") and simd.name.startswith("C SIMD batch")
    assert "2 threads" in two.name and "2 threads" in scalar_two.name
    ratio = float(re.fullmatch(r"([0-9.]+) x the scalar batch", simd.ratio).group(1))
    assert abs(ratio - simd.value / scalar.value) <= 0.006
    assert float(re.search(r"within ([0-9.e+-]+) relative", simd.note).group(1)) <= SIMD_RTOL
    assert cpu_description() in scalar.note and "avx2" in cpu_description()
    assert [name for name, _, _ in report.checks] == [
        "SIMD batch >= 2.5 x the scalar batch per core (AVX2)",
        "SIMD batch scales >= 1.8 x from 1 to 2 threads",
    ]


@pytest.mark.slow
@needs_avx2
def test_openmp_blocks_and_a_build_without_the_kernel(paper, tmp_path):
    """Compiled with -fopenmp, P_simd.c runs its blocks on OpenMP threads with the same result
    (one block per iteration); compiled with -DQUADROTOR_SIMD_NO_AVX2 (as a compiler without the
    GNU C target attribute would), it has the scalar path only, P_simulate_batch bit for bit."""
    from quadgen.codegen.c_code import generate_c
    from quadgen.codegen.c_runtime import CModel

    fns, c, trim = paper
    source = generate_c(fns, None, None, "not needed here").write(tmp_path)
    args = ("quadrotor", "double", c.nx, c.nu)
    omp = CModel(source, *args, ("-fopenmp",), n_params=c.n_params)
    plain = CModel(source, *args, ("-DQUADROTOR_SIMD_NO_AVX2",), n_params=c.n_params)
    x0, us, params = _vehicles(fns, trim, 100, 30)
    want, _ = c.simulate_batch(x0, us, 1e-3, params, threads=1)
    got, status = omp.simulate_batch(x0, us, 1e-3, params, threads=1)  # one call: OpenMP splits it
    np.testing.assert_array_equal(got, want)
    assert omp.last_batch_path == "avx2" and list(status) == [BATCH_DONE] * 100
    assert plain.simd_path == "scalar"
    scalar, _ = plain.simulate_batch(x0, us, 1e-3, params)
    np.testing.assert_array_equal(scalar, c.simulate_batch(x0, us, 1e-3, params, path="batch")[0])
    assert not {"_ZGVdN4v_sin", "_ZGVdN4v_cos"} & _undefined(plain.simd_library_path)
