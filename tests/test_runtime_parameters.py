"""The CasADi functions with the runtime parameters as an input (``*_p``, ``jacobian_params``)
and the checker of a parameter vector.

Tolerances.  Where two CasADi graphs compute the same quantity in a different order, each
result carries a forward rounding error of at most about ``n eps`` times the sum of the
magnitudes of the terms it adds (the classical bound gamma_n ~ n eps for n operations), with
n the number of instructions of the function.  The sum of the magnitudes of the terms of
g(z, p) is estimated by ``|dg/dz| |z| + |dg/dp| |p| + |g|``: every term of f is a product
with a state, input or parameter factor, and its factor times the derivative recovers the term
(Euler's relation for monomials), so terms that cancel in g still count in the scale.
"""

import casadi as ca
import numpy as np
import pytest

from helpers import (
    ALL_CONFIGURATIONS,
    CHANGES,
    DT,
    EPS,
    absolute_magnitude,
    assert_equal_to_rounding,
    random_point,
    sweep,
    term_scale,
)
from quadgen.codegen.functions import FUNCTION_NAMES, build_functions, check_parameter_vector, load_function
from quadgen.model import build_model
from quadgen.model.errors import QuadgenError


def assert_p_forms_equal(fns, p, reference, x, u):
    """dynamics_p, jacobian_p and step_p of ``fns`` at p equal ``reference``'s built-in
    dynamics, jacobian and step at (x, u), to rounding (see assert_equal_to_rounding)."""
    assert_equal_to_rounding(
        fns.dynamics_p(x, u, p), reference.dynamics(x, u), fns.dynamics_p, term_scale(fns.dynamics_p, "xdot", x, u, p)
    )
    A, B = reference.jacobian(x, u)
    A_p, B_p = fns.jacobian_p(x, u, p)
    assert_equal_to_rounding(A_p, A, fns.jacobian_p, term_scale(fns.jacobian_p, "A", x, u, p))
    assert_equal_to_rounding(B_p, B, fns.jacobian_p, term_scale(fns.jacobian_p, "B", x, u, p))
    assert_equal_to_rounding(
        fns.step_p(x, u, DT, p), reference.step(x, u, DT), fns.step_p, term_scale(fns.step_p, "x_next", x, u, p, dt=DT)
    )


def test_absolute_magnitude_sums_the_terms_that_cancel():
    """By hand: g = (x + y)^2 - x^2 - 2 x y - y^2 + 3 x / y is 3 x / y, and its terms have the
    magnitude (|x| + |y|)^2 + x^2 + 2 |x y| + y^2 + 3 |x| / |y|; h = sin(x) sin(x) has
    (|sin x| + |cos x| |x|)^2, the argument's term through the slope in each factor."""
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    g = (x + y) * (x + y) - x * x - 2 * x * y - y * y + 3 * x / y
    fn = ca.Function("g", [x, y], [g, ca.sin(x) * ca.sin(x)], ["x", "y"], ["g", "h"])
    a, b = -2.0, 0.5
    assert float(fn(a, b)[0]) == 3 * a / b  # the squares cancel exactly at these numbers
    terms = (abs(a) + abs(b)) ** 2 + a * a + 2 * abs(a * b) + b * b + 3 * abs(a) / abs(b)
    assert absolute_magnitude(fn, "g", {"x": a, "y": b}) == pytest.approx([terms], rel=4 * EPS)
    a_sin = abs(np.sin(a)) + abs(np.cos(a)) * abs(a)
    assert absolute_magnitude(fn, "h", {"x": a, "y": b}) == pytest.approx([a_sin**2], rel=4 * EPS)
    # Where terms cancel exactly for every x and y, the derivative estimate is 0 and the sum is not.
    zero = ca.Function("c", [x, y], [(x + y) * (x + y) - x * x - 2 * x * y - y * y], ["x", "u"], ["c"])
    assert absolute_magnitude(zero, "c", {"x": a, "u": b}) == pytest.approx([terms - 3 * abs(a) / abs(b)], rel=4 * EPS)


@pytest.mark.parametrize("config", sweep(ALL_CONFIGURATIONS))
def test_p_forms_at_the_default_parameters_equal_the_constant_forms(functions_factory, config):
    """Not bit for bit: with the parameters as constants CasADi folds and re-associates them when
    it builds the graph ((x*3)*7 becomes 21*x), while with p symbolic the order of SymPy's
    products is kept, so the two graphs round differently.  They agree to rounding."""
    fns = functions_factory(**config)
    p = fns.default_parameters
    rng = np.random.default_rng(21)
    for _ in range(5):
        assert_p_forms_equal(fns, p, fns, *random_point(fns.model, rng))


@pytest.mark.parametrize("config", sweep(ALL_CONFIGURATIONS))
def test_p_forms_with_changed_parameters_equal_a_regenerated_model(paper_params, functions_factory, config):
    fns = functions_factory(**config)
    changes = dict(CHANGES[config["inputs"]], **({"L": 3e-4} if config["inductance"] else {}))
    other = build_functions(build_model(paper_params.replace(**config, **changes)))
    assert other.parameter_names == fns.parameter_names
    p = other.default_parameters
    assert np.count_nonzero(p != fns.default_parameters) >= 4  # the change reached p
    rng = np.random.default_rng(8)
    for _ in range(3):
        assert_p_forms_equal(fns, p, other, *random_point(fns.model, rng))


def test_heavier_vehicle_falls_by_the_closed_form(functions_factory):
    """z'' = T/m - g at level attitude: doubling m halves z'' + g (hand, eq. 11)."""
    fns = functions_factory(rotation="exact", inputs="voltage", frame="x", inductance=False)
    x, u = random_point(fns.model, np.random.default_rng(3))
    x[fns.model.state_index("phi")] = x[fns.model.state_index("theta")] = 0.0
    g = fns.model.params["g"]
    zdd = float(fns.dynamics_p(x, u, fns.parameter_vector(m=2 * fns.model.params["m"]))[fns.model.state_index("z_dot")])
    zdd_1 = float(fns.dynamics(x, u)[fns.model.state_index("z_dot")])
    # Both sides are T/m - g evaluated in a few operations: a few eps of T/m.
    assert zdd + g == pytest.approx((zdd_1 + g) / 2, rel=16 * EPS)


@pytest.mark.parametrize("config", sweep(ALL_CONFIGURATIONS))
def test_jacobian_params_against_central_differences(functions_factory, config):
    """Central differences in p_k with h_k = eps^(1/3) |p_k| err by h^2/6 f''' (truncation) plus
    2 n eps S / (2 h) (rounding of the two evaluations of f, S the term scale).  Scaled by
    |p_k|: the truncation part is k(k+1)(k+2)/6 eps^(2/3) S for a term in p_k^-k, at most
    4 eps^(2/3) S for the powers |k| <= 2 that f has; the rounding part is n eps^(2/3) S."""
    fns = functions_factory(**config)
    p = fns.default_parameters
    x, u = random_point(fns.model, np.random.default_rng(12))
    J = np.array(fns.jacobian_params(x, u, p))
    assert J.shape == (fns.model.nx, len(p))
    f = lambda q: np.array(fns.dynamics_p(x, u, q)).ravel()  # noqa: E731
    fd = np.empty_like(J)
    for k in range(len(p)):
        h = EPS ** (1 / 3) * abs(p[k])
        e = np.zeros_like(p)
        e[k] = h
        fd[:, k] = (f(p + e) - f(p - e)) / (2 * h)
    scale = term_scale(fns.dynamics_p, "xdot", x, u, p)
    tol = (4 + fns.dynamics_p.n_instructions()) * EPS ** (2 / 3) * scale
    assert np.all(np.abs(J - fd) * np.abs(p) <= tol[:, None])
    # Not a vacuous comparison: every parameter moves some row, and most rows are moved.
    assert np.all(np.max(np.abs(J) * np.abs(p), axis=0) > 1e3 * tol.min())


def test_jacobian_params_closed_forms(functions_factory):
    """By hand at level attitude, speed inputs: z'' = b sum(Omega^2)/m - g, so d z''/dm =
    -(z'' + g)/m, d z''/db = sum(Omega^2)/m, d z''/dg = -1."""
    fns = functions_factory(rotation="paper", inputs="speed", frame="plus")
    m = fns.model
    x = np.zeros(m.nx)
    u = np.array([400.0, 410.0, 420.0, 430.0])
    p = fns.default_parameters
    J = np.array(fns.jacobian_params(x, u, p))
    row, col = m.state_index("z_dot"), fns.parameter_names.index
    zdd = float(fns.dynamics_p(x, u, p)[row])
    mass, g = p[col("m")], p[col("g")]
    assert J[row, col("m")] == pytest.approx(-(zdd + g) / mass, rel=8 * EPS)
    assert J[row, col("b")] == pytest.approx(np.sum(u**2) / mass, rel=8 * EPS)
    assert J[row, col("g")] == -1.0


def test_p_functions_are_saved_with_named_inputs_and_outputs(functions_factory, tmp_path):
    fns = functions_factory(rotation="paper", inputs="voltage", frame="plus", inductance=True)
    fns.save(tmp_path)
    for name in ("dynamics_p", "step_p", "jacobian_p", "jacobian_params"):
        assert name in FUNCTION_NAMES and (tmp_path / f"{name}.casadi").is_file()
    signatures = {
        "dynamics_p": (["x", "u", "p"], ["xdot"]),
        "step_p": (["x", "u", "dt", "p"], ["x_next"]),
        "jacobian_p": (["x", "u", "p"], ["A", "B"]),
        "jacobian_params": (["x", "u", "p"], ["dxdot_dp"]),
    }
    x, u = random_point(fns.model, np.random.default_rng(4))
    p = fns.parameter_vector(m=0.6)
    for name, (ins, outs) in signatures.items():
        loaded = load_function(tmp_path / f"{name}.casadi")
        assert loaded.name_in() == ins and loaded.name_out() == outs
        args = {"x": x, "u": u, "p": p, "dt": DT}
        got, want = loaded(**{k: args[k] for k in ins}), getattr(fns, name)(**{k: args[k] for k in ins})
        for key in outs:  # the same graph, deserialised: bit for bit
            assert np.array_equal(np.array(got[key]), np.array(want[key]))
    assert load_function(tmp_path / "jacobian_params.casadi").size_out(0) == (fns.model.nx, len(p))


def test_step_p_uses_the_same_substeps_as_step(paper_params):
    fns = build_functions(build_model(paper_params.replace(rotation="exact", substeps=4)))
    one = build_functions(build_model(paper_params.replace(rotation="exact", substeps=1)))
    x, u = random_point(fns.model, np.random.default_rng(2))
    p = fns.default_parameters
    xs = x
    for _ in range(4):
        xs = np.array(one.step_p(xs, u, 0.0025, p)).ravel()
    got = np.array(fns.step_p(x, u, 0.01, p)).ravel()
    # The same 16 stage evaluations in the same order: the sub-step 0.01/4 is 0.0025 exactly in
    # binary (division by a power of two), so the results are identical bit for bit.
    np.testing.assert_array_equal(got, xs)
    assert not np.array_equal(got, np.array(one.step_p(x, u, 0.01, p)).ravel())  # 4 substeps are not 1


# --- the checker -------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def voltage_fns(functions_factory):
    return functions_factory(rotation="paper", inputs="voltage", frame="plus", inductance=True)


def test_default_parameters_follow_model_parameters(voltage_fns):
    fns = voltage_fns
    p = fns.default_parameters
    assert isinstance(p, np.ndarray) and p.dtype == float and p.shape == (len(fns.model.parameters),)
    assert [(q.name, q.value) for q in fns.model.parameters] == list(zip(fns.parameter_names, p))
    assert fns.parameter_names == tuple(sorted(fns.parameter_names))
    p[0] = -1.0  # a copy: the model is not changed
    assert fns.default_parameters[0] > 0
    np.testing.assert_array_equal(check_parameter_vector(fns.model, fns.default_parameters), fns.default_parameters)


def _message(fns, **values) -> str:
    p = fns.default_parameters
    for name, value in values.items():
        p[fns.parameter_names.index(name)] = value
    with pytest.raises(QuadgenError) as info:
        check_parameter_vector(fns.model, p)
    text = str(info.value)
    assert "\n" not in text
    return text


def test_checker_messages(voltage_fns):
    fns = voltage_fns
    i = fns.parameter_names.index
    assert _message(fns, m=0.0) == f"p[{i('m')}] = m = 0.0 kg: must be > 0 (vehicle mass)"
    assert _message(fns, Iy=-5e-3) == f"p[{i('Iy')}] = Iy = -0.005 kg*m^2: must be > 0 (inertia about y_B)"
    assert _message(fns, l=-0.2) == f"p[{i('l')}] = l = -0.2 m: must be > 0 (arm length, rotor axis to centre of mass)"
    assert _message(fns, Ix=float("nan")) == f"p[{i('Ix')}] = Ix = nan kg*m^2: must be finite (not NaN or inf)"
    assert _message(fns, b=float("inf")).startswith(f"p[{i('b')}] = b = inf N*s^2: must be finite")
    assert _message(fns, Iz=0.02) == (
        f"p[{i('Iz')}] = Iz = 0.02 kg*m^2: violates the triangle inequality of principal inertias: "
        "Ix + Iy = 0.01 < Iz; no rigid body has these inertias"
    )
    assert _message(fns, J_rot=0.0).startswith(f"p[{i('J_rot')}] = J_rot = 0.0 kg*m^2: must be > 0")
    assert _message(fns, L=0.0).startswith(f"p[{i('L')}] = L = 0.0 H: must be > 0")


def test_checker_shape_and_speed_mode_rules(functions_factory):
    fns = functions_factory(rotation="paper", inputs="speed", frame="plus")
    names = ", ".join(fns.parameter_names)
    with pytest.raises(QuadgenError, match=rf"has 3 entries; this model's p has 9, in the order {names}$"):
        check_parameter_vector(fns.model, [1.0, 2.0, 3.0])
    p = fns.default_parameters
    p[fns.parameter_names.index("J_rot")] = 0.0  # no gyroscopic term: valid with speed inputs
    check_parameter_vector(fns.model, p)
    assert _message(fns, J_rot=-1e-7).startswith("p[3] = J_rot = -1e-07 kg*m^2: must be >= 0")
    with pytest.raises(QuadgenError, match=r"^parameter 'Ke' is not a parameter of this model's f; p holds: Ix, "):
        fns.parameter_vector(Ke=0.01)
    assert fns.parameter_vector(m=0.7)[fns.parameter_names.index("m")] == 0.7
    with pytest.raises(QuadgenError, match=r"= m = -0.7 kg: must be > 0"):
        fns.parameter_vector(m=-0.7)
