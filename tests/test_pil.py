"""Processor-in-the-loop: the float build of the generated step on an emulated Cortex-M4F.

The generated quadrotor.c (real = "float") is cross-compiled as an embedded user would build
it (arm-none-eabi-gcc -mcpu=cortex-m4 -mfpu=fpv4-sp-d16 -mfloat-abi=hard -Os, newlib's libm),
linked with the start-up, linker script and main.c of tests/pil/, and run under QEMU's
mps2-an386 machine.  The program steps a reference set written here as a C header and prints
the resulting floats as hex bits through semihosting; its exit status reaches the host.

Reference set: PIL_N_POINTS seeded operating points around hover (random_operating_points),
each stepped once by dt = 1 ms, and a trajectory of PIL_STEPS steps from a tilted, rotating
state under a constant input with a rotor-speed differential.  The target's numbers are
compared with CasADi in double at the same (float-rounded) states, inputs and dt.

The target is built twice: with -ffp-contract=off (ISO C's default, what -std=c99 gives) and
with -ffp-contract=fast (GNU C's default, so a user's gnu11 build): the Cortex-M4F then fuses
a*b + c into vfma, which rounds once instead of twice.  The bounds below hold for both.

Bit-identity with the host float build is not claimed: with contraction off the target and an
x86-64 build of the same file differ only through libm (newlib's sinf/cosf and glibc's differ
by 1 ulp at about 7 % of the arguments here), in 4 of the 3,072 point results (1 ulp), and
the trajectory happens to match bit for bit; with contraction on, in 4 % of the point results
and 61 % of the trajectory's (at most 1.2e-6).  So the reference is CasADi, not the host build.
"""

import re
import shutil
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from helpers import FLOAT_EPS, FLOAT_RTOL
from quadgen.codegen.build import build, random_operating_points
from quadgen.codegen.c_runtime import WARNING_FLAGS
from quadgen.model import load_parameters

PIL = Path(__file__).parent / "pil"
TOOLS = ("arm-none-eabi-gcc", "arm-none-eabi-objdump", "arm-none-eabi-nm", "qemu-system-arm")
INSTALL = (
    "install the Debian packages gcc-arm-none-eabi, libnewlib-arm-none-eabi and qemu-system-arm "
    "(`apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm`; .ci/run does this)"
)
TARGET_FLAGS = ("-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard", "-Os")
CONTRACTIONS = ("off", "fast")  # -ffp-contract
QEMU = ("qemu-system-arm", "-M", "mps2-an386", "-nographic", "-monitor", "none", "-semihosting")
QEMU_TIMEOUT = 60.0  # [s]; the run takes well under a second, a hang must not stall the suite

PIL_N_POINTS = 256
PIL_SEED = 9
PIL_STEPS = 500
DT = float(np.float32(1e-3))  # [s] the float the target receives (1e-3 is not a float)
# One float step against CasADi in double: FLOAT_RTOL of tests/helpers.py, float32 rounding
# through chains of ~100 operations, 64 eps_f relative to the row's scale.

# Footprint limits for a small Cortex-M4F (64 KiB of flash: the plant model with its libm
# under 10 %), above the measured numbers (docs/how-to/pil.md).  Code: quadrotor_step
# with everything it calls in the linked image, 882 bytes of quadrotor.c functions plus 3,282 of
# newlib's sinf/cosf (1,660 of them the Payne-Hanek reduction for huge angles); a float build
# that slipped into double (soft-float __aeabi_d* calls, double libm) would exceed 6 KiB.
# Stack: 416 bytes by -fstack-usage along the quadrotor.c chain; painted at run time with libm
# included, 416 at a point near hover and 892 at angles of 1e4 rad (a yaw wound up over
# 1,600 turns: newlib's Payne-Hanek argument reduction).
CODE_LIMIT_GENERATED = 2048  # [bytes] the quadrotor_* functions
CODE_LIMIT = 6144  # [bytes] quadrotor_step and all its callees, libm included
STACK_LIMIT = 1024  # [bytes]


@dataclass(frozen=True)
class PilRun:
    points_x: np.ndarray  # (N, NX) float-rounded states sent to the target
    points_u: np.ndarray  # (N, NU) float-rounded inputs
    points_next: np.ndarray  # (N, NX) the target's x_next
    traj_x0: np.ndarray
    traj_u: np.ndarray
    trajectory: np.ndarray  # (PIL_STEPS + 1, NX) the target's states, row 0 = start
    error_codes: tuple[int, int]  # quadrotor_step's return for dt = 0 and for x = NULL
    painted_stack: int  # [bytes] used by one quadrotor_step call on the target
    painted_stack_large: int  # [bytes] the same at angles of 1e4 rad (libm's deepest path)
    header: Path  # the generated quadrotor.h
    elf: Path
    su: Path  # -fstack-usage of quadrotor.c as compiled for the target
    functions: object  # quadgen ModelFunctions (CasADi)
    seconds: float  # QEMU's wall time


def _require_tools():
    missing = [t for t in TOOLS if shutil.which(t) is None]
    if missing:
        pytest.fail(f"processor-in-the-loop needs {', '.join(missing)}: {INSTALL}")


def _c_floats(values) -> str:
    """Exact C99 hex-float literals of float32 values."""
    return ", ".join(f"{float(v).hex()}f" for v in np.asarray(values, dtype=np.float32).ravel())


def _reference_header(xs, us, x0, u, x_large) -> str:
    nx, nu = xs.shape[1], us.shape[1]
    rows_x = ",\n  ".join("{" + _c_floats(r) + "}" for r in xs)
    rows_u = ",\n  ".join("{" + _c_floats(r) + "}" for r in us)
    return (
        f"/* pil_reference.h: reference set for tests/pil/main.c, written by tests/test_pil.py. */\n"
        f"#define PIL_N_POINTS {len(xs)}\n"
        f"#define PIL_TRAJECTORY_STEPS {PIL_STEPS}\n"
        f"#define PIL_DT {DT.hex()}f /* [s] float(1e-3) */\n"
        f'#if QUADROTOR_NX != {nx} || QUADROTOR_NU != {nu}\n#error "layout differs from the test\'s model"\n#endif\n'
        f"static const quadrotor_real pil_points_x[PIL_N_POINTS][QUADROTOR_NX] = {{\n  {rows_x}\n}};\n"
        f"static const quadrotor_real pil_points_u[PIL_N_POINTS][QUADROTOR_NU] = {{\n  {rows_u}\n}};\n"
        f"static const quadrotor_real pil_trajectory_x0[QUADROTOR_NX] = {{{_c_floats(x0)}}};\n"
        f"static const quadrotor_real pil_trajectory_u[QUADROTOR_NU] = {{{_c_floats(u)}}};\n"
        f"static const quadrotor_real pil_stack_x[QUADROTOR_NX] = {{{_c_floats(x_large)}}};\n"
    )


def _run(cmd, **kw):
    proc = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, **kw)
    assert proc.returncode == 0, f"{' '.join(map(str, cmd))} failed ({proc.returncode}):\n{proc.stdout}{proc.stderr}"
    return proc


def _floats(hex_words) -> np.ndarray:
    return np.array([int(w, 16) for w in hex_words], dtype=np.uint32).view(np.float32).astype(float)


def _run_on_target(tmp: Path, contract: str) -> PilRun:
    _require_tools()
    result = build(load_parameters().replace(real="float"), tmp / "generated")
    fns, trim, m = result.functions, result.trim, result.functions.model
    xs, us = random_operating_points(fns, trim, PIL_N_POINTS, PIL_SEED)
    xs, us = (a.astype(np.float32).astype(float) for a in (xs, us))
    x0 = trim.x.copy()  # tilted and rotating, moving; the rotor-speed differential keeps it turning
    for name, value in (
        ("phi", 0.3),
        ("theta", -0.2),
        ("psi", 0.4),
        ("phi_dot", 0.5),
        ("theta_dot", -0.3),
        ("psi_dot", 0.2),
        ("x_dot", 1.0),
        ("z_dot", -0.5),
    ):
        x0[m.state_index(name)] = value
    u = trim.u * (1.0 + np.array([0.01, -0.005, 0.0, 0.005])[: m.nu])
    x0, u = (a.astype(np.float32).astype(float) for a in (x0, u))
    x_large = x0.copy()
    for name in ("phi", "theta", "psi"):
        x_large[m.state_index(name)] = 1e4
    (tmp / "pil_reference.h").write_text(_reference_header(xs, us, x0, u, x_large))

    gcc = "arm-none-eabi-gcc"
    inc = [f"-I{result.out_dir}", f"-I{tmp}"]
    strict = [*WARNING_FLAGS, f"-ffp-contract={contract}"]
    # quadrotor.c exactly as an embedded user compiles it, the one file of the plant (the host
    # batches' quadrotor_batch.c stay out); -fstack-usage writes quadrotor.su.
    compile_plant = [
        gcc,
        *TARGET_FLAGS,
        *strict,
        "-fstack-usage",
        "-ffunction-sections",
        *inc,
        "-c",
        result.out_dir / "quadrotor.c",
        "-o",
        tmp / "quadrotor.o",
    ]
    assert [a for a in compile_plant if str(a).endswith(".c")] == [result.out_dir / "quadrotor.c"]
    _run(compile_plant)
    elf = tmp / "pil.elf"
    _run(
        [
            gcc,
            *TARGET_FLAGS,
            *strict,
            *inc,
            "--specs=rdimon.specs",
            "-nostartfiles",
            "-T",
            PIL / "mps2_an386.ld",
            "-Wl,--gc-sections",
            PIL / "startup.c",
            PIL / "main.c",
            tmp / "quadrotor.o",
            "-lm",
            "-o",
            elf,
        ]
    )
    start = time.perf_counter()
    try:
        proc = subprocess.run([*QEMU, "-kernel", str(elf)], capture_output=True, text=True, timeout=QEMU_TIMEOUT)
    except subprocess.TimeoutExpired:
        pytest.fail(f"QEMU did not finish within {QEMU_TIMEOUT} s (the program must exit through semihosting)")
    seconds = time.perf_counter() - start
    assert proc.returncode == 0, f"target exited with {proc.returncode}:\n{proc.stdout[-2000:]}{proc.stderr}"
    lines = proc.stdout.splitlines()
    assert lines and lines[-1] == "DONE", proc.stdout[-2000:]
    rows = {tag: [] for tag in "PT"}
    for line in lines:
        if line[:1] in rows:
            tag, index, *words = line.split()
            assert int(index, 16) == len(rows[tag]) and len(words) == m.nx, line
            rows[tag].append(_floats(words))
    (stack_line,) = [ln for ln in lines if ln.startswith("S ")]
    (codes_line,) = [ln for ln in lines if ln.startswith("E ")]
    stack, stack_large = (int(w, 16) for w in stack_line.split()[1:])
    return PilRun(
        xs,
        us,
        np.array(rows["P"]),
        x0,
        u,
        np.array(rows["T"]),
        tuple(int(w, 16) for w in codes_line.split()[1:]),
        stack,
        stack_large,
        result.out_dir / "quadrotor.h",
        elf,
        tmp / "quadrotor.su",
        fns,
        seconds,
    )


@pytest.fixture(scope="module")
def pil(tmp_path_factory):
    """The target runs, made on first use inside a test, so that a missing tool fails that test."""
    cache = {}

    def get(contract: str) -> PilRun:
        if contract not in cache:
            cache[contract] = _run_on_target(tmp_path_factory.mktemp(f"pil-contract-{contract}"), contract)
        return cache[contract]

    return get


def _row_bound(want: np.ndarray) -> np.ndarray:
    """FLOAT_RTOL * (|want| + max|want| over the row + 1): the float bound of tests/helpers.py."""
    return FLOAT_RTOL * (np.abs(want) + np.max(np.abs(want), axis=-1, keepdims=True) + 1.0)


def _increment_bound(x: np.ndarray, want: np.ndarray) -> np.ndarray:
    """A float step's error bound from its last operation, x_next = x + increment.

    The addition rounds once, by at most eps/2 |x_next| (eps |x_next| is taken); the increment
    dt (k1 + 2 k2 + 2 k3 + k4) / 6 is a float evaluation of the dynamics scaled by dt, so it
    carries the dynamics' bound with the row scale times dt: FLOAT_RTOL (|D| + max|D| + dt),
    D = x_next - x.  The rounding of the RK4 stage states moves the k's by L eps |x|, which
    dt L << 1 makes negligible.  At dt = 1 ms this is about 60 times tighter than _row_bound.
    """
    d = np.abs(want - x)
    return FLOAT_EPS * np.abs(want) + FLOAT_RTOL * (d + np.max(d, axis=-1, keepdims=True) + DT)


@pytest.mark.parametrize("contract", CONTRACTIONS)
def test_target_step_matches_casadi_at_seeded_points(pil, contract):
    run = pil(contract)
    n = len(run.points_x)
    assert run.points_next.shape == (PIL_N_POINTS, run.functions.model.nx)
    want = np.array(run.functions.step.map(n)(run.points_x.T, run.points_u.T, DT)).T
    err = np.abs(run.points_next - want)
    assert np.all(err <= _row_bound(want)), f"max deviation {np.max(err / _row_bound(want)):.3g} x the bound"
    tight = _increment_bound(run.points_x, want)  # measured: at most 0.2 of it
    assert np.all(err <= tight), f"max deviation {np.max(err / tight):.3g} x the increment bound"
    # Not vacuous: every point moved, by more than its rounding (the check sees the dynamics).
    assert np.all(np.max(np.abs(want - run.points_x), axis=1) > 1e3 * FLOAT_EPS)


@pytest.mark.parametrize("contract", CONTRACTIONS)
def test_target_trajectory_within_propagated_float_bound(pil, contract):
    """500 steps from a tilted state, against CasADi in double from the same float start.

    The float error e_k = x_k(target) - x_k(CasADi) obeys, to first order,
        e_{k+1} = Phi_k e_k + d_{k+1},  Phi_k = d step / d x at x_k,  |d| <= the one-step bound,
    so |e_k| <= E_k elementwise, with E_0 = 0 and E_{k+1} = |Phi_k| E_k + d_max(x_k, x_{k+1}),
    d_max the increment bound of one step (checked at the seeded points).  Phi_k is the exact
    Jacobian of CasADi's RK4 step along the reference trajectory.  Measured: the error reaches
    at most 0.27 of E_k, and E_500 is 1e-4 to 4e-4 of |x_500|.
    """
    run = pil(contract)
    fns, n = run.functions, PIL_STEPS
    ref = [run.traj_x0]
    for _ in range(n):
        ref.append(np.array(fns.step(ref[-1], run.traj_u, DT)).ravel())
    ref = np.array(ref)
    assert run.trajectory.shape == ref.shape
    assert np.all(np.isfinite(ref)) and np.all(np.isfinite(run.trajectory))

    nx, nu = fns.model.nx, fns.model.nu
    x, u = ca.MX.sym("x", nx), ca.MX.sym("u", nu)
    phi = ca.Function("phi", [x, u], [ca.jacobian(fns.step(x, u, DT), x)]).map(n)
    phis = np.array(phi(ref[:-1].T, np.tile(run.traj_u, (n, 1)).T)).reshape(nx, n, nx).transpose(1, 0, 2)
    bound = np.zeros_like(ref)
    for k in range(n):
        bound[k + 1] = np.abs(phis[k]) @ bound[k] + _increment_bound(ref[k], ref[k + 1])
    err = np.abs(run.trajectory - ref)
    assert np.all(err <= bound), f"max deviation {np.max(err / np.maximum(bound, 1e-300)):.3g} x the bound"
    # The manoeuvre is not trivial: the attitude changes by more than 0.1 rad.
    angles = [fns.model.state_index(s) for s in ("phi", "theta", "psi")]
    assert np.max(np.abs(ref[-1, angles] - ref[0, angles])) > 0.1


@pytest.mark.parametrize("contract", CONTRACTIONS)
def test_target_error_codes(pil, contract):
    run = pil(contract)
    header = run.header.read_text()
    code = {
        name: int(re.search(rf"#define QUADROTOR_{name}\s+(\d+)", header).group(1)) for name in ("ERR_DT", "ERR_NULL")
    }
    assert run.error_codes == (code["ERR_DT"], code["ERR_NULL"])  # dt = 0, then x = NULL


def _call_graph(elf: Path) -> dict[str, set[str]]:
    """Direct calls and tail calls (bl, b.w, ...) of every function in the linked image."""
    text = _run(["arm-none-eabi-objdump", "-d", "--no-show-raw-insn", elf]).stdout
    graph, current = {}, None
    for line in text.splitlines():
        head = re.match(r"^[0-9a-f]+ <([^>]+)>:$", line)
        if head:
            current = head.group(1)
            graph[current] = set()
            continue
        call = re.search(r"\s(?:bl|b|b\.w|b\.n|b[a-z]{2}(?:\.[wn])?)\s+[0-9a-f]+ <([^>+]+)>", line)
        if call and current and call.group(1) != current:
            graph[current].add(call.group(1))
    return graph


def _reachable(graph, root):
    seen, todo = set(), [root]
    while todo:
        f = todo.pop()
        if f not in seen:
            seen.add(f)
            todo.extend(graph.get(f, ()))
    return seen


def footprint(run: PilRun) -> dict:
    """Code of quadrotor_step and everything it calls in the linked image, and its stack."""
    graph = _call_graph(run.elf)
    sizes = {}
    for line in _run(["arm-none-eabi-nm", "-S", "--defined-only", run.elf]).stdout.splitlines():
        parts = line.split()
        if len(parts) == 4 and parts[2] in "tTwW":
            sizes[parts[3]] = int(parts[1], 16)
    callees = _reachable(graph, "quadrotor_step")
    frames = {}
    for line in run.su.read_text().splitlines():
        m = re.match(r".*:(\w+)\s+(\d+)\s+(\w+)", line)
        if m:
            assert m.group(3) == "static", line  # no variable-length frames
            frames[m.group(1)] = int(m.group(2))

    def deepest(f, path=()):  # worst static chain through the functions of quadrotor.c
        assert f not in path, f"recursion through {f}"
        own = [g for g in graph.get(f, ()) if g in frames]
        return frames.get(f, 0) + max((deepest(g, path + (f,)) for g in own), default=0)

    return {
        "callees": sorted(callees),
        "code": sum(sizes[f] for f in callees),
        "code_quadrotor": sum(sizes[f] for f in callees if f.startswith("quadrotor_")),
        "static_stack": deepest("quadrotor_step"),
        "painted_stack": max(run.painted_stack, run.painted_stack_large),
    }


@pytest.mark.parametrize("contract", CONTRACTIONS)
def test_target_code_size_and_stack(pil, contract):
    run = pil(contract)
    fp = footprint(run)
    callees = set(fp["callees"])
    assert {"quadrotor_step", "sinf", "cosf"} <= callees, fp["callees"]
    # The image holds the plant only: nothing of the host batches (quadrotor_batch.c) or OpenMP.
    symbols = _run(["arm-none-eabi-nm", "--defined-only", run.elf]).stdout
    assert not re.search(r"simulate_batch|simulate_feedback|GOMP_|omp_", symbols)
    # Single precision throughout: no soft-float double helpers, no double libm.
    assert not {f for f in callees if f.startswith("__aeabi_d") or f in ("sin", "cos", "sqrt")}, fp["callees"]
    assert 0 < fp["code_quadrotor"] <= CODE_LIMIT_GENERATED, fp
    assert fp["code"] <= CODE_LIMIT, fp
    assert 0 < fp["static_stack"] <= STACK_LIMIT, fp
    # Painting sees the whole chain, libm too; at huge angles libm reduces the argument with
    # a 364-byte frame, so that run lies above the static chain of quadrotor.c alone.
    assert 0 < run.painted_stack <= run.painted_stack_large <= STACK_LIMIT, fp
    assert fp["static_stack"] < run.painted_stack_large, fp
