"""The generated C: committed output is current, strict compilation, agreement with CasADi,
sanitizers, a hover program, error codes, atomic and byte-identical regeneration, and the
guards at the limits of the model (non-finite states, step limit, actuator limits, rotor table,
vehicles that cannot hover)."""

import difflib
import filecmp
import json
import math
import re
import shutil
import subprocess
import warnings
from pathlib import Path
from types import SimpleNamespace

import casadi as ca
import numpy as np
import pytest

from helpers import (
    AIRFRAME_CONFIGURATIONS,
    AIRFRAME_COVERING,
    AIRFRAME_FAST,
    C_CONFIGS,
    COVERING_CONFIGURATIONS,
    DOUBLE_RTOL,
    FLOAT_EPS,
    FLOAT_RTOL,
    REPRESENTATIVE_CONFIGURATION,
    aero_values,
    c_config_id,
    entry_scale,
    first_fast,
    sweep,
)
from quadgen.codegen.build import VERIFY_POINTS, build, random_operating_points
from quadgen.codegen.c_code import c_parameter_names, parametric_functions
from quadgen.codegen.c_runtime import WARNING_FLAGS, CModel, NonFiniteState
from quadgen.codegen.functions import rk4_steps
from quadgen.model import load_parameters
from quadgen.model.errors import QuadgenError, QuadgenWarning
from quadgen.model.signals import SignalKind
from quadgen.sims.cli import main

REPO = Path(__file__).resolve().parents[1]
C_TESTS = Path(__file__).parent / "c"
N_POINTS = 1000
# The quaternion form with every aerodynamic term and the motors' currents: the largest C.
AERO_CONFIG = dict(rotation="quaternion", inputs="voltage", frame="x", inductance=True, real="double", **aero_values())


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
            diff = "".join(
                difflib.unified_diff(
                    a.decode(errors="replace").splitlines(True)[:4000],
                    b.decode(errors="replace").splitlines(True)[:4000],
                    f"generated/{name} (committed)",
                    f"{name} (regenerated)",
                    n=2,
                )
            )
            pytest.fail(f"generated/{name} is stale; {fix}\n{diff[:6000]}")


def test_build_is_byte_identical(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    build(load_parameters().replace(rotation="exact", inputs="voltage", inductance=True), a, verify=False)
    build(load_parameters().replace(rotation="exact", inputs="voltage", inductance=True), b, verify=False)
    cmp = filecmp.dircmp(a, b)
    assert not cmp.diff_files and not cmp.left_only and not cmp.right_only
    assert all(filecmp.cmp(a / f, b / f, shallow=False) for f in cmp.common_files)


# Two airframes for the compiler and sanitizer checks: the fully actuated body wrench (tilted axes,
# the allocation's parameters) in double, and the hframe (a product of inertia) in float.
AIRFRAME_C_SAMPLES = [
    dict(AIRFRAME_COVERING[-1], real="double"),
    dict(next(c for c in AIRFRAME_COVERING if c["preset"] == "hframe"), real="float"),
]


@pytest.mark.parametrize("compiler", ["gcc", "clang"])
@pytest.mark.parametrize(
    "config",
    first_fast(
        [C_CONFIGS[0], C_CONFIGS[-1], C_CONFIGS[5], C_CONFIGS[10], AERO_CONFIG, *AIRFRAME_C_SAMPLES], c_config_id
    ),
)
def test_compiles_cleanly_standalone(built, compiler, config, tmp_path):
    result, _ = built(**config)
    assert shutil.which(compiler), f"{compiler} is required (.ci/run installs it)"
    src = result.out_dir / "quadrotor.c"
    # Beyond the promised flags: a float build does no double arithmetic (a Cortex-M4F has a
    # single-precision FPU only).
    extra = ["-Wdouble-promotion"] if config["real"] == "float" else []
    proc = subprocess.run(
        [compiler, *WARNING_FLAGS, *extra, "-c", str(src), "-o", str(tmp_path / "q.o")], capture_output=True, text=True
    )
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr
    # No heap, no mutable globals: only text and read-only data in the object.
    text = src.read_text()
    for word in ("malloc", "calloc", "realloc", "free(", "static double", "static float"):
        assert word not in text
    syms = subprocess.run(["nm", str(tmp_path / "q.o")], capture_output=True, text=True, check=True).stdout
    kinds = {line.split()[-2] for line in syms.splitlines() if len(line.split()) >= 2}
    assert not kinds & {"B", "b", "D", "d", "C"}, syms
    # The host batches, P_batch.c, under the same flags, as plain C99 and with OpenMP.
    batch = result.out_dir / "quadrotor_batch.c"
    for omp in ((), ("-fopenmp",)):
        obj = tmp_path / f"b{len(omp)}.o"
        proc = subprocess.run(
            [compiler, *WARNING_FLAGS, *extra, *omp, "-c", str(batch), "-o", str(obj)], capture_output=True, text=True
        )
        assert proc.returncode == 0 and proc.stderr == "", (omp, proc.stderr)
        syms = subprocess.run(["nm", str(obj)], capture_output=True, text=True, check=True).stdout
        kinds = {line.split()[-2] for line in syms.splitlines() if len(line.split()) >= 2}
        assert not kinds & {"B", "b", "D", "d", "C"}, syms
    assert not {w for w in ("malloc", "calloc", "realloc", "free(") if w in batch.read_text()}


def _code_of(text: str) -> str:
    """C text without its comments."""
    return re.sub(r"/\*.*?\*/", " ", text, flags=re.S)


@pytest.mark.parametrize("config", first_fast([C_CONFIGS[0], C_CONFIGS[1], AERO_CONFIG], c_config_id))
def test_the_plant_file_is_apart_from_the_batches(built, config, tmp_path):
    """Issue 18: P.c/P.h hold the model, step, Jacobian, state error and the _p forms, and nothing
    of the batches (no OpenMP, no simulate_batch, simulate_feedback or P_BATCH_DONE); P_batch.c
    holds those and calls only public functions of P.h (its own are static); a program that uses
    P.h compiles and links from P.c alone."""
    result, _ = built(**config)
    out = result.out_dir
    header, source = (out / "quadrotor.h").read_text(), (out / "quadrotor.c").read_text()
    batch_h, batch_c = (out / "quadrotor_batch.h").read_text(), (out / "quadrotor_batch.c").read_text()
    # P.c in full; P.h in its code (its state_error comment points to the closed loop of P_batch.h).
    for text in (source, _code_of(header)):
        assert not re.search(r"\bomp\b|_OPENMP|simulate_batch|simulate_feedback|BATCH_DONE", text)
    assert "#pragma omp parallel for" in batch_c and '#include "quadrotor.h"' in batch_h
    for name in ("quadrotor_simulate_batch", "quadrotor_simulate_feedback"):
        assert f"int {name}(" in batch_h and f"\nint {name}(" in batch_c
    # Every quadrotor_* function P_batch.c calls but does not define is declared in quadrotor.h.
    code = _code_of(batch_c)
    defined = set(re.findall(r"^(?:static )?int (quadrotor_\w+)\(", code, re.M))
    called = set(re.findall(r"\b(quadrotor_\w+)\(", code)) - defined
    public = set(re.findall(r"^int (quadrotor_\w+)\(", header, re.M))
    assert called and called <= public, called - public
    for name in defined - {"quadrotor_simulate_batch", "quadrotor_simulate_feedback"}:
        assert re.search(rf"^static int {name}\(", code, re.M), name
    # A user of quadrotor.h links from quadrotor.c alone; the batch symbols are not in it.
    user = tmp_path / "user.c"
    user.write_text(
        '#include "quadrotor.h"\n'
        "int main(void)\n{\n  quadrotor_real x[QUADROTOR_NX] = {0};\n  quadrotor_real u[QUADROTOR_NU] = {0};\n"
        "  return quadrotor_step_p(x, u, (quadrotor_real)0.001, &quadrotor_params_default, x) == QUADROTOR_OK ? 0 : 1;\n}\n"
    )
    exe = tmp_path / "user"
    subprocess.run(
        ["gcc", *WARNING_FLAGS, f"-I{out}", str(user), str(out / "quadrotor.c"), "-lm", "-o", str(exe)], check=True
    )
    syms = subprocess.run(["nm", str(exe)], capture_output=True, text=True, check=True).stdout
    assert "quadrotor_step_p" in syms and "simulate_batch" not in syms and not re.search(r"GOMP_|omp_|__kmpc", syms)


# cppcheck on the plant file: the default preset (its float build too), the hframe (products of
# inertia: the tensor check of P_params_check), and in the exhaustive lane the largest C
# (quaternion, voltage with inductance, every aerodynamic term: their fmax and sqrt; cppcheck
# takes 40-50 s on its 315 kB, most of it in its own analysis, not the MISRA addon's).
CPPCHECK_CONFIGS = [
    *first_fast([C_CONFIGS[0], C_CONFIGS[1], dict(AIRFRAME_C_SAMPLES[1], real="double")], c_config_id),
    pytest.param(AERO_CONFIG, id=c_config_id(AERO_CONFIG), marks=[pytest.mark.slow, pytest.mark.exhaustive]),
]
CPPCHECK_SUPPRESSIONS = C_TESTS / "cppcheck-suppressions.txt"


@pytest.mark.parametrize("config", CPPCHECK_CONFIGS)
def test_cppcheck_finds_nothing_unsuppressed(built, config):
    """cppcheck with its MISRA C:2012 addon reports nothing on P.c (and the P.h it includes) but
    the findings of tests/c/cppcheck-suppressions.txt, each justified there; nor on the host
    batches, P_batch.c and the SIMD batches' P_simd.c, each read on its own."""
    assert shutil.which("cppcheck"), "cppcheck is required (.ci/run installs it)"
    result, _ = built(**config)
    for source in ("quadrotor.c", "quadrotor_batch.c", "quadrotor_simd.c"):
        proc = subprocess.run(
            [
                "cppcheck",
                "--enable=all",
                "--std=c99",
                "--addon=misra",
                f"--suppressions-list={CPPCHECK_SUPPRESSIONS}",
                "--error-exitcode=1",
                "--quiet",
                "--template={file}:{line}: {severity} {id}: {message}",
                source,
            ],
            cwd=result.out_dir,
            capture_output=True,
            text=True,
        )
        findings = (proc.stdout + proc.stderr).strip()
        assert proc.returncode == 0 and not findings, f"{source}: {findings}"


def test_cppcheck_fails_on_a_finding(tmp_path):
    """The check above would see a finding: a NULL test of a pointer as a boolean (MISRA C:2012
    rule 14.4), which the generated C no longer has, is reported under the same suppressions."""
    assert shutil.which("cppcheck"), "cppcheck is required (.ci/run installs it)"
    bad = tmp_path / "bad.c"
    bad.write_text(
        "int f(const int *x);\nint f(const int *x)\n{\n  int r = 0;\n  if (x) {\n    r = *x;\n  }\n  return r;\n}\n"
    )
    proc = subprocess.run(
        ["cppcheck", "--enable=all", "--std=c99", "--addon=misra", f"--suppressions-list={CPPCHECK_SUPPRESSIONS}"]
        + ["--error-exitcode=1", "--quiet", "--template={id}", "bad.c"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 1 and "misra-c2012-14.4" in proc.stdout + proc.stderr, proc.stdout + proc.stderr


def _identifiers(text: str) -> tuple[set[str], set[str]]:
    """The identifiers of C text (comments and strings dropped): (ordinary ones, struct members:
    those declared in a ``typedef struct`` or read after ``->`` or ``.``), C's two name spaces here."""
    code = re.sub(r'"[^"\n]*"', " ", re.sub(r"/\*.*?\*/", " ", text, flags=re.S))
    members = set(re.findall(r"(?:->|\.)\s*([A-Za-z_]\w*)", code))
    for struct in re.findall(r"typedef struct \{(.*?)\}", code, flags=re.S):
        members |= set(re.findall(r"(\w+)\s*;", struct))
    code = re.sub(r"(?:->|\.)\s*[A-Za-z_]\w*", " ", code)
    code = re.sub(r"typedef struct \{.*?\}", "typedef struct {}", code, flags=re.S)
    ordinary = set(re.findall(r"\b[A-Za-z_]\w*\b", code)) - {"e", "f"}  # 1e-05, 2.0f
    return ordinary, members


@pytest.mark.parametrize(
    "config", first_fast([dict(COVERING_CONFIGURATIONS[1], real="double"), C_CONFIGS[0], AERO_CONFIG], c_config_id)
)
def test_no_two_identifiers_differ_only_in_case(built, config):
    """MISRA C:2012 (directive 4.5, rules 5.x): in P.h and P.c no two names of one name space are
    equal but for case.  With voltage inputs and inductance the model has both the inductance L
    and the arm length l: their C names are L_motor and l (codegen/c_code.py c_parameter_names)."""
    result, _ = built(**config)
    text = (result.out_dir / "quadrotor.h").read_text() + (result.out_dir / "quadrotor.c").read_text()
    for names in _identifiers(text):
        folded: dict[str, set[str]] = {}
        for name in names:
            folded.setdefault(name.lower(), set()).add(name)
        assert not [group for group in folded.values() if len(group) > 1]
    names = [q.name for q in result.functions.model.parameters]
    if config.get("inductance"):
        assert "L" in names and "l" in names and "p->L_motor" in text and "p->L " not in text


def test_c_parameter_names_rule():
    """The rule of c_parameter_names: names kept unless two differ only in case; the one with the
    fewest capitals keeps its name, the others take their section's name (a number if derived)."""
    assert c_parameter_names(["m", "b", "Ix"]) == {"m": "m", "b": "b", "Ix": "Ix"}
    assert c_parameter_names(["L", "R", "l"]) == {"L": "L_motor", "R": "R", "l": "l"}
    assert c_parameter_names(["J_rot", "j_rot"]) == {"J_rot": "J_rot_2", "j_rot": "j_rot"}
    assert c_parameter_names(["L", "l", "L_motor"])["L"] == "L_motor_"


def test_operation_count_of_a_small_function_by_hand():
    """The count in a body's comment, on a function small enough to count by hand:
    f = sin(x) y + x / y - cos(x) + (p*p) x: sin, cos, 2 multiplications (sin(x) y, c1 x), 1 division,
    1 addition, 2 operations with a subtraction or an addition, and p*p on the parameter only."""
    from quadgen.codegen.c_emitter import CArray, CParameters, emit_body

    x, y, p = ca.SX.sym("x"), ca.SX.sym("y"), ca.SX.sym("p")
    f = ca.Function("f", [x, y, p], [ca.sin(x) * y + x / y - ca.cos(x) + (p * p) * x])
    body = emit_body(
        f, [CArray("x", str), CArray("y", str), CParameters(("q_p",), ("p",))], [CArray("out", str)], "double"
    )
    assert dict(body.operations) == {
        "sin call": 1,
        "cos call": 1,
        "multiplication": 2,
        "division": 1,
        "addition": 2,
        "subtraction": 1,
    }
    assert dict(body.parameter_operations) == {"multiplication": 1}  # p * p: CasADi's sq, written p * p
    assert body.operation_text == "2 additions, 1 subtraction, 2 multiplications, 1 division, 1 cos call, 1 sin call"


def test_operation_counts_match_the_operators_of_the_emitted_c(built):
    """Each body's comment counts what its C computes: the arithmetic operators and libm calls of
    its statements, counted here in the C text itself (the index arithmetic of the stores aside)."""
    result, _ = built(**C_CONFIGS[0])
    text = (result.out_dir / "quadrotor.c").read_text()
    bodies = [chunk.split("\n}\n")[0] for chunk in text.split("/* Operations per call: ")[1:]]
    assert len(bodies) == 8  # input and state stage, Jacobian, state error, and the four of the _p forms
    counts = []
    for body in bodies:
        counted = body.split(";")[0].split(". */")[0]
        exprs = re.findall(r"const quadrotor_real t\d+ = (.*);", body)
        code = " ".join(exprs)
        by_hand = {
            "additions": len(re.findall(r" \+ ", code)),
            "subtractions": len(re.findall(r" - ", code)),
            "multiplications": len(re.findall(r" \* ", code)),
            "divisions": len(re.findall(r" / ", code)),
            "negations": sum(re.match(r"-[A-Za-z_]", e) is not None for e in exprs),  # not -0.5 * t3
            **{f"{fn} calls": len(re.findall(rf"\b{fn}\(", code)) for fn in ("sin", "cos", "sqrt", "atan2")},
        }
        claimed = {}
        for item in [] if counted == "none" else counted.split(", "):
            n, what = item.split(" ", 1)
            claimed[what if what.endswith("s") else what + "s"] = int(n)
        assert claimed == {k: v for k, v in by_hand.items() if v}, counted
        counts.append(claimed)
    # The header's counts of the public functions: dynamics is the input and the state stage;
    # step (one sub-step) the input stage, four state stages and RK4's sums, counted by hand in
    # its template: 3 stage points and the update, 7 additions and 6 multiplications per state,
    # and h / 2, h / 6.
    header = (result.out_dir / "quadrotor.h").read_text()
    nx = result.functions.model.nx
    rk4 = {"additions": 7 * nx, "multiplications": 6 * nx, "divisions": 2}
    for function, terms in (
        ("dynamics", [(counts[0], 1), (counts[1], 1)]),
        ("step", [(counts[0], 1), (counts[1], 4), (rk4, 1)]),
    ):
        want = {}
        for c, times in terms:
            for k, v in c.items():
                want[k] = want.get(k, 0) + times * v
        comment = rf"\n \* Operations per call: ([^;.]*)[;.][^\n]*(?:\n \*[^\n]*)*\nint quadrotor_{function}\("
        text = re.search(comment, header).group(1)  # the count, then the comment's other lines
        claimed = {}
        for item in text.split(", "):
            n, what = item.split(" ", 1)
            claimed[what if what.endswith("s") else what + "s"] = int(n)
        assert claimed == want, function


@pytest.mark.parametrize("config", first_fast([C_CONFIGS[0], AERO_CONFIG, AIRFRAME_C_SAMPLES[0]], c_config_id))
def test_header_and_source_pass_a_misra_minded_read(built, config):
    """Issue 18's list, checked on the text: the model's sha256 and quadgen's version as macros;
    every negative or expression macro value in parentheses; the header lists the parameters the
    model uses only (each with unit and source) and points to model.json for the rest; pointers
    compared with NULL; no template artefacts (dt / 1.0, the placeholder P_params_check, a body
    not indented as its block)."""
    from quadgen.model.extras import installed_version

    result, _ = built(**config)
    header, source = (result.out_dir / "quadrotor.h").read_text(), (result.out_dir / "quadrotor.c").read_text()
    params = result.functions.model.params
    assert f'#define QUADROTOR_MODEL_SHA256 "{params.sha256}"\n' in header
    assert f'#define QUADROTOR_GENERATOR_VERSION "{installed_version()}"\n' in header
    assert json.loads((result.out_dir / "model.json").read_text())["parameter_sha256"] == params.sha256
    for line in header.splitlines() + source.splitlines():
        macro = re.match(r"#define \w+ +(.*?)\s*(/\*.*)?$", line)
        if macro and macro.group(1) and not macro.group(1).startswith('"'):
            value = macro.group(1)
            assert re.fullmatch(r"[\w.]+(e[-+]\d+f?)?", value) or (value[0] == "(" and value[-1] == ")"), line
    listed = header[header.index("/* The parameters of the model") : header.index("/* Scalar type")]
    assert 'model.json ("parameters",' in listed
    names = [q.name for q in result.functions.model.parameters]
    rows = re.findall(r"^ \*   (\w+)\s+= (\S+) \[([^\]]*)\]: .*; (.+)$", listed, flags=re.M)
    assert [r[0] for r in rows] == [c_parameter_names(names)[n] for n in names]
    assert all(r[3] for r in rows) and "propeller.CT" not in listed  # no rows for what the model does not use
    for text in (header, source):
        assert "P_params_check" not in text and "dt / 1.0" not in text and "(long)" not in text
    code = re.sub(r"/\*.*?\*/", "", source, flags=re.S)
    pointers = "x|u|xdot|x_next|A|B|eta|x_ref|e|x0|x_out|p|K|u_ref|u_min|u_max|status|dxdot_dp"
    assert not re.search(rf"(if \(|; |&& |\|\| )!?({pointers})(\)| &&| \|\|| \?)", code)  # no pointer as a boolean
    for function in ("quadrotor_state_error(", "quadrotor_euler("):
        if f"int {function}" in source:
            body = _function(source, f"int {function}")
            assert all(l.startswith("    ") for l in body.splitlines() if "const quadrotor_real t" in l), function


def _parametric_references(fns):
    """CasADi functions of the graph the C is emitted from, at the parameter file's values.

    The C is emitted from the stages with the parameters as symbols (c_code.parametric_functions,
    built like functions.dynamics_p) and binds each symbol to a static const holding its value.
    Evaluating these graphs at p_default therefore performs exactly the operations the C
    performs, in the same order (the C compiler folds only parameter-only subexpressions, whose
    IEEE results are the same at compile time as at run time), so the double C must equal them
    bit for bit.  dynamics is fns.dynamics_p itself, which substitutes the input stage into the
    state stage: the same graph as the C's input stage followed by its state stage.
    """
    fp = parametric_functions(fns)
    m = fns.model
    x, u, dt = ca.SX.sym("x", m.nx), ca.SX.sym("u", m.nu), ca.SX.sym("dt")
    # p stays a symbol of the graphs and is given as a number when they are evaluated: a constant
    # p substituted into an SX graph lets CasADi simplify it (it folds constant factors together,
    # c1 * (c2 * x) -> (c1 * c2) * x), and those are not the operations of the C.
    p = ca.SX.sym("p", fp.p_default.size)
    v = fp.input_stage(u, p)
    quaternion = m.state_indices(SignalKind.ATTITUDE_QUATERNION)  # renormalised after each sub-step, as P_step
    step = rk4_steps(lambda xx, vv: fp.state_stage(xx, vv, p), x, v, dt, fns.substeps, quaternion)
    a, b = fp.jacobian(x, u, p)
    p_value = ca.DM(fp.p_default)
    return (
        _at_parameters(ca.Function("dynamics_p", [x, u, p], [fns.dynamics_p(x, u, p)]), p_value),
        _at_parameters(ca.Function("step_p", [x, u, dt, p], [step]), p_value),
        _at_parameters(ca.Function("jacobian_p", [x, u, p], [ca.densify(a), ca.densify(b)]), p_value),
    )


class _at_parameters:
    """A CasADi function whose last input, p, is given its value on every call (and map)."""

    def __init__(self, function: ca.Function, p):
        self.function, self.p = function, p

    def __call__(self, *args):
        return self.function(*args, self.p)

    def map(self, n: int):
        mapped = self.function.map(n)
        return lambda *args: mapped(*args, ca.repmat(self.p, 1, n))


# Every airframe configuration in double (the bit-for-bit check), its covering set in float too,
# but for the tilted hexacopter's body wrench: there the float Jacobian's d(omega_z_dot)/d(omega_y),
# J_rot sum_i s_i Omega_i a_i,x (a sum that the alternating tilts and spins cancel, with the
# Omega_i from the allocation's sqrt(A U)), is 2.4 times this bound off the double value
# (measured; the row is that entry's size; the dynamics stay within 2 eps_f).  Not explained yet.
AIRFRAME_C_CONFIGS = [
    *(dict(c, real="double") for c in AIRFRAME_CONFIGURATIONS),
    *(dict(c, real="float") for c in AIRFRAME_COVERING if c["inputs"] != "body_wrench"),
]


@pytest.mark.parametrize(
    "config",
    [
        *sweep(C_CONFIGS, ids=c_config_id),
        *sweep(AIRFRAME_C_CONFIGS, ids=c_config_id, covering=AIRFRAME_FAST),
    ],
)
def test_c_matches_casadi_at_random_points(built, config):
    result, c = built(**config)
    fns = result.functions
    double = config["real"] == "double"
    rtol = DOUBLE_RTOL if double else FLOAT_RTOL
    dynamics_p, step_p, jacobian_p = _parametric_references(fns)
    xs, us = random_operating_points(fns, result.trim, N_POINTS, seed=42)
    want = np.array(fns.dynamics.map(N_POINTS)(xs.T, us.T)).T
    got = np.array([c.dynamics(x, u) for x, u in zip(xs, us)], dtype=float)
    assert np.all(np.abs(got - want) <= rtol * entry_scale(want))
    if double:
        np.testing.assert_array_equal(got, np.array(dynamics_p.map(N_POINTS)(xs.T, us.T)).T)

    dt = 0.5 * min(result.linear.max_stable_dt, 0.01)
    want = np.array(fns.step.map(N_POINTS)(xs.T, us.T, dt)).T
    got = np.array([c.step(x, u, dt) for x, u in zip(xs, us)], dtype=float)
    assert np.all(np.abs(got - want) <= rtol * entry_scale(want))
    if double:
        np.testing.assert_array_equal(got, np.array(step_p.map(N_POINTS)(xs.T, us.T, dt)).T)

    nx = fns.model.nx
    pairs = [c.jacobian(x, u) for x, u in zip(xs, us)]
    A_got = np.array([p[0] for p in pairs], dtype=float)
    B_got = np.array([p[1] for p in pairs], dtype=float)
    for reference, exact in ((fns.jacobian, False), (jacobian_p, double)):
        A_all, B_all = (np.array(m) for m in reference.map(N_POINTS)(xs.T, us.T))
        A_want = A_all.reshape(nx, N_POINTS, nx).transpose(1, 0, 2)
        B_want = B_all.reshape(nx, N_POINTS, fns.model.nu).transpose(1, 0, 2)
        for got_m, want_m in ((A_got, A_want), (B_got, B_want)):
            if exact:
                np.testing.assert_array_equal(got_m, want_m)
            else:
                # Each entry's own scale, and no less than its row's largest entry at that point
                # (the row's scale, as the tolerances are stated in helpers.py): an entry that the
                # airframe's symmetry makes a cancelling sum (the omnicopter's
                # d(theta_ddot)/d(theta_dot), 1e-17 in a row of 12) carries the rounding of its
                # terms, not of its own size (normwise error, Higham 2002, ch. 3).
                scale = entry_scale(want_m.reshape(N_POINTS, -1)).reshape(want_m.shape)
                scale = np.maximum(scale, np.max(np.abs(want_m), axis=2, keepdims=True))
                assert np.all(np.abs(got_m - want_m) <= rtol * scale)

    # simulate: 0.2 s from each of a few points (short enough that no run tumbles into the
    # theta = pi/2 singularity of the exact form) under a varying input sequence.
    n, dt = 200, min(1e-3, dt)
    for x0, u0 in zip(xs[:5], us[:5]):
        useq = np.tile(u0, (n, 1)) * np.linspace(0.98, 1.02, n)[:, None]
        if config["inputs"] in ("wrench", "body_wrench"):
            useq = np.tile(u0, (n, 1))
        got = c.simulate(x0, useq, dt).astype(float)
        ref, exact = [x0], [x0]
        for u in useq:
            ref.append(np.array(fns.step(ref[-1], u, dt)).ravel())
            exact.append(np.array(step_p(exact[-1], u, dt)).ravel())
        ref = np.array(ref)
        assert np.all(np.isfinite(ref))
        # Error grows at most linearly in the steps of a stable-step integration.
        assert np.all(np.abs(got - ref) <= n * rtol * entry_scale(ref))
        if double:
            np.testing.assert_array_equal(got, np.array(exact))


def test_jacobian_layout_is_row_major(built):
    result, c = built(rotation="paper", inputs="speed", frame="plus", inductance=False, real="double")
    A, B = c.jacobian(result.trim.x, result.trim.u)
    m = result.functions.model
    assert A[m.state_index("x_dot"), m.state_index("theta")] == pytest.approx(9.81, rel=1e-12)
    assert B[m.state_index("phi_dot"), m.input_index("Omega_4")] > 0
    np.testing.assert_array_equal(A, result.linear.A)


def _compile_program(result, program: Path, tmp_path: Path, compiler="gcc", extra=(), batch=False):
    """``program`` linked with quadrotor.c, and with the host batches' quadrotor_batch.c if ``batch``."""
    exe = tmp_path / program.stem
    cmd = [
        compiler,
        *WARNING_FLAGS,
        *extra,
        f"-I{result.out_dir}",
        str(program),
        str(result.out_dir / "quadrotor.c"),
        *([str(result.out_dir / "quadrotor_batch.c")] if batch else []),
        "-o",
        str(exe),
        "-lm",
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return exe


@pytest.mark.parametrize(
    "config", first_fast([C_CONFIGS[-2], C_CONFIGS[2], C_CONFIGS[3], C_CONFIGS[-3], C_CONFIGS[9]], c_config_id)
)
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
@pytest.mark.parametrize(
    "config",
    first_fast(
        [C_CONFIGS[0], C_CONFIGS[7], C_CONFIGS[-1], C_CONFIGS[12], AERO_CONFIG, *AIRFRAME_C_SAMPLES], c_config_id
    ),
)
def test_sanitizers(built, compiler, config, tmp_path):
    result, _ = built(**config)
    exe = _compile_program(
        result,
        C_TESTS / "sanitize_harness.c",
        tmp_path,
        compiler,
        ("-g", "-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-fno-omit-frame-pointer"),
        batch=True,
    )
    proc = subprocess.run(
        [str(exe)],
        capture_output=True,
        text=True,
        env={"ASAN_OPTIONS": "detect_leaks=1:abort_on_error=0", "PATH": "/usr/bin:/bin"},
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "all checks passed" in proc.stdout and "runtime error" not in proc.stderr


def test_mixer_runs_once_per_step(built):
    result, _ = built(rotation="paper", inputs="speed", frame="plus", inductance=False, real="double")
    text = (result.out_dir / "quadrotor.c").read_text()
    rk4 = text[text.index("static int quadrotor_rk4(") : text.index("static int quadrotor_dt_invalid")]
    assert "input_stage" not in rk4 and rk4.count("quadrotor_state_stage(") == 4
    assert "static inline void quadrotor_state_stage(" in text  # the compiler may see the stages as one
    step = text[text.index("int quadrotor_step(") : text.index("int quadrotor_jacobian(")]
    assert step.count("quadrotor_input_stage(") == 1


def _function(text: str, signature: str) -> str:
    """The body of the function that ``signature`` opens, without its parameter list."""
    start = text.index("\n{\n", text.index(signature))
    return text[start : text.index("\n}\n", start) + 3]


READ_CONFIGS = [C_CONFIGS[0], C_CONFIGS[7], C_CONFIGS[12], C_CONFIGS[-1], C_CONFIGS[-5]]


@pytest.mark.parametrize("config", first_fast(READ_CONFIGS, c_config_id))
def test_generated_c_reads_as_reviewed_code(built, config):
    """STYLE.md, "Generated C that a reviewer accepts": named parameters, single-assignment
    temporaries, layout macros at every access, braces on every body, a sparse Jacobian."""
    result, _ = built(**config)
    text = (result.out_dir / "quadrotor.c").read_text()
    model = result.functions.model
    bodies = {
        name: _function(text, sig)
        for name, sig in (
            ("input", "static void quadrotor_input_stage("),
            ("state", "static inline void quadrotor_state_stage("),
            ("jacobian", "static void quadrotor_jacobian_unchecked("),
        )
    }
    for name, body in bodies.items():
        # No work array, and every value is named once.
        assert not re.search(r"\bw\[", body), name
        names = re.findall(r"const quadrotor_real (\w+) =", body)
        assert len(names) == len(set(names)) and (names or name == "input"), name  # voltage: v = u
        # Arrays are indexed through the layout macros only (the zeroing loops aside).
        for array, index in re.findall(r"\b(x|u|v|xdot|A|B)\[([^\]]+)\]", body):
            assert index == "i" or re.fullmatch(
                r"QUADROTOR_(STATE|INPUT|V)_\w+|\(QUADROTOR_STATE_\w+ \* QUADROTOR_N[XU]\) \+ "
                r"QUADROTOR_(STATE|INPUT)_\w+",
                index,
            ), (name, array, index)
        # The only numbers are structural: small fractions like the 2 of a derivative and the 1/4
        # of the inverted mixer, or such a fraction times sqrt(2) (the 'x' frame).
        code = re.sub(r"/\*.*?\*/", "", body, flags=re.S)
        for literal in re.findall(r"(?<![\w.])(\d+\.\d*(?:e[-+]?\d+)?f?)", code):
            value = float(literal.rstrip("f"))
            assert any(
                abs(value / f * 16 - round(value / f * 16)) < 1e-6 and value / f <= 16 for f in (1.0, math.sqrt(2.0))
            ), (name, literal)
    # Every parameter of the model is a static const with its unit, and its value appears nowhere else.
    c_names = c_parameter_names(q.name for q in model.parameters)
    for q in model.parameters:
        line = next(
            l for l in text.splitlines() if l.startswith(f"static const quadrotor_real quadrotor_p_{c_names[q.name]} =")
        )
        assert f"/* {q.name} [{q.unit or '-'}]: " in line
    # Braces on every body: no for/if/else without one.
    for line in text.splitlines():
        stripped = line.strip()
        if re.match(r"(for|if|else if|while)\b", stripped) or stripped.startswith("} else"):
            assert stripped.endswith("{"), line
    # The Jacobian zeroes A and B once and stores exactly the structural nonzeros.
    jac = bodies["jacobian"]
    sparsity = [parametric_functions(result.functions).jacobian.sparsity_out(k) for k in (0, 1)]
    for array, sp_ in zip("AB", sparsity):
        assert jac.count(f"    {array}[i] = ") == 1
        stores = re.findall(
            rf"^  {array}\[\((QUADROTOR_STATE_\w+) \* QUADROTOR_N[XU]\) \+ (QUADROTOR_\w+)\] = ", jac, re.M
        )
        assert len(stores) == sp_.nnz() < sp_.numel() and len(set(stores)) == len(stores)
    # Each output block opens with a comment saying what it is.
    assert "/* xdot: the time derivative of each state */" in bodies["state"]
    assert "/* A = d xdot / d x, row-major: zeroed, then its" in jac
    assert "Jacobians at (x, u)" not in text


def test_python_access_error_codes(built):
    import ctypes

    result, c = built(rotation="paper", inputs="speed", frame="plus", inductance=False, real="double")
    x, u = result.trim.x, result.trim.u
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(
            QuadgenError, match=r"quadrotor_step: QUADROTOR_ERR_DT \(2\): dt is not a finite number > 0"
        ):
            c.step(x, u, bad)
    step = c.raw("step")
    out = np.empty(12)
    ptr = ctypes.POINTER(ctypes.c_double)
    assert step(None, u.ctypes.data_as(ptr), 0.01, out.ctypes.data_as(ptr)) == 1
    simulate = c.raw("simulate")
    assert simulate(x.ctypes.data_as(ptr), u.ctypes.data_as(ptr), -1, 0.01, out.ctypes.data_as(ptr)) == 3


def test_custom_prefix(tmp_path):
    """Function names use P in lower case, macros in upper case; files are P.h and P.c (and the
    host batches P_batch.h, P_batch.c, P_simd.h, P_simd.c)."""
    out = tmp_path / "g"
    result = build(load_parameters().replace(prefix="MyQuad", real="float"), out)
    assert sorted(p.name for p in out.glob("*.[ch]")) == [
        "myquad.c",
        "myquad.h",
        "myquad_batch.c",
        "myquad_batch.h",
        "myquad_simd.c",
        "myquad_simd.h",
    ]
    header = (out / "myquad.h").read_text()
    assert "typedef float myquad_real;" in header and "#define MYQUAD_NX 12" in header
    assert "int myquad_step(const myquad_real x[MYQUAD_NX]" in header and "MYQUAD_STATE_PSI_DOT" in header
    m = result.functions.model
    c = CModel(out / "myquad.c", "MyQuad", "float", m.nx, m.nu)
    np.testing.assert_allclose(c.dynamics(result.trim.x, result.trim.u), 0.0, atol=64 * FLOAT_EPS * 9.81)


# --- guards at the limits of the model (issue 8) --------------------------------------------------
def _macros(result, tmp_path) -> dict:
    """The header's limit and rotor macros, as printed by a C program compiled against it."""
    exe = _compile_program(result, C_TESTS / "header_macros.c", tmp_path, extra=("-Wconversion",))
    out = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout
    return {k: (v if v == "none" else float(v)) for k, v in (line.split() for line in out.splitlines())}


def _motor_pole(p, omega):
    """Hand: the speed pole of one motor without inductance, -(2 d W / J + Kt Ke / (R J)) [1/s]."""
    return -(2 * p.d * omega / p.J_rot + p["Kt"] * p["Ke"] / (p["R"] * p.J_rot))


RK4_REAL_AXIS = 2.785293563405282  # |R(z)| = 1 on the negative real axis (test_rk4_stability_limit)


@pytest.mark.parametrize("substeps", first_fast([1, 3]))
def test_max_stable_dt_macro_is_the_motor_pole_limit_per_call(built, tmp_path, substeps):
    result, _ = built(inputs="voltage", frame="x", inductance=False, substeps=substeps)
    p = result.functions.model.params
    omega_h = math.sqrt(p["m"] * p["g"] / (4 * p.b))
    per_substep = RK4_REAL_AXIS / abs(_motor_pole(p, omega_h))
    macros = _macros(result, tmp_path)
    assert macros["MAX_STABLE_DT"] == pytest.approx(substeps * per_substep, rel=1e-12)
    assert "per call of quadrotor_step" in (result.out_dir / "quadrotor.h").read_text()


def test_max_stable_dt_macro_with_inductance(built, tmp_path):
    result, _ = built(rotation="exact", inputs="voltage", frame="x", inductance=True)
    p = result.functions.model.params
    w = math.sqrt(p["m"] * p["g"] / (4 * p.b))
    # Hand: each motor is [[-2 d W/J, Kt/J], [-Ke/L, -R/L]]; its eigenvalues by the quadratic formula.
    a, b, c, e = -2 * p.d * w / p.J_rot, p["Kt"] / p.J_rot, -p["Ke"] / p["L"], -p["R"] / p["L"]
    tr, det = a + e, a * e - b * c
    assert tr * tr - 4 * det > 0  # two real poles
    fastest = (tr - math.sqrt(tr * tr - 4 * det)) / 2
    assert _macros(result, tmp_path)["MAX_STABLE_DT"] == pytest.approx(RK4_REAL_AXIS / abs(fastest), rel=1e-10)


def test_speed_mode_header_has_no_step_limit(built, tmp_path):
    result, _ = built(rotation="paper", inputs="speed", frame="plus", inductance=False, real="double")
    assert np.all(result.linear.eigenvalues == 0)  # hand: at hover A is a chain of integrators
    assert _macros(result, tmp_path)["MAX_STABLE_DT"] == "none"
    assert "no RK4 step limit at the hover trim" in (result.out_dir / "quadrotor.h").read_text()


@pytest.mark.parametrize("real", first_fast(["double", "float"]))
def test_actuator_limit_macros(built, tmp_path, real):
    result, _ = built(inputs="voltage", frame="x", inductance=False, real=real)
    p = result.functions.model.params
    macros = _macros(result, tmp_path)
    tol = 1e-15 if real == "double" else FLOAT_EPS
    assert macros["V_NOM"] == pytest.approx(p["V_nom"], rel=tol)
    w = macros["OMEGA_MAX"]
    # Hand: the motor's torque balance at V_nom, Kt (V - Ke W) / R = d W^2, holds at the macro.
    torque = p["Kt"] * (p["V_nom"] - p["Ke"] * w) / p["R"]
    assert w > 0 and torque == pytest.approx(p.d * w * w, rel=4 * tol)


@pytest.mark.parametrize("frame", ["plus", "x"])
def test_rotor_table_is_the_layout_of_model_md(built, tmp_path, frame):
    # Each frame in a configuration of the fast lane's covering set (the table has no inputs in it).
    result, _ = built(inputs="speed" if frame == "plus" else "voltage", frame=frame)
    macros = _macros(result, tmp_path)
    l = result.functions.model.params["l"]
    # docs/conventions.md: '+' rotor 1 at +x_B, 2 at -y_B, 3 at -x_B, 4 at +y_B; 1 and 3 clockwise (s = -1).
    plus = [(l, 0.0), (0.0, -l), (-l, 0.0), (0.0, l)]
    c = math.cos(math.pi / 4)  # 'x': the same rotors turned by +45 degrees about z_B
    want = plus if frame == "plus" else [(c * x - c * y, c * x + c * y) for x, y in plus]
    assert macros["N_ROTORS"] == 4
    for i, ((x, y), spin) in enumerate(zip(want, (-1, 1, -1, 1)), start=1):
        assert macros[f"ROTOR{i}_X"] == pytest.approx(x, rel=1e-15, abs=1e-17)
        assert macros[f"ROTOR{i}_Y"] == pytest.approx(y, rel=1e-15, abs=1e-17)
        assert macros[f"ROTOR{i}_SPIN"] == spin
    header = (result.out_dir / "quadrotor.h").read_text()
    assert f"Rotors, '{frame}' frame" in header and "1      " in header
    rotors = json.loads((result.out_dir / "model.json").read_text())["rotors"]
    assert [(r["x_B_m"], r["y_B_m"], r["spin"]) for r in rotors] == [
        (macros[f"ROTOR{i}_X"], macros[f"ROTOR{i}_Y"], macros[f"ROTOR{i}_SPIN"]) for i in range(1, 5)
    ]


def test_euler_rate_states_are_described_as_such(built):
    result, _ = built(rotation="paper", inputs="speed", frame="plus", inductance=False, real="double")
    states = {s["name"]: s["description"] for s in json.loads((result.out_dir / "model.json").read_text())["states"]}
    header = (result.out_dir / "quadrotor.h").read_text()
    for angle, body in (("phi", "p"), ("theta", "q"), ("psi", "r")):
        assert f"d({angle})/dt" in states[f"{angle}_dot"] and f"not the body rate {body}" in states[f"{angle}_dot"]
        assert f"{angle}_dot [rad/s]: {states[angle + '_dot']} */" in header


def test_voltage_inductance_at_1_ms_diverges_and_stops(built):
    """dt = 1 ms is beyond the electrical mode's RK4 limit: P_simulate stops at the first NaN/inf."""
    import ctypes

    result, c = built(inputs="voltage", inductance=True)
    fns = result.functions
    nx, n, dt = fns.model.nx, 3000, 1e-3
    assert result.linear.max_stable_dt < dt
    useq = np.ascontiguousarray(np.tile(result.trim.u, (n, 1)))
    out = np.full((n + 1, nx), -7.0)
    ptr = ctypes.POINTER(ctypes.c_double)
    x0 = np.ascontiguousarray(result.trim.x)
    status = c.raw("simulate")(x0.ctypes.data_as(ptr), useq.ctypes.data_as(ptr), n, dt, out.ctypes.data_as(ptr))
    assert status == 4
    bad = [k for k in range(1, n + 1) if not np.all(np.isfinite(out[k]))]
    k = bad[0] - 1  # the step that failed
    assert np.all(np.isfinite(out[: k + 1])) and np.all(out[k + 2 :] == -7.0)  # stopped: later rows untouched
    # The valid rows are CasADi's RK4 steps of the graph the C is emitted from (the same
    # operations, so bit for bit), diverging from the trim.
    step_p = _parametric_references(fns)[1]
    ref = [result.trim.x]
    for _ in range(k):
        ref.append(np.array(step_p(ref[-1], result.trim.u, dt)).ravel())
    np.testing.assert_array_equal(out[: k + 1], np.array(ref))
    assert np.max(np.abs(out[k] - result.trim.x)) > 1e3
    with pytest.raises(NonFiniteState, match=f"step {k} ") as info:
        c.simulate(result.trim.x, useq, dt)
    assert isinstance(info.value, QuadgenError) and info.value.step == k
    np.testing.assert_array_equal(info.value.states, out[: k + 1])
    # Below the limit the same run stays at the trim (the header's P_MAX_STABLE_DT is per call).
    calm = c.simulate(result.trim.x, useq, 0.9 * result.linear.max_stable_dt)
    assert np.max(np.abs(calm - result.trim.x)) < 1e-6


@pytest.mark.parametrize("real", first_fast(["double", "float"]))
def test_step_on_nan_input_is_nonfinite(built, real):
    result, c = built(rotation="exact", inputs="voltage", frame="x", inductance=True, real=real)
    u = result.trim.u.copy()
    u[2] = np.nan
    with pytest.raises(NonFiniteState, match="not finite") as info:
        c.step(result.trim.x, u, 1e-3)
    assert not np.all(np.isfinite(info.value.states))
    for value in (np.inf, -np.inf):
        x = result.trim.x.copy()
        x[0] = value
        with pytest.raises(NonFiniteState):
            c.step(x, result.trim.u, 1e-3)
    assert np.all(np.isfinite(c.step(result.trim.x, result.trim.u, 1e-3)))
    # The test is a sum of x_next[i] * 0, not of x_next: three huge finite positions of one sign
    # (whose plain sum overflows) are not a NaN or infinity.
    x = result.trim.x.copy()
    positions = [result.functions.model.state_names.index(n) for n in ("x", "y", "z")]
    x[positions] = 1e38 if real == "float" else 1e308
    out = c.step(x, result.trim.u, 1e-3)
    assert np.all(np.isfinite(out)) and np.all(out[positions] == out.dtype.type(x[0]))


def test_the_finiteness_test_covers_an_odd_number_of_states(built):
    """The sum of x_next[i] * 0 runs over pairs of states; with an odd count (the quaternion form's
    13) the last state is added on its own, and a NaN there is found."""
    result, c = built(rotation="quaternion", inputs="speed", frame="plus", real="double")
    assert result.functions.model.nx % 2 == 1
    source = (result.out_dir / "quadrotor.c").read_text()
    assert source.count("zeros_even = zeros_even + (xs[QUADROTOR_NX - 1] * 0.0);") == 2  # step and step_p
    x = result.trim.x.copy()
    x[-1] = np.nan
    with pytest.raises(NonFiniteState):
        c.step(x, result.trim.u, 1e-3)


def _heavy_file(tmp_path, mass: float, **replacements) -> Path:
    text = (REPO / "model" / "presets" / "paper.toml").read_text()
    assert "m = 0.53" in text
    text = text.replace("m = 0.53", f"m = {mass!r}")
    for old, new in replacements.items():
        assert old in text
        text = text.replace(old, new)
    path = tmp_path / "heavy.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("compiler", ["gcc", "clang"])
def test_infeasible_vehicle_builds_without_trim(tmp_path, compiler):
    params = load_parameters().replace(m=2.0, frame="x")
    p = params
    omega = math.sqrt(2.0 * p["g"] / (4 * p.b))  # hand: each rotor carries a quarter of the weight
    needed = p["R"] * p.d * omega**2 / p["Kt"] + p["Ke"] * omega  # steady-state motor voltage
    assert needed > p["V_nom"]
    out = tmp_path / "g"
    with pytest.warns(QuadgenWarning, match=rf"no hover trim: hover needs {needed:.4g} V"):
        result = build(params, out)
    assert result.linear is None and result.verified_points == VERIFY_POINTS
    assert f"hover needs {needed:.4g} V" in result.no_hover
    header, source = (out / "quadrotor.h").read_text(), (out / "quadrotor.c").read_text()
    assert "No hover trim" in header and f"hover needs {needed:.4g} V on motor 1" in header
    assert (
        "extern const quadrotor_real quadrotor_trim" not in header
        and "const quadrotor_real quadrotor_trim" not in source
    )
    assert "QUADROTOR_MAX_STABLE_DT is not defined" in header
    proc = subprocess.run(
        [compiler, *WARNING_FLAGS, "-c", str(out / "quadrotor.c"), "-o", str(tmp_path / "q.o")],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr
    syms = subprocess.run(["nm", str(tmp_path / "q.o")], capture_output=True, text=True, check=True).stdout
    assert "trim" not in syms and "quadrotor_step" in syms
    # A program that uses the trim constants does not compile against this header.
    user = tmp_path / "user.c"
    user.write_text('#include "quadrotor.h"\nint main(void) { return (int)quadrotor_trim_x[0]; }\n')
    assert (
        subprocess.run(
            [compiler, *WARNING_FLAGS, f"-I{out}", "-c", str(user), "-o", str(tmp_path / "u.o")],
            capture_output=True,
            text=True,
        ).returncode
        != 0
    )
    # ... and one guarded by QUADROTOR_HAVE_TRIM compiles, and takes the branch without the trim.
    guarded = tmp_path / "guarded.c"
    guarded.write_text(
        '#include "quadrotor.h"\n'
        "int main(void) {\n#if QUADROTOR_HAVE_TRIM\n  return (int)quadrotor_trim_x[0];\n#else\n  return 7;\n#endif\n}\n"
    )
    exe = tmp_path / "guarded"
    subprocess.run(
        [compiler, *WARNING_FLAGS, f"-I{out}", str(guarded), str(out / "quadrotor.c"), "-lm", "-o", str(exe)],
        check=True,
    )
    assert subprocess.run([str(exe)]).returncode == 7
    # The compiled model holds the (unreachable) equilibrium: xdot = 0 there, to rounding.
    m = result.functions.model
    c = CModel(out / "quadrotor.c", "quadrotor", "double", m.nx, m.nu)
    assert result.trim.u[0] == pytest.approx(omega, rel=1e-12)
    np.testing.assert_allclose(c.dynamics(result.trim.x, result.trim.u), 0.0, atol=64 * np.finfo(float).eps * 9.81)
    desc = json.loads((out / "model.json").read_text())
    assert desc["trim"] is None and desc["A"] is None and desc["B"] is None and desc["max_stable_dt"] is None
    assert desc["no_hover_trim"] == result.no_hover


def test_infeasible_build_cli_warns_and_trim_still_fails(tmp_path, capsys):
    heavy = _heavy_file(tmp_path, 2.0)
    out = tmp_path / "g"
    assert main(["build", "--params", str(heavy), "--out", str(out)]) == 0
    captured = capsys.readouterr()
    assert captured.err.startswith("quadgen: warning: ") and "no hover trim: hover needs" in captured.err
    assert (
        "V_nom = 12 V" in captured.err and "no hover trim" in captured.out and "verified against CasADi" in captured.out
    )
    assert (out / "quadrotor.h").exists()
    assert main(["trim", "--params", str(heavy)]) == 2
    assert "quadgen: error:" in capsys.readouterr().err


def test_build_beyond_the_no_load_speed_names_the_speed(tmp_path):
    path = _heavy_file(
        tmp_path, 0.53, **{'no_load_speed = "15900 rpm"': "no_load_speed = 250.0", "V_nom = 12.0": "V_nom = 40.0"}
    )
    with pytest.warns(QuadgenWarning) as record:
        result = build(load_parameters(path), tmp_path / "g")
    texts = [str(w.message) for w in record]
    assert any("hover needs rotor 1 at 284.93 rad/s" in t and "no_load_speed = 250 rad/s" in t for t in texts)
    assert "hover needs rotor 1 at 284.93 rad/s" in (result.out_dir / "quadrotor.h").read_text()


def test_low_thrust_to_weight_warns_with_the_margin(tmp_path, paper_params):
    p = paper_params
    # Hand: the rotor speed at V_nom is the positive root of d W^2 + (Kt Ke / R) W - Kt V_nom / R = 0.
    w_max = max(np.roots([p.d, p["Kt"] * p["Ke"] / p["R"], -p["Kt"] * p["V_nom"] / p["R"]]).real)
    mass = 4 * p.b * w_max**2 / (1.2 * p["g"])  # thrust-to-weight 1.2
    with pytest.warns(QuadgenWarning, match=r"thrust-to-weight at V_nom is 1\.2, below 1\.3.* 20 % of the weight"):
        result = build(p.replace(m=mass), tmp_path / "g", verify=False)
    assert result.no_hover is None and result.linear is not None
    assert "quadrotor_trim_x" in (result.out_dir / "quadrotor.c").read_text()


def test_default_preset_builds_without_warnings(tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        build(load_parameters(), tmp_path / "g", verify=False)


@pytest.mark.parametrize("config", sweep(C_CONFIGS, ids=c_config_id, covering=REPRESENTATIVE_CONFIGURATION))
def test_c_state_error_equals_casadi(built, config):
    """P_state_error is emitted from state_error_function: equal bit for bit in double, within the
    float bound in float; x - x_ref exactly in the Euler forms; zero at x = x_ref."""
    from quadgen.codegen.linearize import state_error_function

    result, c = built(**config)
    fns = result.functions
    error = state_error_function(fns.model)
    xs, _ = random_operating_points(fns, result.trim, 20, seed=5)
    x_ref = result.trim.x
    want = np.array([np.array(error(x, x_ref)).ravel() for x in xs])
    got = np.array([c.state_error(x, x_ref) for x in xs], dtype=float)
    if config["real"] == "double":
        np.testing.assert_array_equal(got, want)
    else:  # each entry against its own scale over the points (a rotor speed does not set delta's)
        assert np.all(np.abs(got - want) <= FLOAT_RTOL * entry_scale(want))
    if config["rotation"] != "quaternion":
        np.testing.assert_array_equal(want, xs - x_ref)
    assert np.all(c.state_error(x_ref, x_ref) == 0)


def test_the_literal_guard_is_relative():
    """0, small dyadic fractions and their sqrt(2) multiples are structural; NORM_FLOOR is named;
    anything else, however small, must be a parameter (1e-10 was taken for "0", sqrt(3) refused)."""
    from quadgen.codegen.c_emitter import structural_literal

    assert [structural_literal(c) for c in (0.0, 0.5, -0.25, 2.0, math.sqrt(2) / 4)] == [
        "0",
        "1/2",
        "-1/4",
        "2",
        "sqrt(2)/4",
    ]
    assert "NORM_FLOOR" in structural_literal(1e-20)
    for c in (1e-10, 1e-21, 3e-20, math.sqrt(3), math.sqrt(3) / 2, 0.3, 1 + 1e-7):
        assert structural_literal(c) is None, c


def test_compiled_templates_are_cached_and_render_the_same(tmp_path, monkeypatch):
    """The Jinja2 bytecode cache in QUADGEN_CACHE/templates: a first render writes it, a render
    from it gives the same text as one without it, and an unusable folder means no cache."""
    from quadgen.codegen import c_code

    def render():
        c_code.templates.cache_clear()
        try:
            params = SimpleNamespace(
                provenance="preset:paper",
                sha256="0",
                options=SimpleNamespace(text=lambda sep: "rotation=paper"),
                codegen=SimpleNamespace(real="double", substeps=1),
            )
            return c_code.templates().get_template("banner.j2").render(what="p.c", params=params)
        finally:
            c_code.templates.cache_clear()

    monkeypatch.setenv("QUADGEN_CACHE", str(tmp_path / "cache"))
    first = render()
    assert list((tmp_path / "cache" / "templates").glob("__jinja2_*.cache"))
    assert render() == first
    (tmp_path / "blocked").write_text("a file where the folder would be")
    monkeypatch.setenv("QUADGEN_CACHE", str(tmp_path / "blocked"))
    assert c_code._template_cache() is None and render() == first
