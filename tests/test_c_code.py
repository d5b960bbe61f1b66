"""The generated C: committed output is current, strict compilation, agreement with CasADi,
sanitizers, a hover program, error codes, atomic and byte-identical regeneration."""

import difflib
import filecmp
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from conftest import ALL_CONFIGURATIONS, config_id
from quadgen.codegen.build import build, random_operating_points
from quadgen.codegen.c_runtime import WARNING_FLAGS, CModel
from quadgen.model import load_parameters

REPO = Path(__file__).resolve().parents[1]
C_TESTS = Path(__file__).parent / "c"
N_POINTS = 1000
FLOAT_EPS = float(np.finfo(np.float32).eps)
# Double: the C performs CasADi's operations in CasADi's order, so agreement is to rounding.
DOUBLE_RTOL = 1e-12
# Float: float32 rounding through chains of ~100 operations; 64 eps_f = 7.6e-6 relative to the
# row's scale (measured: at most 6.5e-7).
FLOAT_RTOL = 64 * FLOAT_EPS
CONFIGS = [dict(c, real=r) for c in ALL_CONFIGURATIONS for r in ("double", "float")]


def cfg_id(c):
    return f"{config_id(c)}-{c['real']}"


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    cache = {}

    def make(**options):
        key = tuple(sorted(options.items()))
        if key not in cache:
            out = tmp_path_factory.mktemp("build") / "generated"
            result = build(load_parameters().replace(**options), out)
            m = result.functions.model
            cache[key] = (result, CModel(out / "quadrotor.c", "quadrotor", options.get("real", "double"), m.nx, m.nu))
        return cache[key]

    return make


def test_generated_folder_is_current(tmp_path):
    """SymForce-style: regenerate the default preset and compare file list and every file."""
    fresh = tmp_path / "generated"
    build(load_parameters(), fresh)
    committed = REPO / "generated"
    fix = "run `quadgen build` in the repository root and commit generated/"
    assert committed.is_dir(), f"generated/ is missing; {fix}"
    want, have = sorted(p.name for p in fresh.iterdir()), sorted(p.name for p in committed.iterdir())
    assert have == want, f"generated/ holds {have}, the build writes {want}; {fix}"
    for name in want:
        a, b = (committed / name).read_bytes(), (fresh / name).read_bytes()
        if a != b:
            diff = "".join(difflib.unified_diff(a.decode(errors="replace").splitlines(True)[:4000],
                                                b.decode(errors="replace").splitlines(True)[:4000],
                                                f"generated/{name} (committed)", f"{name} (regenerated)", n=2))
            pytest.fail(f"generated/{name} is stale; {fix}\n{diff[:6000]}")


def test_build_is_byte_identical(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    build(load_parameters().replace(rotation="exact", inputs="voltage", inductance=True), a, verify=False)
    build(load_parameters().replace(rotation="exact", inputs="voltage", inductance=True), b, verify=False)
    cmp = filecmp.dircmp(a, b)
    assert not cmp.diff_files and not cmp.left_only and not cmp.right_only
    assert all(filecmp.cmp(a / f, b / f, shallow=False) for f in cmp.common_files)


@pytest.mark.parametrize("compiler", ["gcc", "clang"])
@pytest.mark.parametrize("config", [CONFIGS[0], CONFIGS[-1], CONFIGS[5], CONFIGS[10]], ids=cfg_id)
def test_compiles_cleanly_standalone(built, compiler, config, tmp_path):
    result, _ = built(**config)
    assert shutil.which(compiler), f"{compiler} is required (.ci/run installs it)"
    src = result.out_dir / "quadrotor.c"
    # Beyond the promised flags: no implicit conversions, and a float build does no double
    # arithmetic (a Cortex-M4F has a single-precision FPU only).
    extra = ["-Wconversion"] + (["-Wdouble-promotion"] if config["real"] == "float" else [])
    proc = subprocess.run([compiler, *WARNING_FLAGS, *extra, "-c", str(src), "-o", str(tmp_path / "q.o")],
                          capture_output=True, text=True)
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr
    # No heap, no mutable globals: only text and read-only data in the object.
    text = src.read_text()
    for word in ("malloc", "calloc", "realloc", "free(", "static double", "static float"):
        assert word not in text
    syms = subprocess.run(["nm", str(tmp_path / "q.o")], capture_output=True, text=True, check=True).stdout
    kinds = {line.split()[-2] for line in syms.splitlines() if len(line.split()) >= 2}
    assert not kinds & {"B", "b", "D", "d", "C"}, syms


def _scale(values):
    return np.maximum(np.abs(values), np.max(np.abs(values), axis=0, keepdims=True))


@pytest.mark.parametrize("config", CONFIGS, ids=cfg_id)
def test_c_matches_casadi_at_random_points(built, config):
    result, c = built(**config)
    fns = result.functions
    rtol = DOUBLE_RTOL if config["real"] == "double" else FLOAT_RTOL
    xs, us = random_operating_points(fns, result.trim, N_POINTS, seed=42)
    want = np.array(fns.dynamics.map(N_POINTS)(xs.T, us.T)).T
    got = np.array([c.dynamics(x, u) for x, u in zip(xs, us)], dtype=float)
    assert np.all(np.abs(got - want) <= rtol * _scale(want))

    dt = 0.5 * min(result.linear.max_stable_dt, 0.01)
    want = np.array(fns.step.map(N_POINTS)(xs.T, us.T, dt)).T
    got = np.array([c.step(x, u, dt) for x, u in zip(xs, us)], dtype=float)
    assert np.all(np.abs(got - want) <= rtol * _scale(want))

    nx = fns.model.nx
    A_all, B_all = (np.array(m) for m in fns.jacobian.map(N_POINTS)(xs.T, us.T))
    A_want = A_all.reshape(nx, N_POINTS, nx).transpose(1, 0, 2)
    B_want = B_all.reshape(nx, N_POINTS, fns.model.nu).transpose(1, 0, 2)
    pairs = [c.jacobian(x, u) for x, u in zip(xs, us)]
    A_got = np.array([p[0] for p in pairs], dtype=float)
    B_got = np.array([p[1] for p in pairs], dtype=float)
    for got_m, want_m in ((A_got, A_want), (B_got, B_want)):
        assert np.all(np.abs(got_m - want_m) <= rtol * _scale(want_m.reshape(N_POINTS, -1)).reshape(want_m.shape))

    # simulate: 0.2 s from each of a few points (short enough that no run tumbles into the
    # theta = pi/2 singularity of the exact form) under a varying input sequence.
    n, dt = 200, min(1e-3, dt)
    for x0, u0 in zip(xs[:5], us[:5]):
        useq = np.tile(u0, (n, 1)) * np.linspace(0.98, 1.02, n)[:, None]
        if config["inputs"] == "wrench":
            useq = np.tile(u0, (n, 1))
        got = c.simulate(x0, useq, dt).astype(float)
        ref = [x0]
        for u in useq:
            ref.append(np.array(fns.step(ref[-1], u, dt)).ravel())
        ref = np.array(ref)
        assert np.all(np.isfinite(ref))
        # Error grows at most linearly in the steps of a stable-step integration.
        assert np.all(np.abs(got - ref) <= n * rtol * _scale(ref))


def test_jacobian_layout_is_row_major(built):
    result, c = built(rotation="paper", inputs="speed", frame="plus", inductance=False, real="double")
    A, B = c.jacobian(result.trim.x, result.trim.u)
    m = result.functions.model
    assert A[m.state_index("x_dot"), m.state_index("theta")] == pytest.approx(9.81, rel=1e-12)
    assert B[m.state_index("phi_dot"), m.input_index("Omega_4")] > 0
    np.testing.assert_array_equal(A, result.linear.A)


def _compile_program(result, program: Path, tmp_path: Path, compiler="gcc", extra=()):
    exe = tmp_path / program.stem
    cmd = [compiler, *WARNING_FLAGS, *extra, f"-I{result.out_dir}", str(program), str(result.out_dir / "quadrotor.c"),
           "-o", str(exe), "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return exe


@pytest.mark.parametrize("config", [CONFIGS[2], CONFIGS[3], CONFIGS[-2], CONFIGS[-3], CONFIGS[9]], ids=cfg_id)
def test_hover_program_stays_at_trim_for_10_s(built, config, tmp_path):
    result, _ = built(**config)
    exe = _compile_program(result, C_TESTS / "hover_check.c", tmp_path)
    dt = min(0.01, 0.5 * result.linear.max_stable_dt)
    # The trim residual (<= 1e-12 scaled; a few ulps of each term) drives a drift of at most
    # 0.5 * r * t^2 over t = 10 s; in float the residual is a few float ulps of g.
    eps = float(np.finfo(np.float64 if config["real"] == "double" else np.float32).eps)
    tolerance = 0.5 * (64 * eps * 9.81) * 10.0**2
    proc = subprocess.run([str(exe), f"{dt:.17g}", f"{tolerance:.17g}"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "max |x - x_trim|" in proc.stdout


@pytest.mark.parametrize("compiler", ["gcc", "clang"])
@pytest.mark.parametrize("config", [CONFIGS[0], CONFIGS[7], CONFIGS[-1], CONFIGS[12]], ids=cfg_id)
def test_sanitizers(built, compiler, config, tmp_path):
    result, _ = built(**config)
    exe = _compile_program(result, C_TESTS / "sanitize_harness.c", tmp_path, compiler,
                           ("-g", "-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-fno-omit-frame-pointer"))
    proc = subprocess.run([str(exe)], capture_output=True, text=True,
                          env={"ASAN_OPTIONS": "detect_leaks=1:abort_on_error=0", "PATH": "/usr/bin:/bin"})
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "all checks passed" in proc.stdout and "runtime error" not in proc.stderr


def test_mixer_runs_once_per_step(built):
    result, _ = built(rotation="exact", inputs="speed", frame="x", inductance=False, real="double")
    text = (result.out_dir / "quadrotor.c").read_text()
    rk4 = text[text.index("static void quadrotor_rk4("):text.index("static int quadrotor_dt_invalid")]
    assert "input_stage" not in rk4 and rk4.count("quadrotor_state_stage(") == 4
    step = text[text.index("int quadrotor_step("):text.index("int quadrotor_jacobian(")]
    assert step.count("quadrotor_input_stage(") == 1


def test_python_access_error_codes(built):
    import ctypes

    result, c = built(rotation="paper", inputs="speed", frame="plus", inductance=False, real="double")
    x, u = result.trim.x, result.trim.u
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(Exception, match="error code 2"):
            c.step(x, u, bad)
    step = c.raw("step")
    out = np.empty(12)
    ptr = ctypes.POINTER(ctypes.c_double)
    assert step(None, u.ctypes.data_as(ptr), 0.01, out.ctypes.data_as(ptr)) == 1
    simulate = c.raw("simulate")
    assert simulate(x.ctypes.data_as(ptr), u.ctypes.data_as(ptr), -1, 0.01, out.ctypes.data_as(ptr)) == 3


def test_custom_prefix(tmp_path):
    """Function names use P in lower case, macros in upper case; files are P.h and P.c."""
    out = tmp_path / "g"
    result = build(load_parameters().replace(prefix="MyQuad", real="float"), out)
    assert sorted(p.name for p in out.glob("*.[ch]")) == ["myquad.c", "myquad.h"]
    header = (out / "myquad.h").read_text()
    assert "typedef float myquad_real;" in header and "#define MYQUAD_NX 12" in header
    assert "int myquad_step(const myquad_real x[MYQUAD_NX]" in header and "MYQUAD_STATE_PSI_DOT" in header
    m = result.functions.model
    c = CModel(out / "myquad.c", "MyQuad", "float", m.nx, m.nu)
    np.testing.assert_allclose(c.dynamics(result.trim.x, result.trim.u), 0.0, atol=64 * FLOAT_EPS * 9.81)
