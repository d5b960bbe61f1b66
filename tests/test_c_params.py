"""The generated C's runtime parameters: P_params, P_params_check and the ``_p`` forms.

Bit identity.  At ``P_params_default`` each ``_p`` function performs the operations of its
built-in twin in the same order and the same precision; the twin's parameter-only
subexpressions (``b*l``, ``1/m``) are folded by the compiler, which rounds each operation as
the run-time instruction does (IEEE, FLT_EVAL_METHOD 0 on x86-64, no contraction under
-std=c99).  So double and float results are equal bit for bit.  Against CasADi's ``dynamics_p``,
``step_p`` and ``jacobian_params`` the double C is bit-identical as well: it is emitted from
those graphs, and CasADi evaluates them in double with the same libm (tests/test_c_code.py
makes the same argument for the built-in forms).  Against a model regenerated from a file with
the changed values the agreement is to rounding, with the bound of
tests/test_runtime_parameters.py (CasADi folds the constants there and re-associates).
"""

import numpy as np
import pytest

from helpers import (
    AIRFRAME_COVERING,
    ALL_CONFIGURATIONS,
    C_CONFIGS,
    CHANGES,
    DT,
    EPS,
    FLOAT_RTOL,
    REPRESENTATIVE_CONFIGURATION,
    assert_equal_to_rounding,
    c_config_id,
    inside_the_bounds,
    random_point,
    sweep,
    term_scale,
)
from quadgen.codegen.functions import build_functions, check_parameter_vector, parameter_rule
from quadgen.model import build_model, load_parameters
from quadgen.model.errors import QuadgenError


def _changed(paper_params, config):
    """A model regenerated from the file with some values changed, and its p."""
    base = {k: v for k, v in config.items() if k != "real"}
    changes = dict(CHANGES[config["inputs"]], **({"L": 3e-4} if config["inductance"] else {}))
    other = build_functions(build_model(paper_params.replace(**config, **changes)))
    return other, other.default_parameters, base


# Airframes of [[rotor]] tables (their coordinates are runtime parameters): the covering set (each
# preset once, and the body wrench) in double, in the whole suite only (the fast lane has the
# tilted hexacopter's C in tests/test_c_code.py).  (Every airframe configuration is checked bit for bit against CasADi
# by tests/test_c_code.py; here each would compile its C once more, about a minute of the suite.)
AIRFRAMES = sweep(
    [dict(c, real="double") for c in AIRFRAME_COVERING],
    ids=c_config_id,
    covering=[],
)


@pytest.mark.parametrize(
    "config", [*sweep(C_CONFIGS, ids=c_config_id, covering=REPRESENTATIVE_CONFIGURATION), *AIRFRAMES]
)
def test_p_forms_at_the_default_equal_the_built_in_forms_bit_for_bit(compiled, config):
    fns, c = compiled(**config)
    p = c.params_default
    np.testing.assert_array_equal(p, fns.default_parameters.astype(c.dtype))  # the struct's field order
    rng = np.random.default_rng(5)
    for _ in range(20):
        x, u = random_point(fns.model, rng)
        np.testing.assert_array_equal(c.dynamics_p(x, u, p), c.dynamics(x, u))
        np.testing.assert_array_equal(c.step_p(x, u, DT, p), c.step(x, u, DT))
        for got, want in zip(c.jacobian_p(x, u, p), c.jacobian(x, u)):
            np.testing.assert_array_equal(got, want)
    # 100 steps of 10 us: inside the stability limit of the fastest pole (the inductance's).
    useq = np.tile(u, (100, 1)) * np.linspace(0.99, 1.01, 100)[:, None]
    np.testing.assert_array_equal(c.simulate_p(x, useq, 1e-5, p), c.simulate(x, useq, 1e-5))


@pytest.mark.parametrize("config", sweep(C_CONFIGS, ids=c_config_id, covering=REPRESENTATIVE_CONFIGURATION))
def test_p_forms_with_changed_parameters(paper_params, compiled, config):
    """Equal to CasADi's p-forms at those parameters (bit for bit in double), and to a model
    regenerated from a file with those values to rounding."""
    fns, c = compiled(**config)
    other, p, _ = _changed(paper_params, config)
    assert np.count_nonzero(p != fns.default_parameters) >= 4
    double = config["real"] == "double"
    rng = np.random.default_rng(8)
    for _ in range(5):
        x, u = random_point(fns.model, rng)
        if not double:  # the point the float C sees
            x, u = x.astype(np.float32).astype(float), u.astype(np.float32).astype(float)
        pc = p.astype(c.dtype).astype(float)
        pairs = [
            (c.dynamics_p(x, u, p), fns.dynamics_p(x, u, pc), other.dynamics(x, u), fns.dynamics_p, "xdot", None),
            (c.step_p(x, u, DT, p), fns.step_p(x, u, DT, pc), other.step(x, u, DT), fns.step_p, "x_next", DT),
        ]
        A, B = c.jacobian_p(x, u, p)
        A_ca, B_ca = fns.jacobian_p(x, u, pc)
        A_o, B_o = other.jacobian(x, u)
        pairs += [(A, A_ca, A_o, fns.jacobian_p, "A", None), (B, B_ca, B_o, fns.jacobian_p, "B", None)]
        for got, casadi_p, regenerated, fn, name, dt in pairs:
            got = np.asarray(got, float)
            casadi_p = np.array(casadi_p).reshape(got.shape)
            scale = term_scale(fn, name, x, u, pc, dt=dt)  # column-major, as assert_equal_to_rounding
            if double:
                np.testing.assert_array_equal(got, casadi_p)
                assert_equal_to_rounding(got, np.array(regenerated).reshape(got.shape), fn, scale)
            else:
                excess = np.abs(got - casadi_p).ravel(order="F") - FLOAT_RTOL * scale
                assert np.all(excess <= 0), (name, np.max(excess))
        J = c.jacobian_params(x, u, p)
        J_ca = np.array(fns.jacobian_params(x, u, pc))
        if double:
            np.testing.assert_array_equal(J, J_ca)
        else:
            scale = term_scale(fns.dynamics_p, "xdot", x, u, pc)
            assert np.all(np.abs(J - J_ca) * np.abs(pc) <= FLOAT_RTOL * scale[:, None])


@pytest.mark.parametrize("config", [*sweep(ALL_CONFIGURATIONS, covering=REPRESENTATIVE_CONFIGURATION), *AIRFRAMES])
def test_jacobian_params_against_central_differences(compiled, config):
    """Central differences of the C's dynamics_p, with the error bound of
    tests/test_runtime_parameters.py (truncation 4 eps^(2/3) S plus rounding n eps^(2/3) S)."""
    fns, c = compiled(**{**config, "real": "double"})
    p = inside_the_bounds(fns.model, c.params_default)
    x, u = random_point(fns.model, np.random.default_rng(12))
    J = c.jacobian_params(x, u, p)
    fd = np.empty_like(J)
    for k in range(len(p)):
        e = np.zeros_like(p)
        if p[k] == 0:  # a parameter at 0 (a rotor without inertia): its terms are linear in it, and
            e[k] = 1e-9  # it may not go negative: a forward difference, exact for a linear term
            fd[:, k] = (c.dynamics_p(x, u, p + e) - c.dynamics_p(x, u, p)) / e[k]
            continue
        h = EPS ** (1 / 3) * abs(p[k])
        e[k] = h
        fd[:, k] = (c.dynamics_p(x, u, p + e) - c.dynamics_p(x, u, p - e)) / (2 * h)
    scale = term_scale(fns.dynamics_p, "xdot", x, u, p)
    tol = (4 + fns.dynamics_p.n_instructions()) * EPS ** (2 / 3) * scale
    assert np.all(np.abs(J - fd) * np.abs(p) <= tol[:, None])
    zero = p == 0
    # the forward difference of a linear term: exact but for rounding, eps |xdot| / step
    assert np.all(
        np.abs(J[:, zero] - fd[:, zero]) <= (4 + fns.dynamics_p.n_instructions()) * EPS * scale[:, None] / 1e-9
    )
    assert np.all(np.max(np.abs(J) * np.abs(p), axis=0)[~zero] > 1e3 * tol.min())  # every column is moved


def _checker_cases(fns):
    """Parameter vectors at and around every rule of check_parameter_vector."""
    names = fns.parameter_names
    p0 = fns.default_parameters
    cases = [p0]
    for k in range(len(names)):
        # ... and 1 and just above it, the upper limit of a fraction (thrust_model_factor)
        for value in (0.0, -abs(p0[k]), np.nan, np.inf, -np.inf, 2 * p0[k], 1e-30, 1.0, 1.0 + 1e-12):
            p = p0.copy()
            p[k] = value
            cases.append(p)
    i = {n: names.index(n) for n in ("Ix", "Iy", "Iz")}
    for big, a, b in (("Ix", "Iy", "Iz"), ("Iy", "Ix", "Iz"), ("Iz", "Ix", "Iy")):
        for excess in (1.0 + 1e-9, 1.0, 1.0 - 1e-9):  # just beyond, on and just inside the limit
            p = p0.copy()
            p[i[big]] = (p[i[a]] + p[i[b]]) * excess
            cases.append(p)
    for product in (n for n in ("Ixy", "Ixz", "Iyz") if n in names):  # up to and beyond definiteness
        for scale in (0.5, 0.99, 1.01, 2.0):
            p = p0.copy()
            p[names.index(product)] = scale * np.sqrt(p0[i["Ix"]] * p0[i["Iz"]])
            cases.append(p)
    return cases


@pytest.mark.parametrize("config", [*sweep(ALL_CONFIGURATIONS), *AIRFRAMES])
def test_params_check_mirrors_the_python_checker(compiled, config):
    fns, c = compiled(**{**config, "real": "double"})
    refused = 0
    for p in _checker_cases(fns):
        try:
            check_parameter_vector(fns.model, p)
            python_ok = True
        except QuadgenError:
            python_ok = False
        refused += not python_ok
        assert c.params_check(p) == (0 if python_ok else 5), dict(zip(fns.parameter_names, p))
        if not python_ok:
            x, u = random_point(fns.model, np.random.default_rng(1))
            with pytest.raises(QuadgenError, match=rf"the parameters fail {c.prefix}_params_check"):
                c.step_p(x, u, DT, p)
    # the cases reach the rules: 0, -|p|, NaN, inf and -inf are refused for a positive entry, all but
    # 0 for a non-negative one, the three non-finite and 1 + 1e-12 for a fraction, the three
    # non-finite for a finite one (a coordinate, the wind)
    per_rule = {"positive": 5, "non-negative": 4, "fraction": 4, "finite": 3}
    assert refused >= sum(per_rule[parameter_rule(fns.model, n)] for n in fns.parameter_names)


def test_p_struct_layout_and_header(compiled):
    """The struct's fields are model.parameters in order, with units; P_NP and the index macros."""
    fns, c = compiled(rotation="exact", inputs="voltage", frame="x", inductance=True, real="double")
    from quadgen.codegen.c_code import generate_c

    header = generate_c(fns, None, None, "test").header
    struct = header[header.index("typedef struct {") : header.index("} quadrotor_params;")]
    fields = [line.split()[1].rstrip(";") for line in struct.splitlines()[1:]]
    # The C names: the parameters' own, but for the inductance L beside the arm length l (C names
    # must not differ only in case), which is L_motor; the header says which stands for which.
    c_names = [{"L": "L_motor"}.get(name, name) for name in fns.parameter_names]
    assert "L" in fns.parameter_names and "l" in fns.parameter_names
    assert fields == c_names
    assert ' *   L_motor is the parameter L of model.json\'s "model_parameters"\n' in header
    for q, c_name in zip(fns.model.parameters, c_names):
        renamed = f" (parameter {q.name})" if c_name != q.name else ""
        assert f"quadrotor_real {c_name}; /* [{q.unit or '-'}] {q.description}{renamed} */" in struct
    assert f"#define QUADROTOR_NP {len(fns.parameter_names)} " in header
    for k, name in enumerate(c_names):
        assert f"#define QUADROTOR_PARAM_{name:<8} {k:2d} " in header
    assert c.n_params == len(fns.parameter_names)


@pytest.mark.slow
def test_the_header_documents_each_parameter_rule_as_the_check_makes_it(tmp_path):
    """The header's list of P_params_check's rules comes from the same data as the check (the
    wind, which may have any sign, was documented as >= 0): every rule of check_parameter_vector
    appears with its own text, and the source compares exactly the signed ones."""
    from quadgen.codegen.build import build
    from quadgen.codegen.functions import PARAMETER_RULES, parameter_rule

    result = build(load_parameters("aero"), tmp_path / "aero")
    header = (result.out_dir / "quadrotor.h").read_text()
    source = (result.out_dir / "quadrotor.c").read_text()
    model = result.functions.model
    for q in model.parameters:
        rule = parameter_rule(model, q.name)
        op, text = PARAMETER_RULES[rule]
        assert f" *   {q.name} {text}\n" in header, q.name
        assert (f"p->{q.name} {op} " in source) == (op is not None), q.name
    assert " *   w_x any finite value\n" in header
