"""Monte Carlo robustness study (issue 10 parts 3, 4): sampling, rollouts, criterion, Dask."""

import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from quadgen.codegen.linearize import error_states
from quadgen.sims import montecarlo as mc
from quadgen.sims.cli import main
from quadgen.sims.study_configs import KeyValues, MonteCarloConfig

# Numbers a run's outcome is made of; executor, worker count and wall time are not among them.
OUTCOME = (
    "index",
    "values",
    "initial",
    "redraws",
    "recovered",
    "settling",
    "score",
    "diverged_at",
    "final_error",
    "altitude_hist",
    "tilt_hist",
    "nominal_altitude",
    "nominal_tilt",
)


def assert_same_outcome(a: mc.MonteCarloResult, b: mc.MonteCarloResult):
    for name in OUTCOME:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)  # bit for bit
    assert [(w.index, w.score) for w in a.worst] == [(w.index, w.score) for w in b.worst]
    skip = {"executor", "workers", "chunks", "samples_per_second"}
    da, db = a.as_dict(), b.as_dict()
    assert {k: v for k, v in da.items() if k not in skip} == {k: v for k, v in db.items() if k not in skip}


@pytest.fixture(scope="module")
def small(paper_params):
    """24 vehicles of the default spread over 4 s, in this process: the reference run."""
    config = MonteCarloConfig(paper_params, samples=24, duration=4.0, executor="local", chunk=24)
    return config, mc.run(config)


def test_rollout_is_the_generated_step_of_the_perturbed_vehicle(paper_params):
    """The batched closed loop equals the clipped law flown with ``step`` of a model built with
    the perturbed values (params.replace), one vehicle at a time: the parameter vector is wired."""
    from quadgen.codegen.functions import build_functions
    from quadgen.model.quadrotor import build_model

    design = mc.nominal_design(paper_params, 0.01)
    names = [q.name for q in design.functions.model.parameters]
    nominal = np.array([q.value for q in design.functions.model.parameters])
    perturbed = nominal.copy()
    perturbed[names.index("m")] *= 1.15
    perturbed[names.index("Ix")] *= 0.8
    x0 = design.x_ref.copy()
    x0[:6] += [0.3, 0.0, -0.2, 0.0, 0.4, 0.0]  # x, x_dot, y, y_dot, z, z_dot
    x0[6] += math.radians(12)
    steps, dt = 80, 0.01
    states, first = mc.rollout_feedback(
        design.functions,
        np.array([x0, x0]),
        np.array([nominal, perturbed]),
        design.K,
        design.x_ref,
        design.u_ref,
        design.u_min,
        design.u_max,
        dt,
        1,
        steps,
        threads=2,
    )
    assert states.shape == (2, steps + 1, design.functions.model.nx) and list(first) == [-1, -1]
    for row, changes in ((0, {}), (1, {"m": paper_params["m"] * 1.15, "Ix": paper_params["Ix"] * 0.8})):
        fns = (
            design.functions
            if not changes
            else build_functions(build_model(design.functions.model.params.replace(**changes)))
        )
        x = x0.copy()
        for k in range(steps):
            u = np.clip(design.u_ref - design.K @ (x - design.x_ref), design.u_min, design.u_max)
            x = np.asarray(fns.step(x, u, dt)).ravel()
            # The same RK4 on the same expressions, in another association: rounding only.
            np.testing.assert_allclose(states[row, k + 1], x, rtol=1e-9, atol=1e-12)
    assert np.max(np.abs(states[1, -1] - states[0, -1])) > 1e-3  # the perturbation changed the flight


def test_design_is_the_lqr_studys(paper_params):
    """K and the actuator limits are those of ``quadgen simulate lqr`` (it compiles its C)."""
    from quadgen.sims import lqr_hover
    from quadgen.sims.study_configs import LqrConfig

    ref = lqr_hover.run(LqrConfig(paper_params, duration=0.02))
    design = mc.nominal_design(paper_params, LqrConfig.control_period)
    np.testing.assert_array_equal(design.K, ref.K)
    np.testing.assert_array_equal(design.u_min, ref.u_min)
    np.testing.assert_array_equal(design.u_max, ref.u_max)


def test_zero_spread_samples_are_nominal_and_all_recover(paper_params, small, tmp_path, capsys):
    config = MonteCarloConfig(paper_params, samples=24, duration=4.0, executor="local", spread=KeyValues())
    result = mc.run(config)
    nominal = result.plan.nominal
    assert np.all(result.values == nominal)  # exactly: nominal * (1 + 0 * noise)
    assert result.recovery == 1.0 and not np.any(result.redraws)
    # Same upsets as the spread run (the upset has its own generator per sample).
    np.testing.assert_array_equal(result.initial, small[1].initial)
    assert np.all(np.abs(result.initial[:, :2]) <= 15) and np.all(np.abs(result.initial[:, 3:]) <= 1)


def test_spread_reproducible_whatever_threads_and_chunks(paper_params, small):
    config, reference = small
    assert not np.all(reference.values == reference.plan.nominal)
    split = mc.run(MonteCarloConfig(paper_params, samples=24, duration=4.0, executor="local", chunk=5, threads=2))
    assert split.chunks == 5
    assert_same_outcome(reference, split)


def _steady_altitude_error(design, mass_ratio):
    """By hand, speed inputs: at rest u = u* - K_s d with d = (x, y, z, psi) errors (all else
    zero) and every rotor at the one speed that carries the weight, 4 b Omega^2 = m g, i.e.
    Omega = Omega* sqrt(m / m0).  So K_s d = (Omega* - Omega) 1, solved for d."""
    names = [n for n, _, _ in error_states(design.functions.model)]  # the columns of K
    cols = [names.index(n) for n in ("x", "y", "z", "psi" if "psi" in names else "delta_z")]
    omega_star = design.u_ref[0]
    d = np.linalg.solve(design.K[:, cols], np.full(4, 1.0) * omega_star * (1 - math.sqrt(mass_ratio)))
    return d


@pytest.mark.parametrize("rotation", ["paper", "quaternion"])
def test_mass_spread_lowers_recovery_as_derived(paper_params, rotation):
    """From trim, a vehicle m/m0 off settles at the altitude error of the closed form above (no
    integral action); it recovers iff that error is inside the 5 cm band.  Vehicles within 2 mm
    of the band's edge are not judged (the transient left at the end is below 1e-6 m).  In the
    quaternion form the law acts on the error state (delta_z in place of psi) and the closed
    form is the same, since at rest level the law is linear in that state."""
    params = paper_params.replace(rotation=rotation)
    config = MonteCarloConfig(
        params, samples=48, duration=6.0, executor="local", spread=KeyValues((("m", 0.3),)), initial=KeyValues()
    )
    result = mc.run(config)
    design = mc.nominal_design(params, config.control_period)
    j = result.plan.parameter_names.index("m")
    dz = np.array([_steady_altitude_error(design, v / result.plan.nominal[j])[2] for v in result.values[:, j]])
    assert np.allclose(np.abs([_steady_altitude_error(design, 1.3)[k] for k in (0, 1, 3)]), 0, atol=1e-12)
    np.testing.assert_allclose(result.final_error, np.abs(dz), atol=1e-6)
    clear = np.abs(np.abs(dz) - config.settle_position) > 2e-3
    assert clear.sum() >= 40
    np.testing.assert_array_equal(result.recovered[clear], np.abs(dz[clear]) < config.settle_position)
    assert 0 < result.recovery < 1
    assert result.most_influential(1) == ["m"]


def test_a_vehicle_too_heavy_to_hover_never_recovers(paper_params):
    """m uniform in (0, 4 m0] (half-width 3, m <= 0 redrawn): m g above the maximum thrust at
    V_nom (about 3 m0 g) cannot hover; such a vehicle sinks and does not recover."""
    from quadgen.codegen.trim import solve_hover

    config = MonteCarloConfig(
        paper_params, samples=32, duration=3.0, executor="local", spread=KeyValues((("m", 3.0),)), initial=KeyValues()
    )
    result = mc.run(config)
    j = result.plan.parameter_names.index("m")
    max_thrust = solve_hover(mc.nominal_design(paper_params, 0.01).functions).max_thrust
    heavy = result.values[:, j] * paper_params["g"] > max_thrust
    assert heavy.sum() >= 4 and result.redraws.sum() > 0 and np.all(result.values[:, j] > 0)
    assert not np.any(result.recovered[heavy])
    # Sinking under gravity minus full thrust for 3 s: z error below -(g - T_max/m) t^2 / 2 at least.
    sink = 0.5 * (paper_params["g"] - max_thrust / result.values[heavy, j]) * 3.0**2
    assert np.all(result.final_error[heavy] >= 0.99 * sink)


@pytest.mark.parametrize(
    "argv,words",
    [
        (["--spread", "q=0.1"], "'q' is not a parameter"),
        (["--spread", "m=abc"], "is not a number"),
        (["--spread", "m=-0.1"], "must be >= 0"),
        (["--spread", "m0.1"], "is not KEY=VALUE"),
        (["--spread", "Iz=1e6"], "Iz must be a number from 0 to 1"),
        (["--initial", "tilt=95"], "tilt must be a number from 0 to 89 deg"),
        (["--initial", "spin=1"], "unknown key 'spin'"),
        (["--distribution", "cauchy"], "invalid choice"),
        (["--samples", "0"], "must be an integer from 1 to 1e+07"),
        (["--executor", "local", "--scheduler", "tcp://127.0.0.1:1"], "cannot be combined"),
    ],
)
def test_invalid_options_are_one_line_exit_2(argv, words, tmp_path, capsys):
    assert main(["simulate", "montecarlo", "--out", str(tmp_path), *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("quadgen: error:") and words in err[0], err


def test_cli_json_and_figure(tmp_path, capsys):
    assert (
        main(["simulate", "montecarlo", "--samples", "12", "--mc-duration", "3", "--out", str(tmp_path), "--json"]) == 0
    )
    data = json.loads(capsys.readouterr().out)
    assert data["samples"] == 12 and data["executor"] == "local"  # below DASK_THRESHOLD
    assert set(data["settling_s"]) == {"p50", "p90", "p99"} and len(data["worst"]) == 5
    assert set(data["by_decile"]) == {"m", "Ix", "Iy", "Iz", "b", "d"} and len(data["most_influential"]) == 2
    assert Path(data["figures"][0]).read_bytes().startswith(b"\x89PNG")


# --- Dask ------------------------------------------------------------------------------------------
@pytest.mark.slow
def test_local_cluster_gives_the_numbers_of_the_local_run(paper_params, small):
    config, reference = small
    result = mc.run(MonteCarloConfig(paper_params, samples=24, duration=4.0, executor="dask", workers=2, chunk=7))
    assert result.executor == "dask LocalCluster" and result.workers == 2 and result.chunks == 4
    assert_same_outcome(reference, result)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def cluster(tmp_path):
    """``dask scheduler`` and two ``dask worker`` processes on 127.0.0.1, stopped afterwards."""
    from dask.distributed import Client

    dask = str(Path(sys.executable).parent / "dask")
    address = f"tcp://127.0.0.1:{_free_port()}"
    logs = [open(tmp_path / f"{n}.log", "w") for n in ("scheduler", "worker-0", "worker-1")]
    procs = [
        subprocess.Popen(
            [dask, "scheduler", "--host", "127.0.0.1", "--port", address.rsplit(":", 1)[1], "--no-dashboard"],
            stdout=logs[0],
            stderr=subprocess.STDOUT,
        )
    ]
    try:
        for log in logs[1:]:
            procs.append(
                subprocess.Popen(
                    [dask, "worker", address, "--host", "127.0.0.1", "--nthreads", "1", "--no-nanny", "--no-dashboard"],
                    stdout=log,
                    stderr=subprocess.STDOUT,
                )
            )
        with Client(address, timeout="30s") as client:
            client.wait_for_workers(2, timeout=60)
        yield address, procs
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in reversed(procs):
            try:
                p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        for log in logs:
            log.close()


@pytest.mark.slow
def test_external_cluster_through_scheduler_option(small, cluster, tmp_path, capsys):
    config, reference = small
    address, _ = cluster
    assert (
        main(
            [
                "simulate",
                "montecarlo",
                "--scheduler",
                address,
                "--samples",
                "24",
                "--mc-duration",
                "4",
                "--chunk",
                "6",
                "--out",
                str(tmp_path),
                "--json",
            ]
        )
        == 0
    )
    data = json.loads(capsys.readouterr().out)
    assert data["executor"] == f"dask {address}" and data["workers"] == 2 and data["chunks"] == 4
    skip = {"executor", "workers", "chunks", "samples_per_second"}
    assert {k: v for k, v in data.items() if k not in skip | {"figures", "trajectories"}} == json.loads(
        json.dumps({k: v for k, v in reference.as_dict().items() if k not in skip})
    )


@pytest.mark.slow
def test_a_worker_killed_mid_study_does_not_change_the_result(paper_params, small, cluster):
    config, reference = small
    address, procs = cluster
    victim = procs[1]

    def kill_after_first(done, total):
        if done == 1:
            os.kill(victim.pid, signal.SIGKILL)  # a process this test started

    result = mc.run(
        MonteCarloConfig(paper_params, samples=24, duration=4.0, scheduler=address, chunk=2), on_chunk=kill_after_first
    )
    assert victim.wait(timeout=10) == -signal.SIGKILL
    assert result.chunks == 12
    assert_same_outcome(reference, result)
    from dask.distributed import Client

    with Client(address, timeout="10s") as client:
        deadline = time.monotonic() + 10
        while len(client.scheduler_info()["workers"]) != 1 and time.monotonic() < deadline:
            time.sleep(0.2)
        assert len(client.scheduler_info()["workers"]) == 1


def test_an_absolute_spread_draws_about_a_zero_nominal_value(capsys):
    """--spread-abs w_x=2: the wind of the aero preset, nominally 0, which a relative spread cannot
    move, is drawn uniformly in [-2, 2] m/s about it (so its sample mean and variance match the
    uniform law's within a few standard errors); a parameter spread both ways is refused."""
    from quadgen.model import load_parameters

    params = load_parameters("aero")
    config = MonteCarloConfig(
        params,
        samples=64,
        duration=1.0,
        executor="local",
        spread=KeyValues(),
        absolute_spread=KeyValues((("w_x", 2.0),)),
    )
    result = mc.run(config)
    j = result.plan.parameter_names.index("w_x")
    w = result.values[:, j]
    assert np.all(np.abs(w) <= 2.0) and np.std(w) > 0
    n = w.size
    assert abs(np.mean(w)) < 4 * (2.0 / math.sqrt(3)) / math.sqrt(n)  # uniform on [-2, 2]: sd 2/sqrt(3)
    assert abs(np.var(w) - 4.0 / 3.0) < 4 * math.sqrt(4 / 45 * 16) / math.sqrt(n)  # var of U(-a, a): a^2/3
    others = [k for k in range(len(result.plan.parameter_names)) if k != j]
    assert np.all(result.values[:, others] == result.plan.nominal[others])  # nothing else moves
    assert result.as_dict()["absolute_spread"] == {"w_x": 2.0}
    argv = ["simulate", "montecarlo", "--params", "aero", "--spread", "m=0.1", "--spread-abs", "m=0.1", "--no-figures"]
    assert main(argv) == 2
    assert "'m' is spread relatively too" in capsys.readouterr().err
