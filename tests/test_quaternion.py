"""The quaternion form (MODEL.md "Quaternion attitude"), checked against the exact Euler form,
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

import dataclasses
import math

import casadi as ca
import numpy as np
import pytest
import sympy as sp
from scipy.spatial.transform import Rotation

from quadgen.codegen.functions import build_functions, euler_function
from quadgen.model import build_model
from quadgen.model.frames import euler_rate_matrix
from quadgen.model.signals import SignalKind

EPS = np.finfo(float).eps
ROUNDING_ULPS = 64.0  # per step and state: RK4's four stages of ~ten operations each, with margin
MODES = [("wrench", False), ("speed", False), ("voltage", False), ("voltage", True), ("speed_command", False)]


def quaternion_params(params, **options):
    """``params`` with ``rotation = "quaternion"`` (and other options), built without the option
    check while the form is not yet one of the file's choices."""
    p = params.replace(**options) if options else params
    return dataclasses.replace(p, options=dataclasses.replace(p.options, rotation="quaternion"))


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
    return np.vstack([xe[:6], q, omega, xe[12:12 + nx_mode]])


def random_points(exact_fns, quat_fns, n: int, rng):
    """n states of the exact form away from the singularity, and inputs near hover.

    |phi|, |theta| < 0.6 rad, rates below 0.3 rad/s, rotor speeds within 0.2 % of hover (the
    mode's inputs and rotor states for those speeds).
    """
    model, params = exact_fns.model, exact_fns.model.params
    xe = np.zeros((model.nx, n))
    for k, axis in enumerate("xyz"):
        xe[model.state_index_of(SignalKind.POSITION, axis)] = rng.uniform(-5, 5, n)
        xe[model.state_index_of(SignalKind.VELOCITY, axis)] = rng.uniform(-3, 3, n)
        xe[model.state_index_of(SignalKind.ANGLE, axis)] = rng.uniform(-0.6, 0.6, n) if axis != "z" else \
            rng.uniform(-math.pi, math.pi, n)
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


def rk4_run(fns, x0, us, dt: float, steps: int, track_theta: bool = False):
    """``steps`` calls of ``step`` (mapped over the columns); with ``track_theta`` also the
    largest |theta| met on the way (exact form)."""
    step = fns.step.map(x0.shape[1])
    x, worst = ca.DM(x0), 0.0
    ith = fns.model.state_index_of(SignalKind.ANGLE, "y") if track_theta else None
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


@pytest.mark.parametrize(("dt", "steps"), [(1e-3, 1), (1e-3, 1000)], ids=["one-step", "one-second"])
def test_quaternion_form_equals_exact_form_at_1000_random_states(paper_params, dt, steps):
    ratio, err, worst_theta = compare_forms(paper_params, "speed", "plus", False, 1000, dt, steps, seed=11)
    assert worst_theta < 1.3, f"the exact runs came within {math.pi / 2 - worst_theta:.2f} rad of theta = pi/2"
    assert ratio <= 1.0, f"largest |difference| {err:.3e}, {ratio:.2f} times the derived tolerance"


@pytest.mark.parametrize("frame", ["plus", "x"])
@pytest.mark.parametrize(("inputs", "inductance"), MODES, ids=[m + ("-L" if L else "") for m, L in MODES])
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
    k1 = f(xs_, us_); k2 = f(xs_ + dts_ / 2 * k1, us_); k3 = f(xs_ + dts_ / 2 * k2, us_); k4 = f(xs_ + dts_ * k3, us_)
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
    speeds = x[list(model.state_indices(SignalKind.ROTOR_SPEED))] if model.state_indices(SignalKind.ROTOR_SPEED) \
        else p_values["speeds"]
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
