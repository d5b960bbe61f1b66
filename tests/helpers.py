"""Helpers shared by the test modules: the configurations, closed forms, tolerances and points.

Test modules import from here (``from helpers import ...``), never from one another; the
fixtures (builds, compiled C, models) live in ``conftest.py``.
"""

from __future__ import annotations

import dataclasses
import itertools
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from quadgen.model.errors import ParameterError
from quadgen.model.input_modes import INPUT_MODES
from quadgen.model.parameters import FRAMES, ROTATIONS, load_parameters
from quadgen.model.presets import preset_names
from quadgen.model.signals import SignalKind

# The optimisation of the test session's host libraries (conftest.py sets QUADGEN_HOST_OPT to it
# where the run has not): -O1 compiles the plant and its SIMD kernel in half the time of the
# shipped -O3, and the plant computes the same bits (test_compiled.py builds -O3 on the covering
# set and compares).
SUITE_HOST_OPT = "-O1"

# --- configurations ------------------------------------------------------------------------------
# From the registries: every rotational form x every input mode the paper's quadrotor has (the 6-D
# body wrench needs a fully actuated airframe) x both shorthand frames, and the inductance for
# voltage inputs: 36 configurations.  A new mode or form is tested without editing a list.
QUAD_INPUT_MODES = tuple(name for name, mode in INPUT_MODES.items() if not mode.needs_full_rank)
ALL_CONFIGURATIONS = [
    dict(rotation=r, inputs=i, frame=f, inductance=ind)
    for r, i, f in itertools.product(ROTATIONS, QUAD_INPUT_MODES, FRAMES)
    for ind in ((False, True) if "inductance" in {f.name for f in dataclasses.fields(INPUT_MODES[i])} else (False,))
]

# The covering set of the fast lane (``pytest -m "not slow"``): every rotation, every input mode
# (and the inductance), both frames, each at least once; the speed commands through
# motor_command, which is speed_command's lag behind the thrust model's command map (the speed
# command's own inputs are in tests/test_speed_command.py's fast tests).  The whole suite adds a
# pairwise covering set (SUITE_CONFIGURATIONS below), the exhaustive lane the rest (:func:`sweep`).
COVERING_CONFIGURATIONS = [
    dict(rotation="paper", inputs="speed", frame="plus", inductance=False),
    dict(rotation="exact", inputs="voltage", frame="x", inductance=True),
    dict(rotation="quaternion", inputs="wrench", frame="plus", inductance=False),
    dict(rotation="quaternion", inputs="motor_command", frame="x", inductance=False),
    dict(rotation="paper", inputs="voltage", frame="x", inductance=False),
]


# The single configuration of the fast lane for the sweeps that build and compile C or run studies.
REPRESENTATIVE_CONFIGURATION = [COVERING_CONFIGURATIONS[0]]


def first_fast(values, ids=None):
    """``values`` as pytest params, all but the first marked slow: a list of chosen cases of which
    the fast lane runs one.  A tuple is the values of several argument names."""
    return [
        pytest.param(
            *(v if isinstance(v, tuple) else (v,)),
            id=None if ids is None else ids(v),
            marks=[] if k == 0 else [pytest.mark.slow],
        )
        for k, v in enumerate(values)
    ]


# The airframes of [[rotor]] tables, from the preset registry: each in the exact and quaternion
# forms (the paper form is the paper's quadrotor), in every input mode it has (the 6-D body
# wrench on fully actuated airframes only), the inductance for voltage inputs.
AIRFRAME_PRESETS = tuple(name for name in preset_names() if load_parameters(name).rotors)
# Test airframes that exercise what no preset has (rotors with coefficients of their own): every
# file of tests/data/airframes, swept like a preset (``preset=`` takes a path too).
AIRFRAME_FILES = tuple(sorted((Path(__file__).parent / "data" / "airframes").glob("*.toml")))


def _accepts(preset: str, inputs: str) -> bool:
    """Whether the preset's airframe takes these inputs (the 6-D body wrench needs rank 6, the
    wrench modes an allocation of the hover without negative thrust)."""
    try:
        load_parameters(preset).replace(inputs=inputs)
    except ParameterError:
        return False
    return True


# Motor commands are speed commands through a per-rotor map with no geometry in it (their state
# equations are speed_command's with Omega_c = Omega_full sqrt(f u^2 + (1 - f) u)): the airframe
# sweep flies them on the Crazyflie, whose logs give normalised commands, and on the hexacopter,
# in the quaternion form, and speed_command over every airframe and form.
COMMAND_MAP_MODES = {"motor_command": (("crazyflie", "quaternion"), ("hexa", "quaternion"))}
AIRFRAME_CONFIGURATIONS = [
    dict(preset=name, rotation=r, inputs=i, inductance=ind)
    for name in AIRFRAME_PRESETS
    for r in ROTATIONS
    if r != "paper"
    for i, mode in INPUT_MODES.items()
    if _accepts(name, i) and (name, r) in COMMAND_MAP_MODES.get(i, ((name, r),))
    for ind in ((False, True) if "inductance" in {f.name for f in dataclasses.fields(mode)} else (False,))
]
# Each test airframe file in one rotational form per input mode (the quaternion form where the
# rotors' momentum and motors differ most from the exact), not in all: what they add over the
# presets is per rotor, not per form.
AIRFRAME_CONFIGURATIONS += [
    dict(preset=str(path), rotation=r, inputs=i, inductance=ind)
    for path in AIRFRAME_FILES
    for r, i, ind in (
        ("exact", "speed", False),
        ("exact", "speed_command", False),
        ("quaternion", "voltage", True),
        ("quaternion", "wrench", False),
    )
]
# Each airframe preset once, in speed inputs, each test airframe with its motors in the model, and
# the body wrench: the covering set of the sweeps
# that are costly per configuration.  The fast lane runs one (AIRFRAME_FAST): the tilted hexacopter's
# body wrench, with tilted axes, the allocation's parameters, the quaternion form and six inputs.
AIRFRAME_COVERING = [
    *(dict(preset=name, rotation="exact", inputs="speed", inductance=False) for name in AIRFRAME_PRESETS),
    *(dict(preset=str(path), rotation="quaternion", inputs="voltage", inductance=True) for path in AIRFRAME_FILES),
    dict(preset="tilted-hexa", rotation="quaternion", inputs="body_wrench", inductance=False),
]
AIRFRAME_FAST = [c for c in AIRFRAME_COVERING if c["inputs"] == "body_wrench"]


def config_id(c: dict) -> str:
    head = f"{Path(c['preset']).stem}-" if "preset" in c else ""
    frame = f"-{c['frame']}" if "frame" in c else ""
    return f"{head}{c['rotation']}-{c['inputs']}{frame}" + ("-L" if c["inductance"] else "")


CONFIGURATION_KEYS = ("preset", "rotation", "inputs", "frame", "inductance")


def base_config(c: dict) -> dict:
    """The configuration part of ``c`` (CONFIGURATION_KEYS), without its other keys."""
    return {k: c[k] for k in CONFIGURATION_KEYS if k in c}


def pairwise_covering(configs: list[dict], seed: list[dict]) -> list[dict]:
    """A subset of ``configs`` in which every two values of any two options that one of ``configs``
    has together also appear together in one member (a covering array of strength 2): ``seed``
    first, then, one at a time, the configuration that covers the most pairs not yet covered (the
    greedy construction of Cohen, Dalal, Fredman and Patton, IEEE TSE 23(7), 1997), the first in
    ``configs``' order on a tie.  A key that a configuration lacks counts as the value None.  The
    pairs come from ``configs`` itself, so options that exclude each other (the inductance of
    voltage inputs only) are never asked for.  Deterministic."""
    keys = sorted({k for c in configs for k in c})
    pairs = [set(itertools.combinations([(k, repr(c.get(k))) for k in keys], 2)) for c in configs]
    uncovered = set().union(*pairs)
    chosen: list[int] = []  # indices into configs
    for c in seed:
        assert c in configs, f"a seed outside the configurations: {c}"
        if configs.index(c) not in chosen:
            chosen.append(configs.index(c))
            uncovered -= pairs[chosen[-1]]
    while uncovered:
        best = max((k for k in range(len(configs)) if k not in chosen), key=lambda k: len(pairs[k] & uncovered))
        chosen.append(best)
        uncovered -= pairs[best]
    return [configs[k] for k in chosen]


# The configurations of the whole suite's sweeps, as pairwise covering sets from the fast lane's
# covering sets: every rotational form, input mode, frame and inductance with every other option's
# every value at least once together (16 of the quadrotor's 36 configurations, 36 of the airframes'
# 72, with the registries of 0.3).  The others run in the exhaustive lane only (``-m exhaustive``,
# which .ci/run runs after the suite).
SUITE_CONFIGURATIONS = pairwise_covering(ALL_CONFIGURATIONS, COVERING_CONFIGURATIONS)
AIRFRAME_SUITE_CONFIGURATIONS = pairwise_covering(AIRFRAME_CONFIGURATIONS, AIRFRAME_COVERING)


# The tests marked exhaustive that the run collected, whether or not it runs them (conftest.py's
# pytest_collection_modifyitems): (node id, the names of its markers).
EXHAUSTIVE_ITEMS = pytest.StashKey[list]()


def sweep(configs, ids=config_id, covering=COVERING_CONFIGURATIONS):
    """``configs`` as pytest params, each in one lane:

    - the fast lane (``-m "not slow"``): those whose configuration (:func:`base_config`) is one
      of ``covering``'s, whatever the sweep's other keys (the C's precision: both);
    - the whole suite (marked slow): a pairwise covering set of ``configs`` (:func:`pairwise_covering`)
      grown from the fast lane's and from SUITE_CONFIGURATIONS and AIRFRAME_SUITE_CONFIGURATIONS
      with the other keys at their values in the first of ``configs`` (double C), so that the
      sweeps share the suite's builds; the greedy construction adds what a pair still needs (a
      float C with speed_command inputs).  A sweep over a part of a list (the exact form's
      configurations) gets a pairwise set of that part, which SUITE_CONFIGURATIONS may not hold;
    - the exhaustive lane (marked slow and exhaustive): the rest.

    (conftest.py puts every test whose ``config`` parameter is a configuration dict in the xdist
    group of its configuration, and deselects the exhaustive ones unless the run asks for them.)
    """
    base_covering = [base_config(c) for c in covering]
    base_suite = [base_config(c) for c in (*SUITE_CONFIGURATIONS, *AIRFRAME_SUITE_CONFIGURATIONS)]
    fast = [c for c in configs if base_config(c) in base_covering]
    other_keys = sorted({k for c in configs for k in c} - set(CONFIGURATION_KEYS))
    first_values = {k: next(c[k] for c in configs if k in c) for k in other_keys}
    shared_builds = [
        c for c in configs if base_config(c) in base_suite and all(c.get(k) == v for k, v in first_values.items())
    ]
    suite = pairwise_covering(configs, [*fast, *shared_builds])

    def marks(c: dict) -> list:
        if c in fast:
            return []
        if c in suite:
            return [pytest.mark.slow]
        return [pytest.mark.slow, pytest.mark.exhaustive]

    return [pytest.param(c, id=ids(c), marks=marks(c)) for c in configs]


# --- closed forms --------------------------------------------------------------------------------
def z_after_burn(m: float, g: float, thrust: float, t_burn: float, t: float) -> float:
    """Altitude [m] at t >= t_burn from rest at z = 0: thrust [N] for t_burn [s], then free flight.

    By hand, from eq. (11) at level attitude: a = thrust/m - g during the burn, so
    z(t_burn) = a t_burn^2 / 2 and v(t_burn) = a t_burn; afterwards z'' = -g.
    """
    a = thrust / m - g
    coast = t - t_burn
    return 0.5 * a * t_burn**2 + a * t_burn * coast - 0.5 * g * coast**2


def z16_of_the_paper(params) -> float:
    """The paper's main study: 19.8 N for 2 s, z at 16 s (the paper prints -134.49 m)."""
    return z_after_burn(params["m"], params["g"], 19.8, 2.0, 16.0)


# --- the documentation's hooks -----------------------------------------------------------------
def docs_hooks():
    """docs/hooks.py as a module (it is MkDocs' hook file, not part of the package), loaded once."""
    import importlib.util
    import sys
    from pathlib import Path

    name = "quadgen_docs_hooks"
    if name not in sys.modules:
        path = Path(__file__).resolve().parents[1] / "docs" / "hooks.py"
        spec = importlib.util.spec_from_file_location(name, path)
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module  # dataclasses look their module up there
        spec.loader.exec_module(module)
    return sys.modules[name]


def tool_environment(**extra: str) -> dict:
    """os.environ with this interpreter's bin folder first on PATH, so that a shell command of the
    docs runs this environment's ``quadgen`` and ``python``; ``extra`` is added on top."""
    import os
    import sys
    from pathlib import Path

    return {
        **os.environ,
        "PATH": os.pathsep.join([str(Path(sys.executable).parent), os.environ.get("PATH", "")]),
        **extra,
    }


# --- files ---------------------------------------------------------------------------------------
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def assert_png(path):
    with open(path, "rb") as fh:
        data = fh.read()
    assert data.startswith(PNG_MAGIC) and len(data) > 5000, path


def write_params(tmp_path, text: str, name: str = "params.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


# --- points --------------------------------------------------------------------------------------
INTERIOR_FRACTION = 0.7


def inside_the_bounds(model, p: np.ndarray) -> np.ndarray:
    """``p`` with each fraction (the rule "fraction", in [0, 1]: thrust_model_factor) that sits on a
    bound moved to 0.7: a central difference of the C there, whose P_params_check refuses a
    fraction above 1, then stays inside [0, 1]."""
    from quadgen.codegen.functions import parameter_rule

    p = np.array(p, dtype=float)
    for k, q in enumerate(model.parameters):
        if parameter_rule(model, q.name) == "fraction" and p[k] in (0.0, 1.0):
            p[k] = INTERIOR_FRACTION
    return p


def random_point(model, rng):
    """A state and input away from hover: tilted, rotating, rotors at plausible speeds."""
    x = rng.uniform(-0.6, 0.6, model.nx)
    for i, s in enumerate(model.states):
        if s.kind is SignalKind.ROTOR_SPEED:
            x[i] = rng.uniform(200, 450)
        if s.kind is SignalKind.CURRENT:
            x[i] = rng.uniform(1, 6)
    quaternion = list(model.state_indices(SignalKind.ATTITUDE_QUATERNION))
    if quaternion:  # a unit quaternion, as every state of the quaternion form has
        x[quaternion] = rng.normal(size=4)
        x[quaternion] /= np.linalg.norm(x[quaternion])
    input_kinds = {s.kind for s in model.inputs}
    if input_kinds <= {SignalKind.ROTOR_SPEED, SignalKind.COMMANDED_SPEED}:
        u = rng.uniform(200, 450, model.nu)
    elif input_kinds == {SignalKind.VOLTAGE}:
        u = rng.uniform(3, 10, model.nu)
    elif input_kinds == {SignalKind.MOTOR_COMMAND}:  # within [0, 1], away from 0 (infinite slope for f < 1)
        u = rng.uniform(0.3, 0.9, model.nu)
    else:  # a wrench that the allocation can realise: from positive rotor speeds (the mode's own draw)
        u = model.mode.realisable_inputs(model, np.zeros((1, model.nu)), 325.0, rng)[0]
    return x, u


# --- the generated C's tolerances ----------------------------------------------------------------
FLOAT_EPS = float(np.finfo(np.float32).eps)
# Double: the C performs the operations of CasADi's parameter-symbolic graph in its order, so it
# is bit-identical to that graph; against the functions with the numbers built in (CasADi folds
# the constants there: T * (1/m) instead of T / m) it agrees to rounding.
DOUBLE_RTOL = 1e-12
# Float: float32 rounding through chains of ~100 operations; 64 eps_f = 7.6e-6 relative to the
# row's scale (measured: at most 6.5e-7).
FLOAT_RTOL = 64 * FLOAT_EPS
# Every configuration in both precisions of the C.
C_CONFIGS = [dict(c, real=r) for c in ALL_CONFIGURATIONS for r in ("double", "float")]


def c_config_id(c: dict) -> str:
    return f"{config_id(c)}-{c['real']}" + ("-aero" if "c_Dx" in c else "")


def entry_scale(values):
    """Each entry's scale: its own magnitude, or the largest of its column over the points."""
    return np.maximum(np.abs(values), np.max(np.abs(values), axis=0, keepdims=True))


def aero_values() -> dict:
    """The aero preset's coefficients and a wind, as replace() keys (for configurations with aero)."""
    from quadgen.model import load_parameters
    from quadgen.model.parameters import AERO_COEFFICIENTS

    aero = load_parameters("aero")
    return {**{k: aero[k] for k in AERO_COEFFICIENTS}, "w_x": 2.0, "w_y": -1.0, "w_z": 0.5}


# --- rounding bounds between CasADi graphs -------------------------------------------------------
# Where two CasADi graphs compute the same quantity in a different order, each result carries a
# forward rounding error of at most about n eps times the sum of the magnitudes of the terms it
# adds (the classical bound gamma_n ~ n eps for n operations), with n the number of instructions
# of the function.  The sum of the magnitudes of the terms of g(z, p) is estimated by
# |dg/dz| |z| + |dg/dp| |p| + |g|: every term of f is a product with a state, input or parameter
# factor, and its factor times the derivative recovers the term (Euler's relation for
# monomials), so terms that cancel in g still count in the scale.  Not where they cancel
# exactly for every z: then g and its derivatives are 0 (the yaw acceleration of the voltage
# mode does not depend on the rotor speeds: the drag reaction s d Omega^2 and the spin-up
# reaction's -s d Omega^2 cancel), while another graph's order leaves a rounding residue of those
# terms.  So the scale is the larger of that estimate and the sum itself, computed by evaluating
# the graph in absolute arithmetic (:func:`absolute_magnitude`).
EPS = np.finfo(float).eps
DT = 1e-3  # [s] one RK4 step well inside every configuration's stability limit at these points
CHANGES = {  # primary keys changed through Parameters.replace; CT changes the derived b
    "wrench": dict(m=0.7, Ix=6e-3, CT=0.13, l=0.25),
    "speed": dict(m=0.7, Ix=6e-3, CT=0.13, l=0.25),
    "voltage": dict(m=0.7, Ix=6e-3, CT=0.13, R=1.2, Kt=0.008, Jr=4e-7),
    "speed_command": dict(m=0.7, Ix=6e-3, CT=0.13, tau=2e-3, Jr=4e-7),
    "motor_command": dict(m=0.7, Ix=6e-3, CT=0.13, tau=2e-3, Jr=4e-7, full_speed=520.0, thrust_model_factor=0.7),
}


def term_scale(fn: ca.Function, output: str, x, u, p, dt=None) -> np.ndarray:
    """|dg/dz| |z| + |dg/dp| |p| + |g| for output ``output`` of ``fn`` (flattened column-major).

    ``fn`` takes (x, u, p) or (x, u, dt, p); the derivative is by algorithmic differentiation
    of ``fn`` itself, so the scale is that of the p-form being tested.
    """
    X, U, P = ca.SX.sym("x", len(x)), ca.SX.sym("u", len(u)), ca.SX.sym("p", len(p))
    args = {"x": X, "u": U, "p": P}
    if dt is not None:
        args["dt"] = ca.SX(dt)
    g = ca.vec(fn(**args)[output])
    z = ca.vertcat(X, U, P)
    scale_fn = ca.Function("scale", [X, U, P], [g, ca.jacobian(g, z)])
    value, jac = (np.array(m) for m in scale_fn(x, u, p))
    zz = np.abs(np.concatenate([x, u, p]))
    inputs = {"x": x, "u": u, "p": p, **({} if dt is None else {"dt": [dt]})}
    return np.maximum(np.abs(jac) @ zz + np.abs(value.ravel()), absolute_magnitude(fn, output, inputs))


# The smooth unary operations, for absolute_magnitude: (f, |f'|)
_SMOOTH = {
    ca.OP_SIN: (np.sin, lambda a: abs(np.cos(a))),
    ca.OP_COS: (np.cos, lambda a: abs(np.sin(a))),
    ca.OP_TAN: (np.tan, lambda a: 1 / np.cos(a) ** 2),
    ca.OP_SQRT: (np.sqrt, lambda a: 0.5 / np.sqrt(a) if a > 0 else np.inf),
    ca.OP_EXP: (np.exp, np.exp),
    ca.OP_LOG: (np.log, lambda a: 1 / abs(a)),
    ca.OP_TANH: (np.tanh, lambda a: 1 - np.tanh(a) ** 2),
    ca.OP_ATAN: (np.arctan, lambda a: 1 / (1 + a * a)),
    ca.OP_ASIN: (np.arcsin, lambda a: 1 / np.sqrt(1 - a * a)),
    ca.OP_ACOS: (np.arccos, lambda a: 1 / np.sqrt(1 - a * a)),
    ca.OP_SINH: (np.sinh, np.cosh),
    ca.OP_COSH: (np.cosh, lambda a: abs(np.sinh(a))),
}
_COMPARE = {  # exact: magnitude 0
    ca.OP_LT: lambda a, b: float(a < b),
    ca.OP_LE: lambda a, b: float(a <= b),
    ca.OP_EQ: lambda a, b: float(a == b),
    ca.OP_NE: lambda a, b: float(a != b),
    ca.OP_AND: lambda a, b: float(bool(a) and bool(b)),
    ca.OP_OR: lambda a, b: float(bool(a) or bool(b)),
}
_BINARY = {ca.OP_ADD, ca.OP_SUB, ca.OP_MUL, ca.OP_DIV, ca.OP_CONSTPOW, ca.OP_POW, ca.OP_ATAN2, ca.OP_FMIN}
_BINARY |= {ca.OP_FMAX, ca.OP_IF_ELSE_ZERO, ca.OP_COPYSIGN, *_COMPARE}


def absolute_magnitude(fn: ca.Function, output: str, inputs: dict) -> np.ndarray:
    """The sum of the magnitudes of the terms of output ``output`` of the SX function ``fn`` at
    ``inputs`` (by name), flattened column-major and dense: ``fn``'s own instructions evaluated in
    absolute arithmetic, each value carried with its magnitude A.

    An input or a constant is its own magnitude; a + b and a - b have Aa + Ab, a b has Aa Ab
    (for sums of monomials: the sum of the magnitudes of the expanded terms); a / b has
    Aa Ab / b^2 (Aa / |b| for a b without cancellation, times its condition Ab / |b|); a^c has
    |a^c| (Aa / |a|)^|c|; a smooth f(a) has |f(a)| + |f'(a)| Aa (its value, and its argument's
    terms through its slope); fmin, fmax and the branches keep the chosen operand's; a comparison
    is exact (0).  The classical bound on the rounding of the evaluation is then gamma_n times this
    magnitude (Higham, Accuracy and Stability of Numerical Algorithms, 3.1).
    """
    values = [np.asarray(inputs[name], float).ravel(order="F") for name in fn.name_in()]
    k_out = fn.name_out().index(output)
    sparsity = fn.sparsity_out(k_out)
    rows, cols = sparsity.get_triplet()
    out = np.zeros(sparsity.size1() * sparsity.size2())
    work_v, work_a = {}, {}
    for k in range(fn.n_instructions()):
        op, i, o = fn.instruction_id(k), fn.instruction_input(k), fn.instruction_output(k)
        if op == ca.OP_INPUT:
            v = values[i[0]][i[1]]
            work_v[o[0]], work_a[o[0]] = v, abs(v)
            continue
        if op == ca.OP_OUTPUT:
            if o[0] == k_out:
                out[cols[o[1]] * sparsity.size1() + rows[o[1]]] = work_a[i[0]]
            continue
        if op == ca.OP_CONST:
            c = float(fn.instruction_constant(k))
            work_v[o[0]], work_a[o[0]] = c, abs(c)
            continue
        a, aa = work_v[i[0]], work_a[i[0]]
        b, ab = (work_v[i[1]], work_a[i[1]]) if op in _BINARY else (0.0, 0.0)
        if op == ca.OP_ASSIGN:
            v, m = a, aa
        elif op in (ca.OP_ADD, ca.OP_SUB):
            v, m = (a + b if op == ca.OP_ADD else a - b), aa + ab
        elif op == ca.OP_MUL:
            v, m = a * b, aa * ab
        elif op == ca.OP_DIV:
            v, m = a / b, aa * ab / (b * b)
        elif op == ca.OP_INV:
            v, m = 1 / a, aa / (a * a)
        elif op == ca.OP_NEG:
            v, m = -a, aa
        elif op == ca.OP_SQ:
            v, m = a * a, aa * aa
        elif op == ca.OP_TWICE:
            v, m = 2 * a, 2 * aa
        elif op == ca.OP_FABS:
            v, m = abs(a), aa
        elif op in (ca.OP_CONSTPOW, ca.OP_POW):
            v = a**b
            m = abs(v) * (aa / abs(a)) ** abs(b) if a != 0 else aa ** abs(b)
        elif op in _SMOOTH:
            f, slope = _SMOOTH[op]
            v = f(a)
            m = abs(v) + (slope(a) * aa if aa else 0.0)  # sqrt(0) of an exact 0: no terms, no slope
        elif op == ca.OP_ATAN2:
            v = np.arctan2(a, b)
            m = abs(v) + (abs(b) * aa + abs(a) * ab) / (a * a + b * b)
        elif op in (ca.OP_FMIN, ca.OP_FMAX):
            pick_a = (a <= b) if op == ca.OP_FMIN else (a >= b)
            v, m = (a, aa) if pick_a else (b, ab)
        elif op == ca.OP_IF_ELSE_ZERO:
            v, m = (b, ab) if a != 0 else (0.0, 0.0)
        elif op == ca.OP_COPYSIGN:
            v, m = np.copysign(a, b), aa
        elif op in _COMPARE:
            v, m = _COMPARE[op](a, b), 0.0
        elif op == ca.OP_NOT:
            v, m = float(not a), 0.0
        elif op == ca.OP_SIGN:
            v, m = float(np.sign(a)), 0.0
        else:
            raise NotImplementedError(f"absolute_magnitude: CasADi operation {op} in {fn.name()}")
        work_v[o[0]], work_a[o[0]] = v, m
    return out


def assert_equal_to_rounding(got, want, fn: ca.Function, scale: np.ndarray):
    """|got - want| <= n eps scale, n = fn's instruction count (see above)."""
    got, want = np.array(got).ravel(order="F"), np.array(want).ravel(order="F")
    bound = fn.n_instructions() * EPS * scale
    excess = np.abs(got - want) - bound
    assert np.all(excess <= 0), f"worst entry {np.argmax(excess)}: |diff| exceeds n eps scale by {np.max(excess):.3g}"
