"""``quadgen bench``: speed and footprint of the generated step, against baselines measured in
the same run.  Not a test: these machines are shared and noisy, so read the ratios.

Rows (nanoseconds per RK4 step unless stated):

* the generated ``P_step`` (double, and the float build) called in a loop from C (-O3), and an
  expert hand-written C RK4 of the same equations (``sims/bench/hand_rk4.c``: one function, the
  stages expanded in place, the mixer once) in the same process, and the same hand-written step
  behind ``P_step``'s checks (NULL pointers, dt, a non-finite result), so that what the checks cost
  is measured apart from the arithmetic.  Each lives in its own
  translation unit, all compiled with the same flags without LTO and called through function
  pointers; the timed rounds alternate and count the thread's CPU time;
* a per-step ``casadi.Function`` call from Python, and CasADi's ``map`` over many states;
* the Python-facing ``simulate`` of the compiled C (ctypes);
* ``scipy.integrate.solve_ivp`` on the paper's 16 s study (19.8 N for 2 s), with its error
  against the closed form (20)-(23), beside CVODES and the C RK4;
* the end-to-end time of ``quadgen build`` (its C compiled before, and after a parameter change,
  which compiles new C: :func:`changed_copy`), and the start-up of ``quadgen --help``,
  ``quadgen params`` and ``quadgen simulate all --help`` against the bare interpreter;
* text bytes at -Os and stack use (-fstack-usage) of ``P_step``, and the same for the float
  build cross-compiled for a Cortex-M4F where ``arm-none-eabi-gcc`` is installed;
* the quaternion + aero step: the generated double ``P_step`` of the same vehicle in the
  quaternion form with aerodynamic effects (the file's ``[aero]`` coefficients, or the ``aero``
  preset's where it has none), in steady flight at :data:`AERO_FLIGHT`, against the paper-form
  step, each in its own translation unit and timed in alternating rounds of one program, as
  the rows above;
* the SIMD batch (:mod:`quadgen.sims.bench_simd`): ``P_simulate_batch_soa`` on its AVX2 path
  against the scalar ``P_simulate_batch``, vehicle-steps per second on one thread each at 4,096
  vehicles, and the SIMD batch on 2 threads, with the machine's CPU model and vector flags;
* the airframes' steps (:data:`AIRFRAME_BENCH`): the hexacopter and the 8-rotor tilted
  omnicopter, exact form with speed inputs, near their hover, against the paper-form step in
  the same way;
* the Gymnasium environments' env-steps per second (:mod:`quadgen.gym.bench`): the vector env
  at N = 4,096 against the single env and the per-step CasADi call.

The comparison runs the paper form with speed inputs in the '+' frame (the hand-written
baseline's equations), with the numbers of the chosen parameter file (its ``[aero]`` table
aside: the paper form has no aerodynamic terms).
"""

from __future__ import annotations

import platform
import re
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from quadgen.codegen.c_runtime import host_optimization
from quadgen.model.errors import QuadgenError
from quadgen.model.extras import available
from quadgen.model.kinematics import ThrustPulse, VerticalMotion
from quadgen.model.parameters import AERO_COEFFICIENTS, Parameters, load_parameters, preset_path
from quadgen.sims.bench_simd import SIMD_STEPS, SIMD_VEHICLES, cpu_info, simd_batch_rows
from quadgen.sims.progress import stages

BENCH_OPTIONS = dict(
    rotation="paper", inputs="speed", frame="plus", inductance=False, real="double", prefix="quadrotor", substeps=1
)
CORTEX_M4F = ("-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard", "-Os")
TARGET_SIM_SPEEDUP = 200.0
TARGET_STEP_RATIO = 1.0  # generated P_step against the expert hand-written RK4
TARGET_FLOAT_RATIO = 0.7  # the float build's step against the double hand-written RK4
TARGET_P_RATIO = 1.3  # P_step_p (parameters from a struct) against the built-in P_step
TARGET_BATCH_SPEEDUP = 25.0  # P_simulate_feedback against CasADi map (thread) over the same work
TARGET_BATCH_SCALING = 1.8  # the C batch from 1 to 2 threads
# The batch rows: 2,000 trajectories x 500 steps (a Monte Carlo of 10,000 x 1,000 is 10 times the
# work; per vehicle-step the work is the same).
BATCH_TRAJECTORIES, BATCH_STEPS = 2_000, 500
# The C step rows: every step function in its own translation unit, the same flags for all, no
# LTO, each called through a function pointer (sims/bench/bench_step.c).
C_BENCH_FLAGS = ("-O3",)
ROUND_STEPS = 20_000  # steps per timed round; rounds alternate between the step functions
BENCH_STAGES = 12  # the stages run_benchmark reports (the count of its progress bar)
TARGET_BUILD_SECONDS = 2.0
TARGET_CLI_SECONDS = 0.5
CLI_LIGHT_COMMANDS = (("--help",), ("params",), ("simulate", "all", "--help"))
# The quaternion + aero row: its C prefix, and the steady flight it is timed in [m/s], inertial.
AERO_PREFIX = "quadrotor_qaero"
AERO_FLIGHT = (5.0, 0.0, 0.0)


@dataclass
class BenchRow:
    name: str
    value: float | None
    unit: str
    ratio: str = ""
    note: str = ""


def machine_description(cc: str) -> str:
    """The machine the numbers belong to: CPU model, cores, vector extensions, compiler, OS
    (the CPU as :func:`quadgen.sims.bench_simd.cpu_info` reads it), and the optimisation of the
    host libraries (``$QUADGEN_HOST_OPT``, -O3 unless set) that the CModel rows time."""
    model, flags, cores = cpu_info()
    vector = "/".join(f for f in ("sse4_2", "avx", "avx2", "fma", "avx512f") if f in flags) or "none listed"
    try:
        compiler = subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=30).stdout.splitlines()[0]
    except (OSError, subprocess.TimeoutExpired, IndexError):
        compiler = cc
    system = f"{platform.system()} {platform.release()}"
    return (
        f"{model}, {cores} cores available, vector {vector}; {compiler}; {system}; host libraries {host_optimization()}"
    )


@dataclass
class BenchReport:
    rows: list[BenchRow] = field(default_factory=list)
    checks: list[tuple[str, bool, str]] = field(default_factory=list)
    machine: str = ""

    def add(self, *args, **kw):
        self.rows.append(BenchRow(*args, **kw))

    def as_dict(self) -> dict:
        """What :meth:`table` prints, as ``quadgen bench --json`` writes it (value None: n/a)."""
        return {
            "machine": self.machine,
            "rows": [asdict(r) for r in self.rows],
            "targets": [{"name": name, "met": ok, "detail": detail} for name, ok, detail in self.checks],
        }

    def table(self) -> str:
        # each column as wide as its widest entry and two spaces (units like ns/veh-step ran into the ratio)
        w = max(len(r.name) for r in self.rows) + 2
        wu = max(len("unit"), *(len(r.unit) for r in self.rows)) + 2
        wr = max(len("ratio"), *(len(r.ratio) for r in self.rows)) + 2
        lines = [f"{'measurement':<{w}}{'value':>14}  {'unit':<{wu}}{'ratio':<{wr}}note", "-" * (w + 16 + wu + wr + 20)]
        for r in self.rows:
            value = "n/a" if r.value is None else f"{r.value:,.4g}" if abs(r.value) < 1e6 else f"{r.value:,.0f}"
            lines.append(f"{r.name:<{w}}{value:>14}  {r.unit:<{wu}}{r.ratio:<{wr}}{r.note}")
        lines.append("")
        if self.machine:
            lines.append(f"machine: {self.machine}")
        for name, ok, detail in self.checks:
            lines.append(f"target {'met' if ok else 'MISSED'}: {name} ({detail})")
        return "\n".join(lines)


def _bench_source(name: str) -> Path:
    return Path(str(resources.files("quadgen.sims").joinpath("bench", name)))


def _hand_defines(params: Parameters) -> list[str]:
    v = params.values
    pairs = {
        "HAND_M": v["m"],
        "HAND_G": v["g"],
        "HAND_IX": v["Ix"],
        "HAND_IY": v["Iy"],
        "HAND_IZ": v["Iz"],
        "HAND_L": v["l"],
        "HAND_B": params.b,
        "HAND_D": params.d,
        "HAND_J": params.J_rot,
    }
    return [f"-D{k}={val!r}" for k, val in pairs.items()]


def _run(cmd, **kw) -> subprocess.CompletedProcess:
    proc = subprocess.run(cmd, capture_output=True, text=True, **kw)
    if proc.returncode != 0:
        raise QuadgenError(f"benchmark step failed: {' '.join(map(str, cmd))}: {proc.stderr.strip()[:300]}")
    return proc


def bench_operating_point(fns, trim) -> tuple[np.ndarray, np.ndarray]:
    """The state and input the Python-side rows use (the C loop starts from the same state):
    roll 0.01 rad, pitch rate -0.02 rad/s, rotor i at (1 + 0.001 i) times hover speed."""
    x = trim.x.copy()
    x[fns.model.state_index("phi")] = 0.01
    x[fns.model.state_index("theta_dot")] = -0.02
    return x, trim.u * (1.0 + 1e-3 * np.arange(fns.model.nu))


def _stack_chain(su_text: str, prefix: str) -> tuple[int, dict]:
    """Worst stack along P_step's call chain from a .su file; functions inlined away count 0."""
    usage = {}
    for line in su_text.splitlines():
        m = re.match(r".*:(\w+)\s+(\d+)\s+\w+", line)
        if m:
            usage[m.group(1)] = int(m.group(2))
    g = lambda n: usage.get(f"{prefix}_{n}", 0)  # noqa: E731
    return g("step") + max(g("input_stage"), g("rk4") + g("state_stage")), usage


def _footprint(cc: str, source: Path, flags, workdir: Path, prefix: str, size_tool: str) -> tuple[int, int, int]:
    """(text bytes of the object, bytes of P_step and its static callees, worst stack) at ``flags``."""
    obj = workdir / f"{source.stem}_{abs(hash(tuple(flags))) % 10**8}.o"
    _run([cc, "-std=c99", *flags, "-fstack-usage", "-c", str(source), "-o", str(obj)], cwd=workdir)
    text = int(_run([size_tool, str(obj)]).stdout.splitlines()[1].split()[0])
    nm = shutil.which(size_tool.replace("size", "nm")) or "nm"
    sizes = {}
    for line in _run([nm, "-S", "--size-sort", str(obj)]).stdout.splitlines():
        parts = line.split()
        if len(parts) == 4:
            sizes[parts[3]] = int(parts[1], 16)
    step_bytes = sum(sizes.get(f"{prefix}_{n}", 0) for n in ("step", "rk4", "state_stage", "input_stage", "dt_invalid"))
    stack, _ = _stack_chain(obj.with_suffix(".su").read_text(), prefix)
    return text, step_bytes, stack


def run_benchmark(
    params: Parameters,
    steps: int = 1_000_000,
    repeats: int = 5,
    progress=print,
    batch: tuple[int, int] = (BATCH_TRAJECTORIES, BATCH_STEPS),
    simd: tuple[int, int] = (SIMD_VEHICLES, SIMD_STEPS),
) -> BenchReport:
    """Measure everything in the module docstring; returns the report (see ``table()``).

    The C step rows time ``repeats`` x ``steps`` steps of each function, in rounds of at most
    ``ROUND_STEPS`` that alternate between them; each row is the best round.  ``batch`` is
    (trajectories, steps) of the batch rows, ``simd`` (vehicles, steps) of the SIMD batch rows
    (:mod:`quadgen.sims.bench_simd`).
    """
    from quadgen.codegen.build import build
    from quadgen.codegen.c_runtime import CModel, c_compiler
    from quadgen.sims.simulate import simulate, thrust_schedule

    if not params.is_shorthand_frame:
        raise QuadgenError(
            f"{params.source}: bench times the paper form's step against a hand-written RK4 of the paper's "
            f'quadrotor (frame = "plus" | "x"); this file has {params.n_rotors} [[rotor]] tables (the bench\'s '
            "airframe rows build the hexa and omnicopter presets)"
        )
    cli_build = cli_build_arguments(params)
    aero_params, aero_source = quaternion_aero_parameters(params)
    params = params.without_aero(**BENCH_OPTIONS)
    round_steps = min(steps, ROUND_STEPS)
    rounds = max(1, repeats * steps // round_steps)
    cc = c_compiler()
    report = BenchReport(machine=machine_description(cc))
    with tempfile.TemporaryDirectory(prefix="quadgen-bench-") as tmp, stages(progress, BENCH_STAGES, "bench") as stage:
        tmp = Path(tmp)
        stage("bench: command-line start-up (fresh processes) ...")
        _cli_startup(report)
        stage("bench: quadgen build, end to end (a fresh process) ...")
        t0 = time.perf_counter()
        _run([sys.executable, "-m", "quadgen.sims.cli", "build", "--out", str(tmp / "cli_out"), *cli_build])
        build_seconds = time.perf_counter() - t0
        changed = changed_copy(params, tmp)
        t0 = time.perf_counter()
        _run(
            [
                sys.executable,
                "-m",
                "quadgen.sims.cli",
                "build",
                "--out",
                str(tmp / "cli_changed"),
                "--params",
                str(changed),
            ]
        )
        changed_seconds = time.perf_counter() - t0
        result = build(params, tmp / "gen")
        fns, trim = result.functions, result.trim
        gen = result.out_dir

        stage(
            f"bench: C steps, {rounds * round_steps:,} per function in {rounds} alternating rounds "
            f"({' '.join(C_BENCH_FLAGS)}) ..."
        )
        fres = build(params.replace(prefix="quadrotor_float", real="float"), tmp / "gen_f32", verify=False)
        exe = tmp / "bench_step"
        _run(
            [
                cc,
                "-std=c99",
                *C_BENCH_FLAGS,
                *_hand_defines(params),
                f"-I{gen}",
                f"-I{fres.out_dir}",
                f"-I{_bench_source('')}",
                str(_bench_source("bench_step.c")),
                str(_bench_source("hand_rk4.c")),
                str(gen / "quadrotor.c"),
                str(fres.out_dir / "quadrotor_float.c"),
                "-o",
                str(exe),
                "-lm",
            ]
        )
        out = dict(line.split() for line in _run([str(exe), str(round_steps), str(rounds)]).stdout.splitlines())
        gen_ns, hand_ns, agree = float(out["generated"]), float(out["hand"]), float(out["agreement"])
        float_ns = float(out["generated_float"])
        p_ns = float(out["generated_p"])
        step_ratio = float(out["ratio_median"])  # median over the rounds of the side-by-side ratio
        checked_ns, checked_ratio = float(out["hand_checked"]), float(out["ratio_checked_median"])
        trig_ns = float(out["trig_floor"])
        flags = " ".join(C_BENCH_FLAGS)
        report.add(
            f"C: generated quadrotor_step ({flags})",
            gen_ns,
            "ns/step",
            f"{step_ratio:.3f} x hand-written",
            f"median over {rounds} interleaved rounds of the two side by side ({gen_ns / hand_ns:.3f} x best to best)",
        )
        report.add(
            f"C: generated float step ({flags})",
            float_ns,
            "ns/step",
            f"{float_ns / hand_ns:.3f} x hand-written",
            "the float build (prefix quadrotor_float), double hand-written as baseline",
        )
        report.add(
            f"C: generated quadrotor_step_p ({flags})",
            p_ns,
            "ns/step",
            f"{p_ns / gen_ns:.3f} x quadrotor_step",
            "parameters from a quadrotor_params struct (the default: same result bit for bit)",
        )
        report.checks.append(
            (
                f"step_p <= {TARGET_P_RATIO:g} x the built-in step",
                p_ns <= TARGET_P_RATIO * gen_ns,
                f"{p_ns:.1f} vs {gen_ns:.1f} ns, {p_ns / gen_ns:.3f} x",
            )
        )
        report.add(
            f"C: expert hand-written RK4 ({flags})",
            hand_ns,
            "ns/step",
            "1 (baseline)",
            f"trajectories agree to {agree:.1e} relative",
        )
        report.add(
            f"C: the hand-written RK4 behind P_step's checks ({flags})",
            checked_ns,
            "ns/step",
            f"generated {checked_ratio:.3f} x this",
            "the same step with quadrotor_step's NULL, dt and finiteness checks (median over the "
            "rounds of the ratio in each): what the checks cost apart from the arithmetic",
        )
        report.add(
            f"C: the step's 12 sin/cos pairs alone ({flags})",
            trig_ns,
            "ns/step",
            f"{trig_ns / gen_ns:.2f} x the generated step",
            "libm's sincos, chained as the RK4 stages: the floor of any scalar step",
        )
        report.checks.append(
            (
                f"generated step <= {TARGET_STEP_RATIO:.2f} x the hand-written RK4",
                step_ratio <= TARGET_STEP_RATIO,
                f"median {step_ratio:.3f} x over {rounds} interleaved rounds ({gen_ns:.1f} vs {hand_ns:.1f} ns best); "
                f"{checked_ratio:.3f} x the hand-written step behind the same checks",
            )
        )
        report.checks.append(
            (
                f"float step <= {TARGET_FLOAT_RATIO:g} x the double hand-written RK4",
                float_ns <= TARGET_FLOAT_RATIO * hand_ns,
                f"{float_ns:.1f} vs {hand_ns:.1f} ns, {float_ns / hand_ns:.3f} x",
            )
        )
        stage("bench: the quaternion + aero step against the paper-form step ...")
        _aero_step_rows(report, cc, aero_params, aero_source, result, tmp, round_steps, rounds)
        stage("bench: the airframes' steps against the paper step ...")
        _airframe_step_rows(report, cc, result, tmp, round_steps, rounds)

        stage("bench: CasADi from Python (per-step calls and map) ...")
        # One generic operating point for every Python-side row: tilted, rotating, unequal
        # rotor speeds (at zero angles libm's sincos takes a fast path and flatters the C).
        x, u = bench_operating_point(fns, trim)
        dt = 1e-3
        n_calls = 20_000
        t0 = time.perf_counter()
        xk = x
        for _ in range(n_calls):
            xk = fns.step(xk, u, dt)
        casadi_ns = (time.perf_counter() - t0) / n_calls * 1e9
        xs = np.empty((n_calls + 1, fns.model.nx))
        xs[0] = x
        t0 = time.perf_counter()
        for k in range(n_calls):
            xs[k + 1] = fns.step(xs[k], u, dt).full().ravel()
        casadi_np_ns = (time.perf_counter() - t0) / n_calls * 1e9
        n_map = 20_000
        mapped = fns.step.map(n_map)
        X = np.tile(x[:, None], (1, n_map))
        U = np.tile(u[:, None], (1, n_map))
        best = np.inf
        for _ in range(3):
            t0 = time.perf_counter()
            mapped(X, U, dt)
            best = min(best, time.perf_counter() - t0)
        map_ns = best / n_map * 1e9
        report.add(
            "Python: casadi.Function step, per call",
            casadi_ns,
            "ns/step",
            "1 (baseline)",
            "state kept as a casadi.DM between calls",
        )
        report.add(
            "Python: same, stored into a NumPy trajectory",
            casadi_np_ns,
            "ns/step",
            f"{casadi_np_ns / casadi_ns:.2f} x baseline",
            "what a simulation loop does",
        )
        report.add(f"Python: CasADi map over {n_map:,} states", map_ns, "ns/step", f"{casadi_ns / map_ns:.1f} x faster")

        stage("bench: Python-facing C simulate (ctypes) ...")
        cmodel = CModel(gen / "quadrotor.c", "quadrotor", "double", fns.model.nx, fns.model.nu)
        n_sim = 200_000
        useq = np.tile(u, (n_sim, 1))
        best = np.inf
        for _ in range(3):
            t0 = time.perf_counter()
            cmodel.simulate(x, useq, dt)
            best = min(best, time.perf_counter() - t0)
        sim_ns = best / n_sim * 1e9
        speedup = casadi_ns / sim_ns
        report.add(
            f"Python: C simulate, {n_sim:,} steps",
            sim_ns,
            "ns/step",
            f"{speedup:.0f} x per-call, {casadi_np_ns / sim_ns:.0f} x stored",
        )
        # The bound: simulate is P_step in a loop, so it cannot beat the expert's step (hand_ns),
        # itself mostly its twelve sincos calls (trig_ns); both measured above in the same run.
        needed_ns = casadi_ns / TARGET_SIM_SPEEDUP
        bound = (
            f"; {TARGET_SIM_SPEEDUP:g} x needs {needed_ns:.0f} ns/step, less than the hand-written step "
            f"({hand_ns:.0f} ns, {trig_ns:.0f} ns of it sin/cos): out of reach of a scalar step on this machine"
            if needed_ns < hand_ns
            else ""
        )
        report.checks.append(
            (
                f"C simulate >= {TARGET_SIM_SPEEDUP:g} x per-step casadi.Function",
                speedup >= TARGET_SIM_SPEEDUP,
                f"{speedup:.0f} x the DM-chained call, {casadi_np_ns / sim_ns:.0f} x the NumPy-storing loop{bound}",
            )
        )

        stage(f"bench: batched closed-loop rollouts, {batch[0]:,} x {batch[1]:,} steps ...")
        batch_model = CModel.from_folder(gen)
        _batch_rows(report, fns, trim, result.linear, batch_model, *batch)
        stage(f"bench: the SIMD batch against the scalar batch, {simd[0]:,} x {simd[1]:,} steps ...")
        simd_batch_rows(report, fns, trim, batch_model, *simd)

        stage("bench: the Gymnasium environments (quadgen.gym, sims/gym/bench.py) ...")
        if available("gymnasium"):
            from quadgen.gym.bench import gym_rows

            gym_rows(report, params)
        else:
            report.add("gym: QuadrotorVectorEnv", None, "", "", "gymnasium not installed (pip install 'quadgen[gym]')")

        stage("bench: the paper's 16 s study (19.8 N for 2 s): solve_ivp, CVODES, C RK4 ...")
        _study(report, params, fns, cmodel, simulate, thrust_schedule)

        report.add(
            "quadgen build, end to end",
            build_seconds,
            "s",
            f"{build_seconds / TARGET_BUILD_SECONDS:.2f} x the 2 s target",
            "the file's C compiled before (the compile cache holds it)",
        )
        report.add(
            "quadgen build after a parameter change",
            changed_seconds,
            "s",
            f"{changed_seconds / build_seconds:.2f} x the build above",
            "the file with a comment added: another sha256, so new C, compiled afresh (job 1)",
        )
        report.checks.append(
            (
                f"quadgen build under {TARGET_BUILD_SECONDS:g} s",
                build_seconds < TARGET_BUILD_SECONDS,
                f"{build_seconds:.2f} s",
            )
        )

        stage("bench: footprint (-Os text, -fstack-usage) ...")
        size_tool = shutil.which("size") or "size"
        text, step_bytes, stack = _footprint(cc, gen / "quadrotor.c", ("-Os",), tmp, "quadrotor", size_tool)
        report.add(
            "x86-64 -Os: object text", text, "bytes", "", "whole quadrotor.c: step, dynamics, jacobian, simulate"
        )
        report.add("x86-64 -Os: quadrotor_step + callees", step_bytes, "bytes")
        report.add("x86-64 -Os: stack of quadrotor_step chain", stack, "bytes")
        arm = shutil.which("arm-none-eabi-gcc")
        if arm:
            fparams = params.replace(real="float")
            fres = build(fparams, tmp / "gen_float", verify=False)
            try:
                a_text, a_step, a_stack = _footprint(
                    arm,
                    fres.out_dir / "quadrotor.c",
                    CORTEX_M4F,
                    tmp,
                    "quadrotor",
                    shutil.which("arm-none-eabi-size") or "arm-none-eabi-size",
                )
            except QuadgenError as exc:  # e.g. the compiler without newlib's headers
                report.add(
                    "Cortex-M4F float -Os",
                    None,
                    "",
                    "",
                    f"cross build failed ({str(exc)[:80]}); Debian: libnewlib-arm-none-eabi",
                )
            else:
                report.add("Cortex-M4F float -Os: object text", a_text, "bytes")
                report.add("Cortex-M4F float -Os: quadrotor_step + callees", a_step, "bytes")
                report.add("Cortex-M4F float -Os: stack of step chain", a_stack, "bytes")
        else:
            report.add(
                "Cortex-M4F float -Os", None, "", "", "arm-none-eabi-gcc not installed (Debian: gcc-arm-none-eabi)"
            )
    return report


def changed_copy(params: Parameters, folder: Path) -> Path:
    """The parameter file of ``params`` (a path, or a preset's) copied into ``folder`` with a
    comment of this run added: the same numbers, but another file sha256, which the generated C's
    header names, so its C is new to the compile cache, as after a parameter change."""
    file = params.file
    text = (preset_path(file.removeprefix("preset:")) if file.startswith("preset:") else Path(file)).read_text()
    out = folder / "changed.toml"
    out.write_text(f"{text}\n# quadgen bench: a copy of {file}, so that its C compiles afresh ({time.time_ns()})\n")
    return out


def cli_build_arguments(params: Parameters) -> list[str]:
    """The ``--params`` of the end-to-end ``quadgen build`` row: the file as given (a path, or
    ``preset:NAME``), without the changes of :meth:`Parameters.replace`, which a command line
    cannot carry (its source text is not a path)."""
    if params.changes:
        raise QuadgenError(
            f"{params.source}: bench builds the file end to end from the command line, which cannot "
            "carry values changed in Python; write them into the file"
        )
    return ["--params", params.file]


def quaternion_aero_parameters(params: Parameters) -> tuple[Parameters, str]:
    """(the vehicle of ``params`` in the quaternion form with aerodynamic effects, where its
    coefficients come from): its own ``[aero]`` table, or the ``aero`` preset's coefficients
    where it has none; speed inputs in the '+' frame, double, prefix :data:`AERO_PREFIX`."""
    coefficients = {} if params.aero else {k: load_parameters("aero")[k] for k in AERO_COEFFICIENTS}
    options = {**BENCH_OPTIONS, "rotation": "quaternion", "prefix": AERO_PREFIX}
    return params.replace(**options, **coefficients), "the file's [aero]" if params.aero else "the aero preset's [aero]"


def _c_array(values) -> str:
    return ", ".join(float(v).hex() for v in values)


def _aero_step_rows(
    report: BenchReport,
    cc: str,
    aero_params: Parameters,
    aero_source: str,
    paper,
    tmp: Path,
    round_steps: int,
    rounds: int,
) -> None:
    """The quaternion + aero P_step against the paper-form P_step (module docstring), in
    steady flight at AERO_FLIGHT rolled by 0.01 rad with a pitch rate of -0.02 rad/s (the
    paper step from :func:`bench_operating_point`); each rotor at (1 + 0.001 i) times its trim."""
    from quadgen.codegen.build import build
    from quadgen.codegen.functions import quaternion_product_ca
    from quadgen.codegen.trim import solve_trim
    from quadgen.model.signals import SignalKind

    aero = build(aero_params, tmp / "gen_qaero", verify=False)
    model = aero.functions.model
    flight = solve_trim(aero.functions, velocity=AERO_FLIGHT)
    x = flight.x.copy()
    iq = list(model.state_indices(SignalKind.ATTITUDE_QUATERNION))
    x[iq] = np.array(quaternion_product_ca(x[iq], [np.cos(0.005), np.sin(0.005), 0.0, 0.0])).ravel()
    x[model.state_index_of(SignalKind.BODY_RATE, axis="y")] = -0.02
    u = flight.u * (1.0 + 1e-3 * np.arange(model.nu))
    paper_ns, aero_ns = _pair(cc, paper, aero, AERO_PREFIX, x, u, tmp, round_steps, rounds)
    flags = " ".join(C_BENCH_FLAGS)
    report.add(
        f"C: quaternion + aero {AERO_PREFIX}_step ({flags})",
        aero_ns,
        "ns/step",
        f"{aero_ns / paper_ns:.2f} x paper-form step",
        f"{model.nx} states, {aero_source}, flight at {AERO_FLIGHT[0]:g} m/s; paper step {paper_ns:.1f} ns in the same rounds",
    )


def _pair(cc: str, paper, other, prefix: str, x, u, tmp: Path, round_steps: int, rounds: int) -> tuple[float, float]:
    """(paper ns/step, other ns/step): sims/bench/bench_pair.c on the paper build and ``other``
    (a build of C prefix ``prefix``), the other started at (x, u), the paper at
    :func:`bench_operating_point`, the start points as exact hexadecimal literals by -D."""
    x_paper, u_paper = bench_operating_point(paper.functions, paper.trim)
    macro = prefix.upper()
    defines = {
        "BENCH_X_PAPER": _c_array(x_paper),
        "BENCH_U_PAPER": _c_array(u_paper),
        "BENCH_X_OTHER": _c_array(x),
        "BENCH_U_OTHER": _c_array(u),
        "BENCH_OTHER_HEADER": f'"{prefix}.h"',
        "BENCH_OTHER_STEP": f"{prefix}_step",
        "BENCH_OTHER_NX": f"{macro}_NX",
        "BENCH_OTHER_NU": f"{macro}_NU",
    }
    exe = tmp / f"bench_pair_{prefix}"
    _run(
        [
            cc,
            "-std=c99",
            *C_BENCH_FLAGS,
            *(f"-D{k}={v}" for k, v in defines.items()),
            f"-I{paper.out_dir}",
            f"-I{other.out_dir}",
            str(_bench_source("bench_pair.c")),
            str(paper.out_dir / "quadrotor.c"),
            str(other.out_dir / f"{prefix}.c"),
            "-o",
            str(exe),
            "-lm",
        ]
    )
    out = dict(line.split() for line in _run([str(exe), str(round_steps), str(rounds)]).stdout.splitlines())
    return float(out["paper"]), float(out["other"])


# The airframe rows: a preset, its C prefix, and what it is.
AIRFRAME_BENCH = (
    ("hexa", "quadrotor_hexa", "6 rotors along z_B"),
    ("omnicopter", "quadrotor_omni", "8 tilted rotors (PX4's omnicopter), fully actuated"),
)


def _airframe_step_rows(report: BenchReport, cc: str, paper, tmp: Path, round_steps: int, rounds: int) -> None:
    """The P_step of the hexacopter and the 8-rotor tilted omnicopter (exact form, speed inputs,
    double) against the paper-form step, from their hover trim rolled by 0.01 rad with each rotor
    at (1 + 0.001 i) times its trim speed."""
    from quadgen.codegen.build import build

    for preset, prefix, what in AIRFRAME_BENCH:
        params = load_parameters(preset).replace(rotation="exact", inputs="speed", real="double", prefix=prefix)
        other = build(params, tmp / f"gen_{prefix}", verify=False)
        model = other.functions.model
        x = model.with_attitude(other.trim.x, 0.01, 0.0, 0.0)
        u = other.trim.u * (1.0 + 1e-3 * np.arange(model.nu))
        paper_ns, ns = _pair(cc, paper, other, prefix, x, u, tmp, round_steps, rounds)
        report.add(
            f"C: {preset} {prefix}_step ({' '.join(C_BENCH_FLAGS)})",
            ns,
            "ns/step",
            f"{ns / paper_ns:.2f} x paper-form step",
            f"{what}, {model.nx} states, {model.nu} inputs, exact form; paper step {paper_ns:.1f} ns in the same rounds",
        )


def _batch_rows(
    report: BenchReport, fns, trim, lin, cmodel, n: int = BATCH_TRAJECTORIES, steps: int = BATCH_STEPS
) -> None:
    """P_simulate_feedback on n vehicles x steps RK4 steps (one step per control period) against
    CasADi's map (thread) of the same closed loop and a Python loop of single-trajectory calls."""
    from quadgen.sims import montecarlo as mc

    dt = 1e-3
    design = mc.nominal_design(fns.model.params, dt)
    rng = np.random.default_rng(1)
    x0s = np.tile(design.x_ref, (n, 1))
    x0s[:, :6] += rng.uniform(-0.2, 0.2, (n, 6))
    params = np.tile(fns.default_parameters, (n, 1)) * rng.uniform(0.95, 1.05, (n, len(fns.parameter_names)))
    args = (design.K, design.x_ref, design.u_ref, design.u_min, design.u_max, dt, 1, steps)
    work = n * steps

    def timed(fn, repeats=2):
        best = np.inf
        for _ in range(repeats):
            t0 = time.perf_counter()
            out = fn()
            best = min(best, time.perf_counter() - t0)
        return best, out

    t1, (s1, _) = timed(lambda: cmodel.simulate_feedback(x0s, *args, params=params, threads=1))
    t2, (s2, _) = timed(lambda: cmodel.simulate_feedback(x0s, *args, params=params, threads=2))
    same = bool(np.array_equal(s1, s2))
    n_ca = max(1, n // 4)  # CasADi: a quarter of the vehicles (the same work per vehicle-step)
    tc, (sc, _) = timed(
        lambda: mc.rollout_feedback(fns, x0s[:n_ca], params[:n_ca], *args, threads=2, backend="casadi"), repeats=1
    )
    agree = bool(np.array_equal(sc, s1[:n_ca]))
    n_loop = max(1, n // 4)
    u_seq = np.tile(design.u_ref, (steps, 1))

    def python_loop():
        for i in range(n_loop):  # open loop: the single-trajectory simulate has no feedback
            cmodel.simulate_p(x0s[i], u_seq, dt, params[i])

    tl, _ = timed(python_loop, repeats=1)
    ns = lambda t, w: t / w * 1e9  # noqa: E731
    c1, c2, ca_ns, loop_ns = ns(t1, work), ns(t2, work), ns(tc, n_ca * steps), ns(tl, n_loop * steps)
    scaled = f"{n:,} x {steps:,}" + ("" if (n, steps) == (10_000, 1_000) else " (scaled down from 10,000 x 1,000)")
    report.add("C batch: simulate_feedback, 1 thread", c1, "ns/veh-step", "1 (baseline)", scaled)
    report.add(
        "C batch: simulate_feedback, 2 threads",
        c2,
        "ns/veh-step",
        f"{c1 / c2:.2f} x 1 thread",
        f"identical to 1 thread: {same}",
    )
    report.add(
        "CasADi map (thread, 2) of the same loop",
        ca_ns,
        "ns/veh-step",
        f"{ca_ns / c2:.1f} x slower than C 2 thr",
        f"{n_ca:,} vehicles; C equals it bit for bit: {agree}",
    )
    report.add(
        "Python loop of C simulate_p",
        loop_ns,
        "ns/veh-step",
        f"{loop_ns / c1:.2f} x the 1-thread batch",
        f"{n_loop:,} single-trajectory calls (open loop)",
    )
    report.checks.append(
        (
            f"C batch >= {TARGET_BATCH_SPEEDUP:g} x CasADi map (both 2 threads)",
            ca_ns >= TARGET_BATCH_SPEEDUP * c2,
            f"{ca_ns / c2:.1f} x",
        )
    )
    report.checks.append(
        (
            f"C batch scales >= {TARGET_BATCH_SCALING:g} x from 1 to 2 threads",
            c1 >= TARGET_BATCH_SCALING * c2,
            f"{c1 / c2:.2f} x",
        )
    )
    samples = max(1, n // 10)
    mc.rollout_feedback(fns, x0s[:1], params[:1], *args[:-1], 1)  # compile (cached) outside the timing
    for threads in (1, 2):
        t, _ = timed(
            lambda threads=threads: mc.rollout_feedback(
                fns, x0s[:samples], params[:samples], *args[:-1], 1000, threads=threads
            ),
            repeats=1,
        )
        report.add(
            f"Monte Carlo rollouts (1 s at 1 ms), {threads} thread(s)",
            samples / t,
            "samples/s",
            "",
            "the study's rollout backend only (no sampling or statistics)",
        )


def _best_wall_time(cmd: list[str], repeats: int = 5) -> float:
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        _run(cmd)
        best = min(best, time.perf_counter() - t0)
    return best


def _cli_startup(report: BenchReport) -> None:
    """Wall time of the light commands in a fresh process, best of 5, against ``python -c pass``."""
    bare = _best_wall_time([sys.executable, "-c", "pass"])
    report.add("Python: interpreter start-up (python -c pass)", bare * 1e3, "ms", "1 (baseline)")
    slowest = 0.0
    for argv in CLI_LIGHT_COMMANDS:
        seconds = _best_wall_time([sys.executable, "-m", "quadgen.sims.cli", *argv])
        slowest = max(slowest, seconds)
        report.add(f"CLI: quadgen {' '.join(argv)}", seconds * 1e3, "ms", f"{seconds / bare:.1f} x start-up")
    report.checks.append(
        (
            f"--help, params and <cmd> --help under {TARGET_CLI_SECONDS:g} s",
            slowest < TARGET_CLI_SECONDS,
            f"slowest {slowest:.3f} s",
        )
    )


def _study(report, params, fns, cmodel, simulate, thrust_schedule) -> None:
    from scipy.integrate import solve_ivp

    pulses = (ThrustPulse(0.0, 2.0, 19.8),)
    t_end = 16.0
    ref = VerticalMotion(pulses, m=params["m"], g=params["g"])
    t_eval = np.linspace(0.0, t_end, 1601)
    z_ref = ref.state(t_eval)[0]
    schedule = thrust_schedule(fns, pulses, t_end)
    u_on, u_off = np.array(schedule[0].u), np.array(schedule[1].u)
    f = fns.dynamics

    def rhs(t, x):
        return np.array(f(x, u_on if t < 2.0 else u_off)).ravel()

    t0 = time.perf_counter()
    sol = solve_ivp(rhs, (0.0, t_end), np.zeros(fns.model.nx), t_eval=t_eval, rtol=1e-8, atol=1e-8)
    ivp_s = time.perf_counter() - t0
    iz = fns.model.state_index("z")  # altitude [m], by its documented name
    ivp_err = float(np.max(np.abs(sol.y[iz] - z_ref)))
    t0 = time.perf_counter()
    run = simulate(fns, np.zeros(fns.model.nx), schedule, t_end, dt=0.01)
    cv_s = time.perf_counter() - t0
    cv_err = float(np.max(np.abs(run.state("z") - ref.state(run.t)[0])))
    dt = 1e-3
    n = int(round(t_end / dt))
    useq = np.array([u_on if k * dt < 2.0 else u_off for k in range(n)])
    t0 = time.perf_counter()
    xs = cmodel.simulate(np.zeros(fns.model.nx), useq, dt)
    c_s = time.perf_counter() - t0
    c_err = float(np.max(np.abs(xs[:, iz] - ref.state(np.arange(n + 1) * dt)[0])))
    report.add(
        "16 s study: solve_ivp RK45 (rtol 1e-8)",
        ivp_s * 1e3,
        "ms",
        "1 (baseline)",
        f"max |z error| {ivp_err:.2e} m, {sol.nfev} evaluations",
    )
    report.add(
        "16 s study: quadgen CVODES (rtol 1e-12)",
        cv_s * 1e3,
        "ms",
        f"{ivp_s / cv_s:.1f} x faster",
        f"max |z error| {cv_err:.2e} m, switch hit exactly",
    )
    report.add(
        f"16 s study: C simulate, RK4 dt {dt:g} s",
        c_s * 1e3,
        "ms",
        f"{ivp_s / c_s:.0f} x faster",
        f"max |z error| {c_err:.2e} m",
    )
