"""The benchmark runs end to end on a short loop (its timings are not asserted: they are
measurements, not tests) and its hand-written baseline integrates the same equations."""

import json
import re

import pytest

from quadgen.model import load_parameters
from quadgen.model.errors import QuadgenError
from quadgen.sims.benchmark import BENCH_STAGES, _stack_chain, run_benchmark


@pytest.mark.slow
@pytest.mark.exhaustive  # 30 s: every row of quadgen bench; in the exhaustive lane (.ci/run)
def test_benchmark_runs_and_baseline_matches(capsys):
    messages = []
    report = run_benchmark(
        load_parameters(), steps=2000, repeats=1, progress=messages.append, batch=(40, 50), simd=(40, 20)
    )
    # the progress bar's length is the number of stages reported
    assert sum(m.startswith("bench: ") for m in messages) == BENCH_STAGES
    table = report.table()
    for row in (
        "generated quadrotor_step",
        "generated float step",
        "hand-written RK4",
        "hand-written RK4 behind P_step's checks",
        "casadi.Function step",
        "CasADi map",
        "C simulate",
        "solve_ivp",
        "quadgen build, end to end",
        "quadgen build after a parameter change",
        "-Os: object text",
        "stack",
        "interpreter start-up",
        "CLI: quadgen --help",
        "CLI: quadgen params",
        "generated quadrotor_step_p",
        "C batch: simulate_feedback, 2 threads",
        "CasADi map (thread, 2) of the same loop",
        "Python loop of C simulate_p",
        "Monte Carlo rollouts",
        "C: quaternion + aero quadrotor_qaero_step",
        "12 sin/cos pairs alone",
        "C scalar batch: simulate_batch, 1 thread",
        "C SIMD batch: simulate_batch_soa (AVX2), 1 thread",
        "C scalar batch: simulate_batch, 2 threads",
        "C SIMD batch: simulate_batch_soa (AVX2), 2 threads",
        "gym: QuadrotorVectorEnv, N = 4,096",
        "gym: single QuadrotorEnv.step",
        "gym: casadi.Function step_p per env-step",
    ):
        assert row in table, row
    # The trigonometry of a step alone costs less than the whole step (it is a part of it), and
    # the machine the numbers belong to is named.
    rows = {r.name.split(" (")[0]: r for r in report.rows}
    assert rows["C: the step's 12 sin/cos pairs alone"].value < rows["C: generated quadrotor_step"].value
    assert "machine: " in table and "cores available" in report.machine
    # The quaternion + aero step against the paper-form step timed in the same rounds.
    aero = next(r for r in report.rows if r.name.startswith("C: quaternion + aero"))
    paper_ns = float(re.search(r"paper step ([0-9.]+) ns in the same rounds", aero.note).group(1))
    ratio = float(re.fullmatch(r"([0-9.]+) x paper-form step", aero.ratio).group(1))
    assert abs(ratio - aero.value / paper_ns) <= 0.006 and "13 states" in aero.note  # both rounded
    agreement = float(re.search(r"trajectories agree to ([0-9.e+-]+) relative", table).group(1))
    assert agreement < 1e-10  # 2000 RK4 steps of the same equations in another operation order
    errors = {r.name: r.note for r in report.rows if r.name.startswith("16 s study")}
    cvodes = float(
        re.search(r"max \|z error\| ([0-9.e+-]+) m", errors["16 s study: quadgen CVODES (rtol 1e-12)"]).group(1)
    )
    assert cvodes < 1e-9
    # Each target is printed as met or MISSED: step, float step, step_p, batch speed-up and
    # scaling, simulate, SIMD batch speed-up and scaling, build, CLI start-up, the gym vector env's
    # env-steps/s.
    assert len(report.checks) == 11
    assert "C equals it bit for bit: True" in table and "identical to 1 thread: True" in table
    assert all(f"target {'met' if ok else 'MISSED'}: {name}" in table for name, ok, _ in report.checks)
    # bench --json: the same rows and targets, as JSON.
    data = json.loads(json.dumps(report.as_dict()))
    assert data["machine"] == report.machine
    assert [r["name"] for r in data["rows"]] == [r.name for r in report.rows]
    assert [r["value"] for r in data["rows"]] == [r.value for r in report.rows]
    assert [(t["name"], t["met"]) for t in data["targets"]] == [(n, ok) for n, ok, _ in report.checks]


def test_stack_chain_sums_the_call_chain():
    su = (
        "quadrotor.c:10:13:quadrotor_input_stage\t48\tstatic\n"
        "quadrotor.c:20:13:quadrotor_state_stage\t160\tstatic\n"
        "quadrotor.c:30:13:quadrotor_rk4\t600\tstatic\n"
        "quadrotor.c:40:5:quadrotor_step\t64\tstatic\n"
    )
    total, usage = _stack_chain(su, "quadrotor")
    assert total == 64 + max(48, 600 + 160) and usage["quadrotor_rk4"] == 600


@pytest.mark.slow
def test_bench_builds_the_file_it_was_given_from_the_command_line(tmp_path, capsys):
    """The end-to-end build row runs ``quadgen build --params`` on the file itself (it passed the
    description of the replaced set as a path, which failed for every file not in the paper form,
    and a preset's silently built the default); a [[rotor]] file is refused in one line."""
    from quadgen.sims.benchmark import cli_build_arguments
    from quadgen.sims.cli import main

    aero = load_parameters("aero")
    assert cli_build_arguments(aero) == ["--params", "preset:aero"]
    assert main(["build", "--out", str(tmp_path / "out"), *cli_build_arguments(aero)]) == 0
    assert "rotation=quaternion" in capsys.readouterr().out  # the aero preset, not the default
    with pytest.raises(QuadgenError, match="cannot carry values changed in Python"):
        cli_build_arguments(aero.replace(m=0.6))
    assert main(["bench", "--params", "hexa"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bench times the paper form's step" in err[0]


def test_the_bench_table_keeps_its_columns_apart():
    """Each column is as wide as its widest entry plus two spaces ("ns/veh-step1.78 x 1 thread"
    ran a unit into the ratio)."""
    from quadgen.sims.benchmark import BenchReport

    report = BenchReport()
    report.add("batch", 12.5, "ns/veh-step", "1.78 x 1 thread", "note one")
    report.add("step", 3.0, "ns", "0.9 x hand RK4", "note two")
    rows = report.table().splitlines()[2:4]
    assert "ns/veh-step  1.78 x 1 thread" in rows[0]
    assert [r.index("note") for r in rows] == [rows[0].index("note")] * 2  # aligned


def test_the_changed_copy_has_its_files_numbers_and_another_sha256(tmp_path):
    """The bench's build after a parameter change builds a copy of the file with the same numbers
    whose sha256, which the C's header names, is new: new C for the compile cache."""
    from quadgen.sims.benchmark import changed_copy

    for params in (load_parameters(), load_parameters("hexa")):
        copy = load_parameters(changed_copy(params, tmp_path))
        assert copy.fingerprint == params.fingerprint and copy.sha256 != params.sha256
