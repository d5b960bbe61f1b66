"""The symbolic model against hand derivations, closed forms and physical invariants."""

import math

import numpy as np
import pytest
import sympy as sp
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from helpers import ALL_CONFIGURATIONS, first_fast, sweep
from quadgen.codegen.functions import attitude_function
from quadgen.model.parameters import ROTATIONS
from quadgen.model.rotational_forms import ROTATIONAL_FORMS
from quadgen.model.signals import SignalKind

RNG_SEED = 20261213


def _num(model, expr, subs):
    values = {k: sp.Float(float(v)) for k, v in {**subs, **model.parameter_values}.items()}
    return float(sp.sympify(expr).xreplace(values))


def _hover_point(model):
    """Hover state and input from hand-derived closed forms (not from the trim solver)."""
    p = model.params
    weight = p["m"] * p["g"]
    omega_h = math.sqrt(weight / (4 * p.b))
    x = dict(zip(model.x, model.with_attitude(np.zeros(model.nx), 0.0, 0.0, 0.0)))
    if p.options.inputs == "wrench":
        u = [weight, 0.0, 0.0, 0.0]
    elif p.options.inputs == "speed":
        u = [omega_h] * 4
    elif p.options.inputs == "speed_command":  # each rotor at its command
        u = [omega_h] * 4
        x.update({model.symbol(f"Omega_{i}"): omega_h for i in range(1, 5)})
    elif p.options.inputs == "motor_command":  # the root of f u^2 + (1 - f) u = (Omega_h / Omega_full)^2
        f, s = p["thrust_model_factor"], (omega_h / p["full_speed"]) ** 2
        u = [math.sqrt(s) if f == 1 else (-(1 - f) + math.sqrt((1 - f) ** 2 + 4 * f * s)) / (2 * f)] * 4
        x.update({model.symbol(f"Omega_{i}"): omega_h for i in range(1, 5)})
    else:
        current = p.d * omega_h**2 / p["Kt"]  # Kt i = d Omega^2
        u = [p["R"] * current + p["Ke"] * omega_h] * 4  # V = R i + Ke Omega
        for i in range(1, 5):
            x[model.symbol(f"Omega_{i}")] = omega_h
            if p.options.inductance:
                x[model.symbol(f"i_{i}")] = current
    return x, dict(zip(model.u, u))


def test_paper_form_equals_hand_derivation(model_factory):
    """Speed inputs, '+' frame, paper form, derived by hand under the conventions of docs/conventions.md."""
    m = model_factory(rotation="paper", inputs="speed", frame="plus")
    S = {
        n: m.symbol(n)
        for n in (
            "phi",
            "theta",
            "psi",
            "phi_dot",
            "theta_dot",
            "psi_dot",
            "m",
            "g",
            "Ix",
            "Iy",
            "Iz",
            "l",
            "b",
            "d",
            "J_rot",
        )
    }
    O = [m.symbol(f"Omega_{i}") for i in range(1, 5)]
    c, s = sp.cos, sp.sin
    ph, th, ps = S["phi"], S["theta"], S["psi"]
    p, q, r = S["phi_dot"], S["theta_dot"], S["psi_dot"]
    T = S["b"] * sum(w**2 for w in O)
    Om = -O[0] + O[1] - O[2] + O[3]
    expected = [
        S["phi"] * 0 + m.symbol("x_dot"),
        (c(ph) * s(th) * c(ps) + s(ph) * s(ps)) * T / S["m"],
        m.symbol("y_dot"),
        (c(ph) * s(th) * s(ps) - s(ph) * c(ps)) * T / S["m"],
        m.symbol("z_dot"),
        -S["g"] + c(ph) * c(th) * T / S["m"],
        p,
        (q * r * (S["Iy"] - S["Iz"]) - S["J_rot"] * q * Om + S["l"] * S["b"] * (O[3] ** 2 - O[1] ** 2)) / S["Ix"],
        q,
        (p * r * (S["Iz"] - S["Ix"]) + S["J_rot"] * p * Om + S["l"] * S["b"] * (O[2] ** 2 - O[0] ** 2)) / S["Iy"],
        r,
        (p * q * (S["Ix"] - S["Iy"]) + S["d"] * (O[0] ** 2 - O[1] ** 2 + O[2] ** 2 - O[3] ** 2)) / S["Iz"],
    ]
    for k, (got, want) in enumerate(zip(m.f, expected)):
        assert sp.expand(got - want) == 0, (m.state_names[k], got, want)


@pytest.mark.parametrize("config", sweep(ALL_CONFIGURATIONS))
def test_hover_is_an_equilibrium(model_factory, config):
    model = model_factory(**config)
    x, u = _hover_point(model)
    xdot = [_num(model, e, {**x, **u}) for e in model.f]
    # Rounding bound: a few ulps of the largest balanced term, the rotor's d Omega^2 / J_rot
    # (about 7e4 rad/s^2 in voltage mode) or g.
    p = model.params
    scale = max(p["g"], p.d * (p["m"] * p["g"] / (4 * p.b)) / p.J_rot)
    assert np.max(np.abs(xdot)) < 16 * np.finfo(float).eps * scale


@pytest.mark.parametrize("inputs", ["wrench", "speed"])
def test_free_fall(model_factory, inputs):
    model = model_factory(rotation="exact", inputs=inputs, frame="plus")
    rng = np.random.default_rng(RNG_SEED)
    x = dict(zip(model.x, rng.uniform(-0.5, 0.5, model.nx)))
    x.update({model.symbol(n): 0.0 for n in ("phi_dot", "theta_dot", "psi_dot")})
    u = {s: 0.0 for s in model.u}
    if inputs == "wrench":  # sqrt(0) rotor speeds; evaluate at a tiny thrust instead of at the branch point
        u[model.u[0]] = 0.0
    xdot = [_num(model, e, {**x, **u}) for e in model.f]
    accel = {n: xdot[model.state_index(n)] for n in ("x_dot", "y_dot", "z_dot", "phi_dot", "theta_dot", "psi_dot")}
    assert accel.pop("z_dot") == pytest.approx(-9.81, abs=1e-14)
    assert all(abs(a) < 1e-14 for a in accel.values()), accel


@pytest.mark.parametrize("frame", ["plus", "x"])
def test_equal_rotor_speeds_give_no_moments(model_factory, frame):
    model = model_factory(rotation="paper", inputs="speed", frame=frame)
    w = sp.Symbol("w", positive=True)
    equal = {s: w for s in model.u}
    for name in ("tau_x", "tau_y", "tau_z", "Omega_r"):
        idx = [s.name for s in model.stage].index(name)
        assert sp.expand(model.stage_exprs[idx].xreplace(equal)) == 0
    thrust = model.stage_exprs[0].xreplace(equal)
    assert sp.expand(thrust - 4 * model.symbol("b") * w**2) == 0


def test_x_frame_is_plus_frame_turned_45_degrees(model_factory):
    plus = model_factory(rotation="paper", inputs="speed", frame="plus")
    xfr = model_factory(rotation="paper", inputs="speed", frame="x")
    turn = sp.Matrix([[sp.cos(sp.pi / 4), -sp.sin(sp.pi / 4)], [sp.sin(sp.pi / 4), sp.cos(sp.pi / 4)]])
    rows = lambda mdl: sp.Matrix([mdl.stage_exprs[1], mdl.stage_exprs[2]])  # noqa: E731
    assert sp.simplify(rows(xfr) - turn * rows(plus)) == sp.zeros(2, 1)
    for k in (0, 3, 4):  # thrust, yaw moment and residual speed do not depend on the turn
        assert sp.expand(xfr.stage_exprs[k] - plus.stage_exprs[k]) == 0


def test_wrench_mode_equals_speed_mode_through_the_mixer(model_factory):
    speed = model_factory(rotation="exact", inputs="speed", frame="x")
    wrench = model_factory(rotation="exact", inputs="wrench", frame="x")
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(5):
        x = rng.uniform(-0.6, 0.6, 12)
        omegas = rng.uniform(200, 400, 4)
        u_wrench = np.array(
            speed.stage_exprs[:4, 0].xreplace(dict(zip(speed.u, omegas))).xreplace(speed.parameter_values), dtype=float
        ).ravel()
        f_speed = [_num(speed, e, {**dict(zip(speed.x, x)), **dict(zip(speed.u, omegas))}) for e in speed.f]
        f_wrench = [_num(wrench, e, {**dict(zip(wrench.x, x)), **dict(zip(wrench.u, u_wrench))}) for e in wrench.f]
        np.testing.assert_allclose(f_wrench, f_speed, rtol=1e-10, atol=1e-10)


def _jacobian_at(model, point):
    xu = sp.Matrix([*model.x, *model.u])
    jac = model.f.jacobian(xu)
    values = {k: sp.Float(float(v)) for k, v in {**point, **model.parameter_values}.items()}
    return np.array(jac.xreplace(values), dtype=float)


@pytest.mark.parametrize("inputs", first_fast(["wrench", "speed", "voltage", "speed_command"]))
def test_exact_and_paper_forms_agree_at_hover_and_differ_away(model_factory, inputs):
    paper = model_factory(rotation="paper", inputs=inputs, frame="plus")
    exact = model_factory(rotation="exact", inputs=inputs, frame="plus")
    x, u = _hover_point(paper)
    np.testing.assert_allclose(_jacobian_at(exact, {**x, **u}), _jacobian_at(paper, {**x, **u}), rtol=0, atol=1e-12)
    away = dict(x)
    away.update(
        {
            paper.symbol("phi"): 0.3,
            paper.symbol("theta"): -0.2,
            paper.symbol("phi_dot"): 0.5,
            paper.symbol("theta_dot"): 0.4,
            paper.symbol("psi_dot"): -0.7,
        }
    )
    f_paper = np.array([_num(paper, e, {**away, **u}) for e in paper.f])
    f_exact = np.array([_num(exact, e, {**away, **u}) for e in exact.f])
    assert np.max(np.abs(f_paper - f_exact)) > 1e-2


def test_exact_form_conserves_energy_and_angular_momentum_torque_free(model_factory):
    """Torque-free rigid body: 0.5 w'Iw and |R I w| are invariants of the exact form."""
    model = model_factory(rotation="exact", inputs="wrench", frame="plus")
    names = ("phi", "theta", "psi", "phi_dot", "theta_dot", "psi_dot")
    syms = [model.symbol(n) for n in names]
    rows = [model.state_index(n) for n in ("phi_dot", "theta_dot", "psi_dot")]
    # Zero wrench is the sqrt branch point of the rotor speeds; the gyroscopic term vanishes
    # with J_rot = 0, so set the rotating inertia to zero for this rigid-body check.
    subs = {model.symbol("J_rot"): 0, **{s: 0 for s in model.u}}
    accel = [model.f[k].xreplace(subs).xreplace(model.parameter_values) for k in rows]
    rhs = sp.lambdify(syms, [syms[3], syms[4], syms[5], *accel], "math")
    from quadgen.model.frames import body_to_inertial, euler_rate_matrix

    ph, th, ps = sp.symbols("ph th ps")
    W = sp.lambdify((ph, th), euler_rate_matrix(ph, th), "numpy")
    R = sp.lambdify((ph, th, ps), body_to_inertial(ph, th, ps), "numpy")
    inertia = np.diag([model.params[k] for k in ("Ix", "Iy", "Iz")])

    def invariants(y):
        omega = W(y[0], y[1]) @ y[3:6]
        return 0.5 * omega @ inertia @ omega, R(y[0], y[1], y[2]) @ inertia @ omega

    y0 = np.array([0.1, -0.2, 0.3, 1.0, -0.5, 2.0])
    sol = solve_ivp(lambda t, y: rhs(*y), (0.0, 3.0), y0, rtol=1e-11, atol=1e-12, method="DOP853")
    e0, h0 = invariants(y0)
    e1, h1 = invariants(sol.y[:, -1])
    # Integrator error per unit time is bounded by rtol; over 3 s allow 100 x rtol relative drift.
    assert abs(e1 - e0) / e0 < 1e-9
    np.testing.assert_allclose(h1, h0, rtol=0, atol=1e-9 * np.linalg.norm(h0))
    assert np.ptp(sol.y[1]) > 0.1  # it did tumble


def test_voltage_mode_motor_steady_state(model_factory, paper_params):
    model = model_factory(rotation="paper", inputs="voltage", frame="plus", inductance=False)
    p = paper_params
    omega, volts = 400.0, None
    volts = p["R"] * p.d * omega**2 / p["Kt"] + p["Ke"] * omega
    x = dict(zip(model.x, model.with_attitude(np.zeros(model.nx), 0.0, 0.0, 0.0)))
    x.update({model.symbol(f"Omega_{i}"): omega for i in range(1, 5)})
    u = {s: volts for s in model.u}
    for i in range(1, 5):
        assert abs(_num(model, model.f[model.state_index(f"Omega_{i}")], {**x, **u})) < 1e-9
    # Thrust of the four rotors lifts at 4 b Omega^2.
    zdd = _num(model, model.f[model.state_index("z_dot")], {**x, **u})
    assert zdd == pytest.approx(4 * p.b * omega**2 / p["m"] - p["g"], rel=1e-12)


# --- Rotor angular momentum: the reaction to spinning a rotor up or down ---------------------
SPIN = (-1, 1, -1, 1)  # s_i of docs/conventions.md: rotors 1 and 3 clockwise, 2 and 4 counter-clockwise


@pytest.mark.parametrize("rotation", ["paper", "exact"])
def test_voltage_mode_yaw_moment_includes_the_spin_up_reaction(model_factory, rotation):
    """Hand derivation, paper form and exact form at phi = theta = 0 with no roll/pitch rates:
    Iz psi_ddot = -sum(s_i d Omega_i^2) - J_rot sum(s_i Omega_i_dot), with the motor's own
    J_rot Omega_i_dot = Kt (V_i - Ke Omega_i)/R - d Omega_i^2.  The drag terms cancel: the body
    feels the motors' torque, -sum(s_i Kt i_i)."""
    m = model_factory(rotation=rotation, inputs="voltage", frame="plus", inductance=False)
    S = {n: m.symbol(n) for n in ("Iz", "J_rot", "Kt", "Ke", "R", "d")}
    O = [m.symbol(f"Omega_{i}") for i in range(1, 5)]
    V = [m.symbol(f"V_{i}") for i in range(1, 5)]
    rates = [(S["Kt"] * (v - S["Ke"] * w) / S["R"] - S["d"] * w**2) / S["J_rot"] for v, w in zip(V, O)]
    want = (
        -sum(s * S["d"] * w**2 for s, w in zip(SPIN, O)) - S["J_rot"] * sum(s * a for s, a in zip(SPIN, rates))
    ) / S["Iz"]
    level = {m.symbol(n): 0 for n in ("phi", "theta", "phi_dot", "theta_dot")}
    got = m.f[m.state_index("psi_dot")].xreplace(level)
    assert sp.simplify(got - want) == 0
    # Sign: more voltage on counter-clockwise rotor 2 turns the body clockwise, dpsi_ddot/dV_2 = -Kt/(R Iz).
    assert sp.simplify(sp.diff(got, V[1]) + S["Kt"] / (S["R"] * S["Iz"])) == 0


@pytest.mark.parametrize("rotation", ["paper", "exact"])
def test_speed_mode_has_no_spin_up_reaction(model_factory, rotation):
    """With speed inputs the speeds' derivatives are unknown: the yaw moment is the drag reaction alone."""
    m = model_factory(rotation=rotation, inputs="speed", frame="plus")
    O = [m.symbol(f"Omega_{i}") for i in range(1, 5)]
    level = {m.symbol(n): 0 for n in ("phi", "theta", "phi_dot", "theta_dot")}
    want = -sum(s * m.symbol("d") * w**2 for s, w in zip(SPIN, O)) / m.symbol("Iz")
    assert sp.expand(m.f[m.state_index("psi_dot")].xreplace(level) - want) == 0


def _rk4_factor(z: float) -> float:
    """RK4's amplification of y' = z y / dt over one step (z = lambda dt)."""
    return 1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24


@pytest.mark.parametrize("rotation", ["paper", "exact"])
@pytest.mark.parametrize("inputs", ["voltage", "speed_command"])
def test_yaw_spin_up_conserves_total_angular_momentum(functions_factory, rotation, inputs):
    """With the drag torque off (d = 0 in the runtime parameter vector), nothing acts on the
    vehicle about z: Iz psi_dot + J_rot sum(s_i Omega_i) stays 0 from rest, exactly.

    A yaw step from rest: rotors 1 and 3 (clockwise) driven harder than 2 and 4, opposite rotors
    equal, so no roll or pitch.  Each rotor follows a first-order lag, Omega_i' = (W_i - Omega_i)/T
    (voltage without L and d = 0: W_i = V_i/Ke, T = J_rot R/(Kt Ke); speed_command: W_i the
    command, T = tau), so psi_dot(t) = -(J_rot/Iz) sum s_i W_i (1 - exp(-t/T)).  RK4 keeps linear
    invariants exactly (each stage is a linear combination of f), so the momentum holds to
    rounding; and on this linear system it is exactly W (1 - R(-dt/T)^k), R the RK4 factor."""
    fns = functions_factory(rotation=rotation, inputs=inputs, frame="plus", inductance=False)
    model, p = fns.model, fns.model.params
    pvec = fns.default_parameters
    pvec[fns.parameter_names.index("d")] = 0.0
    J, Iz = p.J_rot, p["Iz"]
    if inputs == "voltage":
        u = np.array([6.0, 3.0, 6.0, 3.0])  # [V]
        targets, lag = u / p["Ke"], J * p["R"] / (p["Kt"] * p["Ke"])
    else:
        u = np.array([900.0, 450.0, 900.0, 450.0])  # [rad/s]
        targets, lag = u, p["tau"]
    dt, n = lag / 40, 400  # 10 time constants
    speeds = list(model.state_indices(SignalKind.ROTOR_SPEED))
    ipsi = model.state_index("psi_dot")
    x = np.zeros(model.nx)
    momentum_scale = J * np.sum(targets)  # [kg m^2/s], the largest term of the balance
    worst_momentum = worst_discrete = worst_exact = 0.0
    factor = _rk4_factor(-dt / lag)
    for k in range(1, n + 1):
        x = np.array(fns.step_p(x, u, dt, pvec)).ravel()
        momentum = Iz * x[ipsi] + J * np.dot(SPIN, x[speeds])
        worst_momentum = max(worst_momentum, abs(momentum))
        worst_discrete = max(worst_discrete, np.max(np.abs(x[speeds] - targets * (1 - factor**k))))
        worst_exact = max(worst_exact, np.max(np.abs(x[speeds] - targets * (1 - math.exp(-k * dt / lag)))))
    # Rounding: a few ulps of the largest term per step, accumulated over n steps.
    eps = np.finfo(float).eps
    assert worst_momentum < 8 * n * eps * momentum_scale
    assert worst_discrete < 8 * n * eps * np.max(targets)
    # Against the continuous closed form: RK4's own error, max_k |R^k - e^(-k dt/T)|, plus rounding.
    bound = max(abs(factor**k - math.exp(-k * dt / lag)) for k in range(n + 1)) * np.max(targets)
    assert worst_exact < 1.01 * bound + 8 * n * eps * np.max(targets)
    # The body did turn, the way the reaction says: the clockwise rotors gained more (-z_B)
    # momentum, so the body turns counter-clockwise: psi_dot = -(J/Iz) sum(s_i Omega_i) > 0.
    want = -(J / Iz) * np.dot(SPIN, targets) * (1 - factor**n)
    assert want > 0 and x[ipsi] == pytest.approx(want, rel=1e-9)
    assert np.max(np.abs(x[[model.state_index(k) for k in ("phi", "theta", "phi_dot", "theta_dot")]])) == 0.0


@pytest.mark.parametrize("rotation", ROTATIONS)
def test_each_rotational_form_gives_its_attitude_euler_angles_and_body_rates(functions_factory, rotation):
    """attitude_function, from the form object: R is the ZYX rotation of its Euler angles (scipy's
    intrinsic ZYX, independent of the derivation), and omega is the rate states (quaternion form)
    or W(phi, theta) eta_dot written out here (Euler forms)."""
    model = functions_factory(rotation=rotation, inputs="speed", frame="plus", inductance=False).model
    assert model.form is ROTATIONAL_FORMS[rotation] and model.form.name == rotation
    assert model.state_names[: len(model.form.states)] == tuple(s.name for s in model.form.states)
    rng = np.random.default_rng(3)
    f = attitude_function(model)
    for _ in range(5):
        x = model.with_attitude(rng.normal(size=model.nx), *rng.uniform(-1.2, 1.2, 3))
        R, eta, omega = (np.array(v) for v in f(x))
        assert R == pytest.approx(Rotation.from_euler("ZYX", eta.ravel()[::-1]).as_matrix(), abs=1e-14)
        if rotation == "quaternion":
            expected = x[list(model.state_indices(SignalKind.BODY_RATE))]
        else:
            phi, theta = (x[model.state_index_of(SignalKind.ANGLE, axis=a)] for a in "xy")
            eta_dot = x[list(model.state_indices(SignalKind.ANGLE_RATE))]
            sp_, cp, st, ct = math.sin(phi), math.cos(phi), math.sin(theta), math.cos(theta)
            w = np.array([[1, 0, -st], [0, cp, sp_ * ct], [0, -sp_, cp * ct]])
            expected = w @ eta_dot
        assert omega.ravel() == pytest.approx(expected, rel=1e-14, abs=1e-14)
