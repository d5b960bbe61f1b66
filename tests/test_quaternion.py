"""The quaternion form (docs/conventions.md "Quaternion attitude"), checked against the exact Euler form,
against conservation laws and against its own step's unit norm.

Independent references: scipy's ``Rotation`` gives the quaternion of ZYX angles (its
intrinsic "ZYX" is R = Rz(psi) Ry(theta) Rx(phi)); the body rates of the exact form are
omega = W(phi, theta) eta_dot (docs/conventions.md).

Tolerances come from the method.  RK4 is fourth order, so for a run with step h the global
error is e_h ~ C h^4 and Richardson's estimate is e_h ~ (x_h - x_{h/2}) 16/15.  Two RK4 runs of
the same motion in two coordinate systems differ by at most the sum of their errors; the tests
allow twice the estimate (the estimate holds to leading order only) plus rounding: each step
adds a few ulps of every state, ``ROUNDING_ULPS`` eps |x| per step, summed over the steps.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
import sympy as sp
from scipy.spatial.transform import Rotation

from helpers import FLOAT_EPS, FLOAT_RTOL, first_fast
from quadgen.codegen.functions import build_functions, euler_function
from quadgen.model import build_model
from quadgen.model.frames import euler_rate_matrix
from quadgen.model.signals import SignalKind

EPS = np.finfo(float).eps
ROUNDING_ULPS = 64.0  # per step and state: RK4's four stages of ~ten operations each, with margin
MODES = [("wrench", False), ("speed", False), ("voltage", False), ("voltage", True), ("speed_command", False)]


def quaternion_params(params, **options):
    """``params`` with ``rotation = "quaternion"`` (and other options), through the loader's checks."""
    return params.replace(rotation="quaternion", **options)


_CACHE: dict = {}


def pair(params, inputs: str, frame: str, inductance: bool):
    """(exact, quaternion) ModelFunctions of one input mode and frame (cached)."""
    key = (inputs, frame, inductance)
    if key not in _CACHE:
        base = params.replace(rotation="exact", inputs=inputs, frame=frame, inductance=inductance)
        _CACHE[key] = (build_functions(build_model(base)), build_functions(build_model(quaternion_params(base))))
    return _CACHE[key]


_W = sp.lambdify(sp.symbols("phi theta"), euler_rate_matrix(*sp.symbols("phi theta")), "numpy")


def exact_to_quaternion(xe: np.ndarray, nx_mode: int) -> np.ndarray:
    """States of the exact form (columns) in the coordinates of the quaternion form."""
    phi, phid, theta, thetad, psi, psid = xe[6:12]
    quat_xyzw = Rotation.from_euler("ZYX", np.stack([psi, theta, phi], axis=1)).as_quat()
    q = np.roll(quat_xyzw, 1, axis=1).T  # scalar first
    rates = np.stack([phid, thetad, psid])
    omega = np.column_stack([np.array(_W(phi[j], theta[j]), dtype=float) @ rates[:, j] for j in range(phi.size)])
    return np.vstack([xe[:6], q, omega, xe[12 : 12 + nx_mode]])


def random_points(exact_fns, quat_fns, n: int, rng):
    """n states of the exact form away from the singularity, and inputs near hover.

    |phi|, |theta| < 0.6 rad, rates below 0.3 rad/s, rotor speeds within 0.2 % of hover (the
    mode's inputs and rotor states for those speeds).
    """
    model, params = exact_fns.model, exact_fns.model.params
    xe = np.zeros((model.nx, n))
    for axis in "xyz":
        xe[model.state_index_of(SignalKind.POSITION, axis)] = rng.uniform(-5, 5, n)
        xe[model.state_index_of(SignalKind.VELOCITY, axis)] = rng.uniform(-3, 3, n)
        xe[model.state_index_of(SignalKind.ANGLE, axis)] = (
            rng.uniform(-0.6, 0.6, n) if axis != "z" else rng.uniform(-math.pi, math.pi, n)
        )
        xe[model.state_index_of(SignalKind.ANGLE_RATE, axis)] = rng.uniform(-0.3, 0.3, n)
    hover = math.sqrt(params["m"] * params["g"] / (4 * params.b))
    speeds = hover * (1 + rng.uniform(-2e-3, 2e-3, (4, n)))
    mixer = np.array(model.mixer.subs(model.parameter_values), dtype=float)
    us = np.zeros((model.nu, n))
    for j in range(n):
        if model.mode.name == "wrench":
            us[:, j] = mixer @ speeds[:, j] ** 2
        else:
            us[:, j] = model.mode.inputs_for_speeds(params, speeds[:, j])
        mode_states = list(model.mode_state_indices)
        if mode_states:
            xe[mode_states, j] = model.mode.steady_states(params, hover)
            for r in range(4):
                xe[model.state_index_of(SignalKind.ROTOR_SPEED, rotor=r + 1), j] = speeds[r, j]
    return xe, us


# Above this many point-steps a run goes through the generated C (P_simulate_batch, about 200 ns
# per point-step) instead of CasADi's step (about 4 us in its virtual machine): the same RK4,
# equal to CasADi to rounding (tests/test_c_code.py), within ROUNDING_ULPS per step as well.
C_RUN_THRESHOLD = 100_000
C_BLOCK = 100  # steps per batch call: the states of a block are kept to track theta


def rk4_run(fns, x0, us, dt: float, steps: int, track_theta: bool = False):
    """``steps`` RK4 steps of every column of x0 (inputs ``us``, held); with ``track_theta`` also
    the largest |theta| met on the way (exact form)."""
    ith = fns.model.state_index_of(SignalKind.ANGLE, "y") if track_theta else None
    if x0.shape[1] * steps >= C_RUN_THRESHOLD:
        from quadgen.codegen.compiled import compile_functions

        c = compile_functions(fns, None, None, "not needed: no trim point in this test")
        x, worst = np.array(x0.T), 0.0
        for start in range(0, steps, C_BLOCK):
            n = min(C_BLOCK, steps - start)
            states, status = c.simulate_batch(x, np.repeat(us.T[:, None, :], n, axis=1), dt, path="batch")
            assert np.all(status == -1), "a run turned non-finite"
            if track_theta:
                worst = max(worst, float(np.max(np.abs(states[:, 1:, ith]))))
            x = states[:, -1, :]
        return x.T, worst
    step = fns.step.map(x0.shape[1])
    x, worst = ca.DM(x0), 0.0
    for _ in range(steps):
        x = step(x, us, dt)
        if track_theta:
            worst = max(worst, float(np.max(np.abs(np.asarray(x)[ith]))))
    return np.asarray(x), worst


def align_sign(q_ref: np.ndarray, q: np.ndarray) -> np.ndarray:
    """q or -q (the same rotation), whichever is nearer to q_ref, per column."""
    return q * np.sign(np.sum(q_ref * q, axis=0))


def compare_forms(paper_params, inputs, frame, inductance, n, dt, steps, seed):
    """Largest ratio |quaternion - exact| / tolerance over every state and point, and the largest
    |theta| of the exact runs."""
    exact, quat = pair(paper_params, inputs, frame, inductance)
    rng = np.random.default_rng(seed)
    xe0, us = random_points(exact, quat, n, rng)
    n_mode = len(exact.model.mode_state_indices)
    xq0 = exact_to_quaternion(xe0, n_mode)
    results = {}
    worst_theta = 0.0
    for k, h in enumerate((dt, dt / 2)):
        xe, th = rk4_run(exact, xe0, us, h, steps * 2**k, track_theta=True)
        xq, _ = rk4_run(quat, xq0, us, h, steps * 2**k)
        worst_theta = max(worst_theta, th)
        mapped = exact_to_quaternion(xe, n_mode)
        iq = list(quat.model.state_indices(SignalKind.ATTITUDE_QUATERNION))
        mapped[iq] = align_sign(xq[iq], mapped[iq])
        results[h] = (xq, mapped)
    (xq1, xe1), (xq2, xe2) = results[dt], results[dt / 2]
    estimate = 16 / 15 * (np.abs(xq1 - xq2) + np.abs(xe1 - xe2))
    rounding = ROUNDING_ULPS * EPS * steps * (1 + np.abs(xq1))
    tol = 2 * estimate + rounding
    return float(np.max(np.abs(xq1 - xe1) / tol)), float(np.max(np.abs(xq1 - xe1))), worst_theta


@pytest.mark.parametrize(
    ("dt", "steps"),
    [pytest.param(1e-3, 1, id="one-step"), pytest.param(1e-3, 1000, id="one-second", marks=pytest.mark.slow)],
)
def test_quaternion_form_equals_exact_form_at_1000_random_states(paper_params, dt, steps):
    ratio, err, worst_theta = compare_forms(paper_params, "speed", "plus", False, 1000, dt, steps, seed=11)
    assert worst_theta < 1.3, f"the exact runs came within {math.pi / 2 - worst_theta:.2f} rad of theta = pi/2"
    assert ratio <= 1.0, f"largest |difference| {err:.3e}, {ratio:.2f} times the derived tolerance"


@pytest.mark.parametrize("frame", ["plus", "x"])
@pytest.mark.parametrize(
    ("inputs", "inductance"),
    [
        pytest.param(m, L, id=m + ("-L" if L else ""), marks=[pytest.mark.slow] if k else [])
        for k, (m, L) in enumerate(MODES)
    ],
)
def test_every_input_mode_and_frame_agree_with_the_exact_form(paper_params, inputs, inductance, frame):
    """100 steps at 50 random points; with the inductance 0.1 ms steps (RK4 is stable only for
    dt < 2.78 L/R = 0.74 ms), else 1 ms."""
    dt = 1e-4 if inductance else 1e-3
    ratio, err, worst_theta = compare_forms(paper_params, inputs, frame, inductance, 50, dt, 100, seed=5)
    assert worst_theta < 1.3
    assert ratio <= 1.0, f"largest |difference| {err:.3e}, {ratio:.2f} times the derived tolerance"


def test_quaternion_norm_stays_one_over_1e5_steps(paper_params):
    """|q| = 1 to rounding after 10^5 renormalised steps of 1 ms (q / |q| has |.| - 1 within a
    few eps: four squares, a sqrt and a division, each rounded to 1/2 ulp).  The same RK4 without
    the renormalisation drifts far more, so the check can fail."""
    _, quat = pair(paper_params, "speed", "plus", False)
    model = quat.model
    iq = list(model.state_indices(SignalKind.ATTITUDE_QUATERNION))
    x0 = np.zeros(model.nx)
    x0[iq] = np.array([0.9, 0.1, -0.3, 0.2]) / np.linalg.norm([0.9, 0.1, -0.3, 0.2])
    x0[list(model.state_indices(SignalKind.BODY_RATE))] = [2.0, -1.5, 3.0]
    hover = math.sqrt(model.params["m"] * model.params["g"] / (4 * model.params.b))
    u = np.full(4, hover)  # no moment: the body tumbles torque-free at |omega| ~ 4 rad/s
    block = 1000
    acc = quat.step.mapaccum("acc", block)
    x, worst = ca.DM(x0), 0.0
    for _ in range(100):
        xs = np.asarray(acc(x, np.tile(u[:, None], block), 1e-3))
        worst = max(worst, float(np.max(np.abs(np.linalg.norm(xs[iq], axis=0) - 1))))
        x = ca.DM(xs[:, -1])
    assert worst <= 4 * EPS, f"| |q| - 1 | reached {worst:.3e}"

    # The same RK4 without renormalisation.  For q_dot = 1/2 Omega(omega) q (skew Omega) one RK4
    # step scales |q| by 1 - (h |omega| / 2)^6 / 144 + O(h^8): ~4e-19 at |omega| = 4 rad/s, 1 ms, so
    # 10^5 steps drift by ~4e-14 plus the rounding walk, well above the renormalised bound.
    xs_, us_, dts_ = ca.SX.sym("x", model.nx), ca.SX.sym("u", model.nu), ca.SX.sym("dt")
    f = quat.dynamics
    k1 = f(xs_, us_)
    k2 = f(xs_ + dts_ / 2 * k1, us_)
    k3 = f(xs_ + dts_ / 2 * k2, us_)
    k4 = f(xs_ + dts_ * k3, us_)
    raw = ca.Function("raw", [xs_, us_, dts_], [xs_ + dts_ / 6 * (k1 + 2 * k2 + 2 * k3 + k4)]).mapaccum("acc", block)
    x, drift = ca.DM(x0), 0.0
    for _ in range(100):
        xs = np.asarray(raw(x, np.tile(u[:, None], block), 1e-3))
        drift = max(drift, float(np.max(np.abs(np.linalg.norm(xs[iq], axis=0) - 1))))
        x = ca.DM(xs[:, -1])
    assert drift > 10 * 4 * EPS, f"without renormalisation the drift is only {drift:.3e}"


def _quaternion_matrix(q: np.ndarray) -> np.ndarray:
    """R(q) by scipy (independent of the model's derivation)."""
    return Rotation.from_quat([q[1], q[2], q[3], q[0]]).as_matrix()


def _conserved(model, p_values: dict, x: np.ndarray):
    """(rotational energy [J], total angular momentum in inertial axes [N m s]) of body and rotors."""
    inertia = np.diag([p_values["Ix"], p_values["Iy"], p_values["Iz"]])
    omega = x[list(model.state_indices(SignalKind.BODY_RATE))]
    q = x[list(model.state_indices(SignalKind.ATTITUDE_QUATERNION))]
    speeds = (
        x[list(model.state_indices(SignalKind.ROTOR_SPEED))]
        if model.state_indices(SignalKind.ROTOR_SPEED)
        else p_values["speeds"]
    )
    omega_r = float(np.dot([-1, 1, -1, 1], speeds))
    h = np.array([0.0, 0.0, p_values["J_rot"] * omega_r])
    return 0.5 * omega @ inertia @ omega, _quaternion_matrix(q) @ (inertia @ omega + h), inertia @ omega + h


@pytest.mark.parametrize("inputs", ["wrench", "speed", "voltage"])
def test_energy_and_angular_momentum_are_conserved_torque_free(paper_params, inputs):
    """No thrust and no drag (b = d = 0 in p): the only torques are the gyroscopic term and, in
    voltage mode, the motors' reaction, both internal.  The body's rotational energy is
    conserved where the rotor speeds are constant (the gyroscopic torque does no work), and
    the total angular momentum R(q) (I omega + h) in every mode, h = J_rot Omega_r z_B.

    Tolerance: |C(x_h) - C(x_0)| <= |dC/dx| |e_h| with e_h from Richardson (module docstring);
    |dC/dx| is bounded by |I| + 4 |I omega + h| (R(q) is quadratic in q with unit coefficients).
    """
    _, quat = pair(paper_params, inputs, "plus", False)
    model = quat.model
    values = {q.name: q.value for q in model.parameters}
    # Wrench mode: U = 0 is already torque-free (its inverted mixer needs b, d > 0).
    p = np.array([0.0 if q.name in ("b", "d") and inputs != "wrench" else q.value for q in model.parameters])
    hover = math.sqrt(model.params["m"] * model.params["g"] / (4 * model.params.b))
    speeds = np.array([0.8, 1.2, 0.8, 1.2]) * hover
    values["speeds"] = speeds
    x0 = np.zeros(model.nx)
    q0 = np.array([0.8, 0.2, -0.4, 0.3])
    x0[list(model.state_indices(SignalKind.ATTITUDE_QUATERNION))] = q0 / np.linalg.norm(q0)
    x0[list(model.state_indices(SignalKind.BODY_RATE))] = [1.0, -2.0, 0.5]
    if inputs == "wrench":
        u = np.zeros(4)  # no thrust, no moment; the inverted mixer gives Omega = 0
        values["speeds"] = np.zeros(4)
    elif inputs == "speed":
        u = speeds
    else:
        x0[list(model.mode_state_indices)] = model.mode.steady_states(model.params, hover)
        u = np.array([9.0, 4.0, 6.0, 11.0])  # unequal voltages: the rotors spin up and down
    steps, dt = 2000, 1e-3
    runs = {}
    for k, h in enumerate((dt, dt / 2)):
        step = quat.step_p.mapaccum("acc", steps * 2**k)
        runs[h] = np.asarray(step(x0, np.tile(u[:, None], steps * 2**k), h, p))[:, -1]
    e0, l0, body0 = _conserved(model, values, x0)
    e1, l1, body1 = _conserved(model, values, runs[dt])
    err = 16 / 15 * float(np.linalg.norm(runs[dt] - runs[dt / 2]))
    slope = np.linalg.norm(np.diag([values["Ix"], values["Iy"], values["Iz"]]), 2) + 4 * np.linalg.norm(body1)
    rounding = ROUNDING_ULPS * EPS * steps
    assert np.linalg.norm(l1 - l0) <= 2 * slope * err + rounding * np.linalg.norm(l0)
    if inputs != "voltage":
        assert abs(e1 - e0) <= 2 * np.linalg.norm(body1) * err + rounding * e0
    else:
        assert np.linalg.norm(body1 - body0) > 1e3 * np.linalg.norm(l1 - l0), "the rotors exchanged no momentum"


def test_euler_output_is_the_zyx_angles_of_q(paper_params):
    """``euler`` of a quaternion state returns the ZYX angles that scipy reads from the same q."""
    _, quat = pair(paper_params, "speed", "plus", False)
    model = quat.model
    rng = np.random.default_rng(3)
    eta = np.column_stack([rng.uniform(-3, 3, 200), rng.uniform(-1.5, 1.5, 200), rng.uniform(-3, 3, 200)])
    q = np.roll(Rotation.from_euler("ZYX", eta[:, ::-1]).as_quat(), 1, axis=1)
    x = np.zeros((model.nx, 200))
    x[list(model.state_indices(SignalKind.ATTITUDE_QUATERNION))] = q.T
    out = np.asarray(euler_function(model).map(200)(x)).T
    np.testing.assert_allclose(out, eta, atol=1e-12, rtol=0)


# --- trim and the tangent-space linearisation ----------------------------------------------------
def _exp(delta: np.ndarray) -> np.ndarray:
    """Exp(delta) = (cos(a/2), sin(a/2) delta/a), a = |delta| (docs/conventions.md), in numpy."""
    a = np.linalg.norm(delta)
    return np.array([1.0, *(delta / 2)]) if a == 0 else np.array([np.cos(a / 2), *(np.sin(a / 2) * delta / a)])


def _qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product via scipy (R(a b) = R(a) R(b)), scalar first, sign fixed by a direct formula."""
    w = a[0] * b[0] - a[1:] @ b[1:]
    v = a[0] * b[1:] + b[0] * a[1:] + np.cross(a[1:], b[1:])
    return np.array([w, *v])


def _jr_inverse(delta: np.ndarray) -> np.ndarray:
    """J_r(delta)^-1 of SO(3): I + [d]x / 2 + (1/a^2 - (1 + cos a) / (2 a sin a)) [d]x^2."""
    a = np.linalg.norm(delta)
    k = np.array([[0, -delta[2], delta[1]], [delta[2], 0, -delta[0]], [-delta[1], delta[0], 0]])
    c = 1 / 12 if a < 1e-4 else 1 / a**2 - (1 + np.cos(a)) / (2 * a * np.sin(a))
    return np.eye(3) + k / 2 + c * k @ k


def _error_rate(fns, x_bar, u_bar, e, du):
    """e_dot at x = x_bar (+) e through the exact Exp, and delta_dot = J_r(delta)^-1 omega."""
    from quadgen.codegen.linearize import error_states

    model = fns.model
    entries = error_states(model)
    iq = list(model.state_indices(SignalKind.ATTITUDE_QUATERNION))
    idelta = [k for k, (_, _, i) in enumerate(entries) if i is None]
    x = np.array(x_bar, float)
    for k, (_, _, i) in enumerate(entries):
        if i is not None:
            x[i] += e[k]
    x[iq] = _qmul(x_bar[iq], _exp(e[idelta]))
    xdot = np.array(fns.dynamics(x, u_bar + du)).ravel()
    omega = x[list(model.state_indices(SignalKind.BODY_RATE))]
    rate = np.array([xdot[i] if i is not None else 0.0 for _, _, i in entries])
    rate[idelta] = _jr_inverse(e[idelta]) @ omega
    return rate


def _central_difference(fun, n: int, h: float) -> np.ndarray:
    return np.column_stack([(fun(h * np.eye(n)[j]) - fun(-h * np.eye(n)[j])) / (2 * h) for j in range(n)])


@pytest.mark.parametrize("inputs", ["speed", "voltage", "wrench"])
@pytest.mark.parametrize("where", ["hover", "tumbling"])
def test_tangent_space_jacobians_equal_finite_differences_through_exp(paper_params, inputs, where):
    """A, B of ``linearize`` (first-order forms, exact derivatives) against central differences
    of e_dot through the exact Exp and J_r^-1.  Central differences err by h^2/6 |e_dot'''|
    (estimated by Richardson from h and h/2: (D_h - D_{h/2}) 4/3) plus rounding: each row of
    e_dot is a sum of terms of size up to s_i = sum_j |A_ij| (|x_j| + 1) + |B_ij| (|u_j| + 1) (the motor
    rows cancel terms of ~1e5 at hover; the +1 covers the perturbation), rounded to a few ulps,
    divided by h; twice the sum is
    allowed."""
    from quadgen.codegen.linearize import linearize, tangent_jacobian
    from quadgen.codegen.trim import solve_hover

    _, quat = pair(paper_params, inputs, "plus", False)
    model = quat.model
    trim = solve_hover(quat, yaw=0.7)
    x_bar, u_bar = trim.x.copy(), trim.u.copy()
    if where == "tumbling":  # away from equilibrium: tilted, rotating, moving
        q = np.array([0.8, 0.3, -0.2, 0.4])
        x_bar[list(model.state_indices(SignalKind.ATTITUDE_QUATERNION))] = q / np.linalg.norm(q)
        x_bar[list(model.state_indices(SignalKind.BODY_RATE))] = [1.5, -0.7, 2.0]
        x_bar[list(model.state_indices(SignalKind.VELOCITY))] = [1.0, -2.0, 0.5]
        A, B = tangent_jacobian(quat, x_bar, u_bar)
    else:
        lin = linearize(quat, trim)
        A, B = lin.A, lin.B
        assert lin.A.shape == (model.nx - 1, model.nx - 1) and lin.B.shape == (model.nx - 1, model.nu)
    ne = model.nx - 1
    from quadgen.codegen.linearize import error_states

    x_err = np.array([abs(x_bar[i]) if i is not None else 0.0 for _, _, i in error_states(model)])
    scale_e = (np.abs(A) @ (x_err + 1) + np.abs(B) @ (np.abs(u_bar) + 1))[:, None]
    for M, fun, n, size in (
        (A, lambda d: _error_rate(quat, x_bar, u_bar, d, np.zeros(model.nu)), ne, 1.0),
        (B, lambda d: _error_rate(quat, x_bar, u_bar, np.zeros(ne), d), model.nu, max(1.0, float(np.abs(u_bar).max()))),
    ):
        h = size * 1e-4
        d1, d2 = _central_difference(fun, n, h), _central_difference(fun, n, h / 2)
        tol = 2 * (4 / 3 * np.abs(d1 - d2) + EPS * scale_e * 64 / (h / 2))
        bad = np.argwhere(np.abs(M - d2) > tol)
        assert bad.size == 0, (
            f"{bad[:3]}: |M - FD| {np.abs(M - d2)[tuple(bad[0])]:.3e} > {tol[tuple(bad[0])]:.3e}, M {M[tuple(bad[0])]:.6e}, d1-d2 {(d1 - d2)[tuple(bad[0])]:.3e}"
        )


def test_hover_trim_is_the_yaw_quaternion_and_matches_the_exact_form(paper_params):
    """Hover at yaw psi: q = (cos(psi/2), 0, 0, sin(psi/2)), omega = 0, the exact form's inputs;
    at level attitude delta = (phi, theta, psi - psi*) and omega = eta_dot to first order, so the
    error model is the exact form's A, B with its states reordered."""
    from quadgen.codegen.linearize import linearize
    from quadgen.codegen.trim import solve_hover

    exact, quat = pair(paper_params, "voltage", "x", False)
    yaw = -2.1
    tq, te = solve_hover(quat, yaw=yaw), solve_hover(exact, yaw=yaw)
    iq = list(quat.model.state_indices(SignalKind.ATTITUDE_QUATERNION))
    np.testing.assert_allclose(tq.x[iq], [math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)], atol=4 * EPS, rtol=0)
    np.testing.assert_allclose(tq.u, te.u, rtol=8 * EPS, atol=0)
    lq, le = linearize(quat, tq), linearize(exact, te)
    order = [
        exact.model.state_index(n)
        for n in ("x", "x_dot", "y", "y_dot", "z", "z_dot", "phi", "theta", "psi", "phi_dot", "theta_dot", "psi_dot")
    ]
    order += list(exact.model.mode_state_indices)
    assert lq.state_names[6:9] == ("delta_x", "delta_y", "delta_z") and lq.x_names == quat.model.state_names
    scale = np.abs(le.A).max()
    np.testing.assert_allclose(lq.A, le.A[np.ix_(order, order)], rtol=0, atol=64 * EPS * scale)
    np.testing.assert_allclose(lq.B, le.B[order], rtol=0, atol=64 * EPS * np.abs(le.B).max())
    assert lq.controllability_rank == le.controllability_rank and lq.max_stable_dt == pytest.approx(le.max_stable_dt)


# --- generated C ---------------------------------------------------------------------------------
# The first is the fast lane's: a configuration of its covering set (tests/helpers.py), which the
# fast lane builds anyway.
QUATERNION_C_CONFIGS = [
    dict(rotation="quaternion", inputs="wrench", frame="plus", inductance=False, real="double"),
    dict(rotation="quaternion", inputs="speed", frame="plus", inductance=False, real="double"),
    dict(rotation="quaternion", inputs="voltage", frame="x", inductance=True, real="double"),
    dict(rotation="quaternion", inputs="wrench", frame="x", inductance=False, real="float"),
    dict(rotation="quaternion", inputs="speed_command", frame="plus", inductance=False, real="float"),
]
# The motors' lag in the quaternion form, in the covering set too (its voltage form with the
# inductance is the aero configuration's, tests/test_c_code.py).
QUATERNION_COMMANDS = dict(rotation="quaternion", inputs="motor_command", frame="x", inductance=False, real="double")


def _unit_points(model, trim, n, rng):
    """States around the trim with a random unit q and body rates to 1 rad/s; inputs +-10 %."""
    xs = np.tile(trim.x, (n, 1)) + rng.uniform(-0.5, 0.5, (n, model.nx))
    iq = list(model.state_indices(SignalKind.ATTITUDE_QUATERNION))
    q = rng.normal(size=(n, 4))
    xs[:, iq] = q / np.linalg.norm(q, axis=1, keepdims=True)
    for i in model.mode_state_indices:
        xs[:, i] = trim.x[i] * rng.uniform(0.9, 1.1, n)
    us = np.tile(trim.u, (n, 1)) * rng.uniform(0.9, 1.1, (n, model.nu))
    us = model.mode.realisable_inputs(model, us, trim.rotors[0].speed, rng)
    return xs, us


@pytest.mark.parametrize(
    "config", first_fast(QUATERNION_C_CONFIGS, lambda c: f"{c['inputs']}-{c['frame']}-{c['real']}")
)
def test_c_equals_casadi(built, config):
    """Double: P_dynamics, P_step (with its renormalisation) and P_euler bit-identical to the
    parametric CasADi graphs at the file's p (the C is emitted from them).  Float: within the
    float bound of tests/helpers.py (FLOAT_RTOL), 64 eps_f of each row's scale."""
    result, c = built(**config)
    fns, model = result.functions, result.functions.model
    xs, us = _unit_points(model, result.trim, 200, np.random.default_rng(8))
    p = fns.default_parameters
    double = config["real"] == "double"
    dt = 0.5 * min(result.linear.max_stable_dt, 0.01)
    want_f = np.array(fns.dynamics_p.map(200)(xs.T, us.T, p)).T
    want_s = np.array(fns.step_p.map(200)(xs.T, us.T, dt, p)).T
    got_f = np.array([c.dynamics(x, u) for x, u in zip(xs, us)], dtype=float)
    got_s = np.array([c.step(x, u, dt) for x, u in zip(xs, us)], dtype=float)
    import ctypes

    ctype = ctypes.c_double if double else ctypes.c_float
    fn = c._lib.quadrotor_euler
    fn.restype = ctypes.c_int
    got_e = []
    for x in xs:
        eta = (ctype * 3)()
        assert fn((ctype * model.nx)(*x), eta) == 0
        got_e.append(list(eta))
    got_e = np.array(got_e, dtype=float)
    want_e = np.array(euler_function(model).map(200)(xs.T)).T
    iq = list(model.state_indices(SignalKind.ATTITUDE_QUATERNION))
    if double:
        np.testing.assert_array_equal(got_f, want_f)
        np.testing.assert_array_equal(got_s, want_s)
        np.testing.assert_array_equal(got_e, want_e)
    else:
        for got, want in ((got_f, want_f), (got_s, want_s), (got_e, want_e)):
            scale = np.abs(want).max(axis=1, keepdims=True) + 1
            assert np.all(np.abs(got - want) <= FLOAT_RTOL * scale)
    # P_step's q is a unit quaternion to the rounding of its scalar type.
    eps = EPS if double else FLOAT_EPS
    assert np.max(np.abs(np.linalg.norm(got_s[:, iq], axis=1) - 1)) <= 4 * eps


def test_c_simulate_keeps_q_unit_over_1e5_steps(built):
    """CModel.simulate (P_simulate) over 10^5 steps of 1 ms, tumbling at |omega| ~ 4 rad/s."""
    result, c = built(**QUATERNION_C_CONFIGS[0])
    model = result.functions.model
    iq = list(model.state_indices(SignalKind.ATTITUDE_QUATERNION))
    x0 = result.trim.x.copy()
    x0[iq] = np.array([0.9, 0.1, -0.3, 0.2]) / np.linalg.norm([0.9, 0.1, -0.3, 0.2])
    x0[list(model.state_indices(SignalKind.BODY_RATE))] = [2.0, -1.5, 3.0]
    xs = c.simulate(x0, np.tile(result.trim.u, (100_000, 1)), 1e-3)
    assert np.max(np.abs(np.linalg.norm(xs[:, iq], axis=1) - 1)) <= 4 * EPS


def test_c_header_carries_the_error_model(built):
    """The trim A, B constants of the header are linearize's error model, NE x NE and NE x NU."""
    import ctypes

    result, c = built(**QUATERNION_COMMANDS)
    header = (result.out_dir / "quadrotor.h").read_text()
    ne = result.functions.model.nx - 1
    assert f"#define QUADROTOR_NE {ne} " in header and "QUADROTOR_ERR_STATE_DELTA_Z" in header
    A = np.array((ctypes.c_double * (ne * ne)).in_dll(c._lib, "quadrotor_trim_A")).reshape(ne, ne)
    np.testing.assert_array_equal(A, result.linear.A)


@pytest.mark.parametrize("compiler", first_fast(["gcc", "clang"]))
def test_c_sanitizers(built, tmp_path, compiler):
    """The sanitizer harness (tests/c/sanitize_harness.c, as tests/test_c_code.py runs it) on the quaternion form's C."""
    import subprocess
    from pathlib import Path

    from quadgen.codegen.c_runtime import WARNING_FLAGS

    result, _ = built(**QUATERNION_COMMANDS)
    harness = Path(__file__).parent / "c" / "sanitize_harness.c"
    exe = tmp_path / "sanitize"
    cmd = [
        compiler,
        *WARNING_FLAGS,
        "-g",
        "-fsanitize=address,undefined",
        "-fno-sanitize-recover=all",
        "-fno-omit-frame-pointer",
        f"-I{result.out_dir}",
        str(harness),
        str(result.out_dir / "quadrotor.c"),
        str(result.out_dir / "quadrotor_batch.c"),
        "-o",
        str(exe),
        "-lm",
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    proc = subprocess.run(
        [str(exe)],
        capture_output=True,
        text=True,
        env={"ASAN_OPTIONS": "detect_leaks=1:abort_on_error=0", "PATH": "/usr/bin:/bin"},
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "all checks passed" in proc.stdout and "runtime error" not in proc.stderr
