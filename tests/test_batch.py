"""Batched rollouts in the generated C: P_simulate_batch and P_simulate_feedback.

Each trajectory of a batch runs the operations of P_simulate_p (or the closed loop) on its own,
so a batch equals the single-trajectory calls bit for bit, whatever the threads (Python
threads or OpenMP).  The closed loop equals the CasADi ``map`` backend of the Monte Carlo study
bit for bit in double: the same RK4 on the same graph (dynamics_p), K e (e = x - x_ref, or the
error state of P_state_error in the quaternion form) summed in the
order of the error-state index as CasADi's mtimes sums it, and fmin/fmax for the clip.
"""

import math

import numpy as np
import pytest

from quadgen.codegen.c_runtime import BATCH_DONE, CModel
from quadgen.codegen.compiled import compile_functions
from quadgen.codegen.linearize import linearize
from quadgen.codegen.trim import solve_trim
from quadgen.model.errors import QuadgenError
from quadgen.sims import montecarlo as mc


@pytest.fixture(scope="module")
def design(paper_params):
    return mc.nominal_design(paper_params, 0.01)


@pytest.fixture(scope="module")
def cmodel(design):
    fns = design.functions
    trim = solve_trim(fns)
    return compile_functions(fns, trim, linearize(fns, trim))


@pytest.fixture(scope="module")
def quaternion_design(paper_params):
    return mc.nominal_design(paper_params.replace(rotation="quaternion"), 0.01)


def _samples(design, n, seed=3):
    """n perturbed vehicles (m, Ix within 20 %) from tilted (roll and pitch within 12 deg), offset
    initial states."""
    fns = design.functions
    names = fns.parameter_names
    rng = np.random.default_rng(seed)
    params = np.tile(fns.default_parameters, (n, 1))
    params[:, names.index("m")] *= rng.uniform(0.8, 1.2, n)
    params[:, names.index("Ix")] *= rng.uniform(0.9, 1.1, n)
    x0s = np.tile(design.x_ref, (n, 1))
    x0s[:, :6] += rng.uniform(-0.3, 0.3, (n, 6))
    tilts = rng.uniform(-math.radians(12), math.radians(12), (n, 2))
    return np.array([fns.model.with_attitude(x, *tilt, 0.0) for x, tilt in zip(x0s, tilts)]), params


def test_simulate_batch_equals_single_runs_for_any_threads(design, cmodel):
    x0s, params = _samples(design, 7)
    rng = np.random.default_rng(4)
    steps, dt = 60, 1e-3
    us = design.u_ref * rng.uniform(0.97, 1.03, (7, steps, cmodel.nu))
    states, status = cmodel.simulate_batch(x0s, us, dt, params, threads=1, path="batch")
    assert cmodel.last_batch_path == "batch"
    assert states.shape == (7, steps + 1, cmodel.nx) and list(status) == [BATCH_DONE] * 7
    for i in range(7):
        np.testing.assert_array_equal(states[i], cmodel.simulate_p(x0s[i], us[i], dt, params[i]))
    for threads in (2, 3, 7):
        again, st = cmodel.simulate_batch(x0s, us, dt, params, threads=threads, path="batch")
        np.testing.assert_array_equal(again, states)
        np.testing.assert_array_equal(st, status)
    # params=None: the default for all, which is the built-in simulate.
    states, _ = cmodel.simulate_batch(x0s, us, dt, path="batch")
    np.testing.assert_array_equal(states[2], cmodel.simulate(x0s[2], us[2], dt))


def test_each_thread_reads_the_path_of_its_own_batch(design, cmodel):
    """Two threads that share a CModel batch on two paths at once ("batch" and P_simd.c's
    "scalar"), each many times, in lockstep at a barrier: each reads its own call's path in
    ``last_batch_path`` after every call; a thread that has not batched reads None."""
    import threading

    x0s, params = _samples(design, 4)
    us = np.tile(design.u_ref, (4, 20, 1))
    barrier = threading.Barrier(2)
    seen = {}

    def run(path):
        reads = []
        for _ in range(50):
            barrier.wait()
            cmodel.simulate_batch(x0s, us, 1e-3, params, threads=1, path=path)
            barrier.wait()  # both calls done before either reads
            reads.append(cmodel.last_batch_path)
        seen[path] = reads

    threads = [threading.Thread(target=run, args=(path,)) for path in ("batch", "scalar")]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert seen == {"batch": ["batch"] * 50, "scalar": ["scalar"] * 50}
    reader = []
    worker = threading.Thread(target=lambda: reader.append(cmodel.last_batch_path))
    worker.start()
    worker.join()
    assert reader == [None]


def test_a_diverging_trajectory_stops_and_the_others_go_on(design, cmodel):
    x0s, params = _samples(design, 4)
    steps = 30
    us = np.tile(design.u_ref, (4, steps, 1))
    us[1, 7, 2] = np.nan  # run 1: a NaN input over step 7
    states, status = cmodel.simulate_batch(x0s, us, 1e-3, params, threads=2, path="batch")
    assert list(status) == [BATCH_DONE, 7, BATCH_DONE, BATCH_DONE]
    assert np.all(np.isfinite(states[1, :8])) and not np.all(np.isfinite(states[1, 8]))
    assert np.all(np.isnan(states[1, 9:]))  # not written by the C: NaN
    np.testing.assert_array_equal(states[2], cmodel.simulate_p(x0s[2], us[2], 1e-3, params[2]))
    x0s[3, 0] = np.inf  # closed loop: a non-finite start gives period 0
    states, status = cmodel.simulate_feedback(
        x0s, design.K, design.x_ref, design.u_ref, design.u_min, design.u_max, 1e-3, 5, 10, params
    )
    assert list(status) == [BATCH_DONE, BATCH_DONE, BATCH_DONE, 0]


@pytest.mark.parametrize("rotation", ["paper", "quaternion"])
def test_simulate_feedback_equals_a_python_loop_and_the_casadi_backend(request, rotation):
    """In the quaternion form the law acts on the error state of P_state_error (delta in place of
    q), which the Python loop takes from CasADi's state_error: the C's is emitted from it."""
    from quadgen.codegen.linearize import state_error

    design = request.getfixturevalue("design" if rotation == "paper" else "quaternion_design")
    fns = design.functions
    cmodel = mc.c_model_for(fns)
    x0s, params = _samples(design, 5)
    n_sub, periods, dt = 4, 50, 2.5e-3
    states, status = cmodel.simulate_feedback(
        x0s, design.K, design.x_ref, design.u_ref, design.u_min, design.u_max, dt, n_sub, periods, params, threads=2
    )
    assert list(status) == [BATCH_DONE] * 5
    for i in (0, 3):
        x = x0s[i].copy()
        for k in range(periods):
            e = state_error(fns.model, x, design.x_ref)
            np.testing.assert_array_equal(cmodel.state_error(x, design.x_ref), e)
            ke = np.array([_ordered_dot(design.K[j], e) for j in range(fns.model.nu)])
            u = np.fmin(np.fmax(design.u_ref - ke, design.u_min), design.u_max)
            for _ in range(n_sub):
                x = cmodel.step_p(x, u, dt, params[i])
            np.testing.assert_array_equal(states[i, k + 1], x)
    ref, first = mc.rollout_feedback(
        fns,
        x0s,
        params,
        design.K,
        design.x_ref,
        design.u_ref,
        design.u_min,
        design.u_max,
        dt,
        n_sub,
        periods,
        threads=2,
        backend="casadi",
    )
    assert list(first) == [-1] * 5
    np.testing.assert_array_equal(states, ref)
    assert np.max(np.abs(states[:, -1] - states[:, 0])) > 1e-2  # the loop moved the vehicles


def _ordered_dot(row, e):
    """sum_j row[j] e[j], left to right from j = 0 (the C's and CasADi's order)."""
    acc = row[0] * e[0]
    for j in range(1, len(e)):
        acc = acc + row[j] * e[j]
    return acc


def test_montecarlo_backend_is_the_c_batch_and_thread_independent(design):
    fns = design.functions
    x0s, params = _samples(design, 6, seed=9)
    args = (design.K, design.x_ref, design.u_ref, design.u_min, design.u_max, 0.005, 2, 40)
    one, first1 = mc.rollout_feedback(fns, x0s, params, *args, threads=1)
    two, first2 = mc.rollout_feedback(fns, x0s, params, *args, threads=2)
    np.testing.assert_array_equal(one, two)
    np.testing.assert_array_equal(first1, first2)
    ref, first = mc.rollout_feedback(fns, x0s, params, *args, threads=2, backend="casadi")
    np.testing.assert_array_equal(one, ref)
    np.testing.assert_array_equal(first1, first)


def test_openmp_build_gives_the_same_trajectories(design, cmodel, tmp_path):
    """With -fopenmp the C loop over the trajectories is parallel; one trajectory per iteration,
    so the result is that of the plain C99 build."""
    from quadgen.codegen.c_code import generate_c

    fns = design.functions
    sources = generate_c(fns, None, None, "not needed here")
    omp = CModel(
        sources.write(tmp_path),  # P.c and P_batch.c, both compiled with -fopenmp
        "quadrotor",
        "double",
        cmodel.nx,
        cmodel.nu,
        ("-fopenmp",),
        n_params=len(fns.parameter_names),
    )
    assert "gomp" in " ".join(_linked(omp.library_path))
    x0s, params = _samples(design, 9)
    args = (design.K, design.x_ref, design.u_ref, design.u_min, design.u_max, 2e-3, 3, 40)
    want, st = cmodel.simulate_feedback(x0s, *args, params=params, threads=1)
    got, st_omp = omp.simulate_feedback(x0s, *args, params=params, threads=1)  # one call: OpenMP splits it
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(st_omp, st)


def _linked(library) -> list[str]:
    import subprocess

    return subprocess.run(["ldd", str(library)], capture_output=True, text=True, check=True).stdout.split()


def test_batch_argument_errors(design, cmodel):
    x0s, params = _samples(design, 3)
    us = np.tile(design.u_ref, (3, 5, 1))
    bad = params.copy()
    bad[1, design.functions.parameter_names.index("m")] = -1.0
    with pytest.raises(Exception, match=r"the parameters fail quadrotor_params_check"):
        cmodel.simulate_batch(x0s, us, 1e-3, bad)
    with pytest.raises(QuadgenError, match=r"simulate_batch: QUADROTOR_ERR_DT \(2\): dt is not a finite number > 0"):
        cmodel.simulate_batch(x0s, us, -1e-3, params, path="batch")
    with pytest.raises(
        QuadgenError, match=r"simulate_batch_soa: QUADROTOR_ERR_DT \(2\): dt is not a finite number > 0"
    ):
        cmodel.simulate_batch(x0s, us, -1e-3, params)
    with pytest.raises(ValueError):
        cmodel.simulate_batch(x0s, us[:, :, :2], 1e-3, params)
    with pytest.raises(QuadgenError, match=r"QUADROTOR_ERR_N_STEPS \(3\): n_steps < 0"):
        cmodel.simulate_feedback(x0s, design.K, design.x_ref, design.u_ref, design.u_min, design.u_max, 1e-3, 0, 5)
