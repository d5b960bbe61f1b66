"""SymPy to CasADi: the translation, the functions, serialization and the Jacobians."""

import numpy as np
import pytest
import sympy as sp

from helpers import ALL_CONFIGURATIONS, config_id, random_point, sweep
from quadgen.codegen.functions import FUNCTION_NAMES, load_function
from quadgen.codegen.sympy_to_casadi import UnsupportedExpression, to_casadi
from quadgen.codegen.trim import solve_hover

EPS = np.finfo(float).eps


@pytest.mark.parametrize("config", sweep(ALL_CONFIGURATIONS))
def test_casadi_equals_sympy_at_random_points(model_factory, functions_factory, config):
    model, fns = model_factory(**config), functions_factory(**config)
    values = {k: sp.Float(v) for k, v in model.parameter_values.items()}
    f_num = model.f.xreplace(values)
    rng = np.random.default_rng(7)
    for _ in range(5):
        x, u = random_point(model, rng)
        point = {**dict(zip(model.x, map(sp.Float, x))), **dict(zip(model.u, map(sp.Float, u)))}
        want = np.array(f_num.xreplace(point), dtype=float).ravel()
        got = np.array(fns.dynamics(x, u)).ravel()
        # Same expression graph, different evaluation order: a few ulps of the largest term.
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * np.max(np.abs(want)))


def test_unsupported_node_is_named():
    x = sp.Symbol("x")
    with pytest.raises(UnsupportedExpression, match="gamma"):
        to_casadi(sp.gamma(x), {x: 1.0})
    with pytest.raises(UnsupportedExpression, match="free symbol 'y'"):
        to_casadi(sp.Symbol("y") + x, {x: 1.0})


def test_shared_subexpressions_stay_shared():
    import casadi as ca

    x = sp.Symbol("x")
    shared = sp.sin(x) ** 3
    cx = ca.SX.sym("x")
    out = to_casadi(sp.Matrix([shared + 1, shared * 2]), {x: cx})
    fn = ca.Function("f", [cx], [out])
    assert fn.n_instructions() < 10  # sin once, cube once, then + and *


def test_a_shared_pair_of_factors_is_multiplied_once():
    import casadi as ca

    # The rotation matrix's third column (eqs. 9-10): c(phi) s(theta) c(psi) + s(phi) s(psi) and
    # c(phi) s(theta) s(psi) - s(phi) c(psi) share c(phi) s(theta), which SymPy flattens into
    # each product of three.
    phi, theta, psi = sp.symbols("phi theta psi")
    cphi, sphi, sth, cpsi, spsi = sp.cos(phi), sp.sin(phi), sp.sin(theta), sp.cos(psi), sp.sin(psi)
    column = sp.Matrix([cphi * sth * cpsi + sphi * spsi, cphi * sth * spsi - sphi * cpsi])
    sx = [ca.SX.sym(n) for n in ("phi", "theta", "psi")]
    out = to_casadi(column, dict(zip((phi, theta, psi), sx)))
    fn = ca.Function("f", sx, [out])
    multiplications = sum(fn.instruction_id(k) == ca.OP_MUL for k in range(fn.n_instructions()))
    assert multiplications == 5  # c(phi) s(theta) once, then by c(psi), by s(psi); the two s c products
    point = (0.3, -0.2, 1.1)
    want = np.array(column.subs(dict(zip((phi, theta, psi), point))), dtype=float).ravel()
    np.testing.assert_allclose(np.array(fn(*point)).ravel(), want, rtol=1e-15)


def test_euler_equations_gather_the_gyroscopic_term_on_its_rate():
    from quadgen.model.rigid_body import body_rate_acceleration, gathered_on_rate

    Ix, Iy, Iz, J, Or = sp.symbols("Ix Iy Iz J_rot Omega_r", positive=True)
    p, q, r = sp.symbols("p q r")
    tau = sp.Matrix(sp.symbols("tau_x tau_y tau_z"))
    got = body_rate_acceleration(sp.diag(Ix, Iy, Iz), [p, q, r], tau, J, Or)
    # By hand: I omega_dot = tau - omega x I omega - omega x (0, 0, J Omega_r) (eqs. 3-6).
    want = [
        (tau[0] + (Iy - Iz) * q * r - J * Or * q) / Ix,
        (tau[1] + (Iz - Ix) * r * p + J * Or * p) / Iy,
        (tau[2] + (Ix - Iy) * p * q) / Iz,
    ]
    assert all(sp.simplify(g - w) == 0 for g, w in zip(got, want))
    # The expert's form: the rate that the coupling and the gyroscopic torque share, once.
    roll_terms = sp.Add.make_args(got[0])
    assert q * (r * (Iy - Iz) / Ix - J * Or / Ix) in roll_terms and len(roll_terms) == 2
    pitch_terms = sp.Add.make_args(got[1])
    assert p * (r * (Iz - Ix) / Iy + J * Or / Iy) in pitch_terms and len(pitch_terms) == 2
    # Nothing to gather: the expression itself; rates that are not symbols are left alone.
    assert gathered_on_rate(q * r + tau[0], (q, r)) == q * r + tau[0]
    assert gathered_on_rate(q * r + q * tau[0], (q, r)) == q * (r + tau[0])
    a, b, c = sp.symbols("a b c")
    rate = a + b * c  # an exact-form rate, an expression of the states: left alone
    assert gathered_on_rate(rate * r + rate * tau[0], (rate, r)) == rate * r + rate * tau[0]


@pytest.mark.parametrize("config", sweep(ALL_CONFIGURATIONS))
def test_jacobian_against_central_differences(model_factory, functions_factory, config):
    model, fns = model_factory(**config), functions_factory(**config)
    x, u = random_point(model, np.random.default_rng(11))
    A, B = (np.array(m) for m in fns.jacobian(x, u))
    z = np.concatenate([x, u])
    J = np.hstack([A, B])
    f = lambda zz: np.array(fns.dynamics(zz[: model.nx], zz[model.nx :])).ravel()  # noqa: E731
    fd = np.empty_like(J)
    steps = EPS ** (1 / 3) * np.maximum(1.0, np.abs(z))
    for j, h in enumerate(steps):
        e = np.zeros_like(z)
        e[j] = h
        fd[:, j] = (f(z + e) - f(z - e)) / (2 * h)
    # Central differences with h = eps^(1/3) max(1, |z|) err by O(eps^(2/3)) relative to the
    # size of f and its third derivative; allow 1e-7 of each row's scale.
    scale = np.maximum(np.max(np.abs(J), axis=1, keepdims=True), np.abs(f(z))[:, None]) + 1.0
    assert np.all(np.abs(J - fd) <= 1e-7 * scale)


@pytest.mark.parametrize("config", [ALL_CONFIGURATIONS[1], ALL_CONFIGURATIONS[-1]], ids=config_id)
def test_jacobian_against_sympy_differentiation(model_factory, functions_factory, config):
    model, fns = model_factory(**config), functions_factory(**config)
    x, u = random_point(model, np.random.default_rng(5))
    values = {k: sp.Float(v) for k, v in model.parameter_values.items()}
    values.update({**dict(zip(model.x, map(sp.Float, x))), **dict(zip(model.u, map(sp.Float, u)))})
    jac = model.f.jacobian(sp.Matrix([*model.x, *model.u]))
    want = np.array(jac.xreplace(values), dtype=float)
    got = np.hstack([np.array(m) for m in fns.jacobian(x, u)])
    np.testing.assert_allclose(got, want, rtol=1e-11, atol=1e-11 * np.max(np.abs(want)))


def test_serialized_functions_load_and_match(functions_factory, tmp_path):
    fns = functions_factory(rotation="exact", inputs="voltage", frame="plus", inductance=True)
    paths = fns.save(tmp_path)
    assert sorted(p.name for p in paths) == sorted(f"{n}.casadi" for n in FUNCTION_NAMES)
    trim = solve_hover(fns)
    loaded = load_function(tmp_path / "jacobian.casadi")
    assert loaded.name_in() == ["x", "u"] and loaded.name_out() == ["A", "B"]
    for a, b in zip(loaded(trim.x, trim.u), fns.jacobian(trim.x, trim.u)):
        assert np.array_equal(np.array(a), np.array(b))
    step = load_function(tmp_path / "step.casadi")
    assert step.name_in() == ["x", "u", "dt"]
    np.testing.assert_array_equal(np.array(step(trim.x, trim.u, 1e-4)), np.array(fns.step(trim.x, trim.u, 1e-4)))


def test_rk4_substeps_match_repeated_steps(paper_params):
    from quadgen.codegen.functions import build_functions
    from quadgen.model import build_model

    one = build_functions(build_model(paper_params.replace(rotation="exact", substeps=1)))
    four = build_functions(build_model(paper_params.replace(rotation="exact", substeps=4)))
    x, u = random_point(one.model, np.random.default_rng(2))
    xs = x
    for _ in range(4):
        xs = np.array(one.step(xs, u, 0.0025)).ravel()
    np.testing.assert_allclose(np.array(four.step(x, u, 0.01)).ravel(), xs, rtol=1e-13, atol=1e-13)
