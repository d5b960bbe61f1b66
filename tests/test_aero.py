"""Aerodynamic effects (docs/conventions.md "Aerodynamic effects", model/aero.py) in the exact form.

The references are independent of the SymPy derivation: a NumPy transcription of docs/conventions.md's
forms (forces and moments summed per rotor, Euler's equations, the ZYX kinematics), hand
values of each term at chosen airspeeds, and closed-form solutions of the flight they cause.
"""

import math

import numpy as np
import pytest

from helpers import first_fast
from quadgen.codegen.functions import build_functions
from quadgen.model import build_model
from quadgen.model.errors import ParameterError
from quadgen.model.parameters import AERO_COEFFICIENTS, load_parameters
from quadgen.model.rotors import SPIN_DIRECTIONS
from quadgen.sims.simulate import Segment, simulate

EXACT = dict(rotation="exact")
ALL_ON = dict(c_Dx=0.11, c_Dy=0.13, c_Dz=0.17, k_d=1.1e-4, k_z=1.3e-4, k_flap=2.3e-6, k_h=2.9e-3)
RNG_SEED = 11


@pytest.fixture(scope="module")
def base():
    return load_parameters().replace(**EXACT)


_CACHE = {}


def fns_of(params):
    key = params.source
    if key not in _CACHE:
        _CACHE[key] = build_functions(build_model(params))
    return _CACHE[key]


def f(fns, x, u, p=None):
    if p is None:
        return np.array(fns.dynamics(x, u)).ravel()
    return np.array(fns.dynamics_p(x, u, p)).ravel()


def state(v=(0.0, 0.0, 0.0), angles=(0.0, 0.0, 0.0), rates=(0.0, 0.0, 0.0)):
    """The 12-entry rigid-body state of eq. (1) from inertial velocity, angles and Euler rates."""
    x = np.zeros(12)
    x[[1, 3, 5]] = v
    x[[6, 8, 10]] = angles
    x[[7, 9, 11]] = rates
    return x


def _rot(phi, theta, psi):
    cf, sf, ct, st, cp, sp_ = (
        math.cos(phi),
        math.sin(phi),
        math.cos(theta),
        math.sin(theta),
        math.cos(psi),
        math.sin(psi),
    )
    rx = np.array([[1, 0, 0], [0, cf, -sf], [0, sf, cf]])
    ry = np.array([[ct, 0, st], [0, 1, 0], [-st, 0, ct]])
    rz = np.array([[cp, -sp_, 0], [sp_, cp, 0], [0, 0, 1]])
    return rz @ ry @ rx


def _w(phi, theta):
    return np.array(
        [
            [1, 0, -math.sin(theta)],
            [0, math.cos(phi), math.sin(phi) * math.cos(theta)],
            [0, -math.sin(phi), math.cos(phi) * math.cos(theta)],
        ]
    )


def numpy_exact_xdot(params, x, speeds):
    """docs/conventions.md transcribed in NumPy: speed inputs, '+' frame, exact form, all aero terms."""
    v = params.values
    m, g, l, b, d, jr = v["m"], v["g"], v["l"], params.b, params.d, params.J_rot
    inertia = np.array([v["Ix"], v["Iy"], v["Iz"]])
    phi, theta, psi = x[6], x[8], x[10]
    eta_dot = x[[7, 9, 11]]
    r = _rot(phi, theta, psi)
    omega = _w(phi, theta) @ eta_dot
    v_a = r.T @ (x[[1, 3, 5]] - np.array([v["w_x"], v["w_y"], v["w_z"]]))
    ez = np.array([0.0, 0.0, 1.0])
    positions = [np.array([l, 0, 0]), np.array([0, -l, 0]), np.array([-l, 0, 0]), np.array([0, l, 0])]
    kmat = np.diag([v["k_d"], v["k_d"], v["k_z"]])
    force = -np.linalg.norm(v_a) * np.diag([v["c_Dx"], v["c_Dy"], v["c_Dz"]]) @ v_a
    torque = np.zeros(3)
    for r_i, s_i, w_i in zip(positions, SPIN_DIRECTIONS, speeds):
        v_i = v_a + np.cross(omega, r_i)
        t_i = b * w_i**2 + v["k_h"] * (v_i[0] ** 2 + v_i[1] ** 2)
        hub = t_i * ez - w_i * kmat @ v_i
        force += hub
        torque += np.cross(r_i, hub) - s_i * d * w_i**2 * ez + v["k_flap"] * w_i * np.cross(v_i, ez)
    omega_r = sum(s * w for s, w in zip(SPIN_DIRECTIONS, speeds))
    torque += -np.cross(omega, jr * omega_r * ez)
    acc = r @ force / m - g * ez
    omega_dot = (torque - np.cross(omega, inertia * omega)) / inertia
    # W_dot eta_dot by the derivative of W along (phi_dot, theta_dot), by hand:
    dw_dphi = np.array(
        [
            [0, 0, 0],
            [0, -math.sin(phi), math.cos(phi) * math.cos(theta)],
            [0, -math.cos(phi), -math.sin(phi) * math.cos(theta)],
        ]
    )
    dw_dtheta = np.array(
        [[0, 0, -math.cos(theta)], [0, 0, -math.sin(phi) * math.sin(theta)], [0, 0, -math.cos(phi) * math.sin(theta)]]
    )
    w_dot = dw_dphi * eta_dot[0] + dw_dtheta * eta_dot[1]
    eta_ddot = np.linalg.solve(_w(phi, theta), omega_dot - w_dot @ eta_dot)
    out = np.zeros(12)
    out[[0, 2, 4]] = x[[1, 3, 5]]
    out[[1, 3, 5]] = acc
    out[[6, 8, 10]] = eta_dot
    out[[7, 9, 11]] = eta_ddot
    return out


# --- the file ---------------------------------------------------------------------------------
def test_paper_form_rejects_aero_with_one_line_reason():
    params = load_parameters()
    for key in (*AERO_COEFFICIENTS, "w_x"):
        with pytest.raises(
            ParameterError,
            match=rf'aero\.{key} = 0\.5: needs rotation = "exact" or "quaternion": the paper form has no body rates',
        ):
            params.replace(**{key: 0.5})


def test_negative_coefficient_rejected_and_negative_wind_accepted(base):
    with pytest.raises(ParameterError, match=r"aero\.k_h = -0\.1: must be >= 0"):
        base.replace(k_h=-0.1)
    assert base.replace(w_y=-4.0)["w_y"] == -4.0
    assert base.replace(c_Dx="0.2 kg/m")["c_Dx"] == pytest.approx(0.2, rel=1e-15)


def test_zero_coefficients_leave_the_equations_unchanged(base):
    """Every coefficient 0 (the default): no aero term and no aero parameter, wind or not."""
    plain = build_model(base)
    windy = build_model(base.replace(w_x=5.0, w_z=-1.0))
    assert not base.aero and not windy.params.aero
    assert windy.h == plain.h and windy.stage_exprs == plain.stage_exprs
    names = {q.name for q in plain.parameters}
    assert not names & {*AERO_COEFFICIENTS, "w_x", "w_y", "w_z"}


def test_aero_model_has_every_coefficient_and_the_wind_as_parameters(base):
    model = build_model(base.replace(k_d=1e-4))
    names = {q.name for q in model.parameters}
    assert {*AERO_COEFFICIENTS, "w_x", "w_y", "w_z"} <= names


# --- each term by hand ------------------------------------------------------------------------
HOVER_W = 284.9  # [rad/s], about the hover speed; the hand values below hold at any speed


@pytest.mark.parametrize("airspeed", first_fast([0.5, 3.0, 12.0]))
def test_each_term_against_a_hand_derivation(base, airspeed):
    """Level attitude, no rates, equal rotor speeds W: each term alone, by hand.

    - parasitic drag, v = (V, 0, 0): x_ddot = -c_Dx V^2 / m; v = (0, 0, V): z_ddot gains -c_Dz V^2/m;
    - rotor drag, v = (V, 0, 0): x_ddot = -4 W k_d V / m; v = (0, 0, V): z_ddot gains -4 W k_z V / m;
    - translational lift, v = (V, 0, 0): z_ddot gains 4 k_h V^2 / m;
    - flapping, v = (V, 0, 0): v_i x z_B = (0, -V, 0), M_i = (0, -k_flap W V, 0) at each hub,
      theta_ddot = -4 k_flap W V / Iy (W = I at level attitude without rates): nose up.
    """
    v, V, W = base.values, airspeed, HOVER_W
    m = v["m"]
    u = [W] * 4
    plain = fns_of(base)
    cases = [
        (dict(c_Dx=0.3), (V, 0, 0), 1, -0.3 * V**2 / m),
        (dict(c_Dz=0.4), (0, 0, V), 5, -0.4 * V**2 / m),
        (dict(k_d=2e-4), (V, 0, 0), 1, -4 * W * 2e-4 * V / m),
        (dict(k_z=3e-4), (0, 0, V), 5, -4 * W * 3e-4 * V / m),
        (dict(k_h=5e-3), (V, 0, 0), 5, 4 * 5e-3 * V**2 / m),
        (dict(k_flap=4e-6), (V, 0, 0), 9, -4 * 4e-6 * W * V / v["Iy"]),
    ]
    for coeff, vel, index, expected in cases:
        x = state(v=vel)
        gain = f(fns_of(base.replace(**coeff)), x, u) - f(plain, x, u)
        want = np.zeros(12)
        want[index] = expected
        # The hand values are sums of a few products: rounding of order 1e-15 of the largest.
        np.testing.assert_allclose(gain, want, rtol=0, atol=1e-12 * max(1.0, abs(expected)), err_msg=str(coeff))


@pytest.mark.parametrize("rotation", ["exact", "quaternion"])
def test_every_aerodynamic_term_has_its_physical_sign(base, rotation):
    """Signs from physics, not from a peer (RotorPy 3.0 has flapping the other way round).

    Level, no rates, every rotor at the hover speed, one term at a time against the model
    without it, in body axes (x forward, y left, z up; a positive pitch rate tips the nose down):
    - parasitic drag and the H force oppose the airspeed, along x and along y;
    - flapping pitches the nose up in forward flight (the disc tilts back, away from the
      relative wind) and rolls away from a sideslip: flying left (+y), the vehicle rolls right;
    - translational lift raises the thrust, whichever way the air crosses the disc;
    - the induced-inflow drag opposes the axial airspeed, climbing and descending.
    """
    params = base.replace(rotation=rotation)
    model_of = {k: fns_of(params.replace(**{k: ALL_ON[k]})) for k in ALL_ON}
    plain = fns_of(params)
    names = [s.name for s in plain.model.states]
    accel = {"x": "x_dot", "y": "y_dot", "z": "z_dot"}

    def gain(term, velocity, name):
        """What ``term`` adds to d(name)/dt at level hover with the inertial velocity given [m/s]."""
        fns = model_of[term]
        x = np.zeros(plain.model.nx)
        if rotation == "quaternion":
            x[names.index("qw")] = 1.0
        for axis, value in zip("xyz", velocity):
            x[names.index(accel[axis])] = value
        u = [HOVER_W] * 4
        i = names.index(name)
        return float(np.asarray(fns.dynamics(x, u)).ravel()[i] - np.asarray(plain.dynamics(x, u)).ravel()[i])

    rate = {"x": "omega_x", "y": "omega_y"} if rotation == "quaternion" else {"x": "phi_dot", "y": "theta_dot"}
    for V in (4.0, -4.0):
        for term in ("c_Dx", "k_d"):  # against the airspeed along x
            assert np.sign(gain(term, (V, 0, 0), "x_dot")) == -np.sign(V), (term, V)
        for term in ("c_Dy", "k_d"):  # and along y
            assert np.sign(gain(term, (0, V, 0), "y_dot")) == -np.sign(V), (term, V)
        for term in ("c_Dz", "k_z"):  # against the axial airspeed, climbing (V > 0) and descending
            assert np.sign(gain(term, (0, 0, V), "z_dot")) == -np.sign(V), (term, V)
        for axis in ((V, 0, 0), (0, V, 0)):  # more thrust in any in-plane airflow
            assert gain("k_h", axis, "z_dot") > 0, axis
    # Flapping: forward flight pitches the nose up (d(pitch rate)/dt < 0), a sideslip to the left
    # rolls to the right (d(roll rate)/dt > 0), and it does not roll in forward flight.
    assert gain("k_flap", (5.0, 0, 0), rate["y"]) < 0
    assert gain("k_flap", (-5.0, 0, 0), rate["y"]) > 0
    assert gain("k_flap", (0, 5.0, 0), rate["x"]) > 0
    assert gain("k_flap", (0, -5.0, 0), rate["x"]) < 0
    assert gain("k_flap", (5.0, 0, 0), rate["x"]) == 0


def test_full_model_against_numpy_transcription(base):
    """All terms, wind, tilted attitude, Euler rates, unequal speeds: seeded random points."""
    params = base.replace(**ALL_ON, w_x=2.0, w_y=-1.5, w_z=0.5)
    fns = fns_of(params)
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(20):
        x = state(v=rng.uniform(-12, 12, 3), angles=rng.uniform(-0.6, 0.6, 3), rates=rng.uniform(-2, 2, 3))
        speeds = rng.uniform(150, 450, 4)
        want = numpy_exact_xdot(params, x, speeds)
        # Two evaluations of the same sums in a different order: relative rounding ~1e-15.
        np.testing.assert_allclose(f(fns, x, speeds), want, rtol=1e-11, atol=1e-11)


def test_every_term_vanishes_at_zero_airspeed_without_rates(base):
    """v = w, omega = 0: the aero model equals the plain one at any attitude and speeds."""
    wind = dict(w_x=3.0, w_y=-2.0, w_z=1.0)
    aero, plain = fns_of(base.replace(**ALL_ON, **wind)), fns_of(base)
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(5):
        x = state(v=(3.0, -2.0, 1.0), angles=rng.uniform(-0.5, 0.5, 3))
        u = rng.uniform(200, 400, 4)
        np.testing.assert_allclose(f(aero, x, u), f(plain, x, u), rtol=1e-14, atol=1e-14)


# --- the Jacobian at and away from zero airspeed ----------------------------------------------
def _velocity_columns(fns, x, u):
    a, _ = fns.jacobian(x, u)
    return np.array(a)[:, [1, 3, 5]]


def test_jacobian_is_finite_and_exact_at_zero_airspeed(base):
    """D = -|v_a| C_D v_a has the derivative 0 at v_a = 0; its AD Jacobian is 0, not NaN."""
    drag_only = fns_of(base.replace(c_Dx=0.3, c_Dy=0.2, c_Dz=0.4))
    x = state(angles=(0.1, -0.2, 0.3))
    u = [HOVER_W] * 4
    a, b = (np.array(m) for m in drag_only.jacobian(x, u))
    assert np.isfinite(a).all() and np.isfinite(b).all()
    assert np.array_equal(_velocity_columns(drag_only, x, u)[[1, 3, 5]], np.zeros((3, 3)))
    every = fns_of(base.replace(**ALL_ON))
    a_all, _ = every.jacobian(x, u)
    assert np.isfinite(np.array(a_all)).all()
    # and the parametric Jacobians at zero airspeed
    p = np.array([q.value for q in every.model.parameters])
    assert np.isfinite(np.array(every.jacobian_params(x, u, p))).all()


@pytest.mark.parametrize("rotation", ["exact", "quaternion"])
def test_tiny_airspeeds_give_finite_dynamics_and_jacobians(base, rotation):
    """Every airspeed from 1 m/s down to 1e-300 m/s (and 0) gives finite dynamics and a finite
    Jacobian with every term on, as an integrator meets near hover (CVODES's states carry
    velocities of 1e-20 m/s there); from 1e-10 m/s up the drag is -c_D |v| v exactly: |v| is
    sqrt(v . v) (model/aero.py).  The drag's share of x_ddot is checked against c_Dx v^2 / m."""
    params = base.replace(**ALL_ON, rotation=rotation)
    fns = fns_of(params)
    drag_only = fns_of(base.replace(rotation=rotation, c_Dx=0.3))
    level = fns.model.with_attitude(np.zeros(fns.model.nx), 0.0, 0.0, 0.0)
    u = [HOVER_W] * 4
    for k in range(0, 301, 5):
        x = level.copy()
        x[fns.model.state_index("x_dot")] = 10.0**-k
        xdot = np.array(fns.dynamics(x, u)).ravel()
        a, b = (np.array(m) for m in fns.jacobian(x, u))
        assert np.isfinite(xdot).all() and np.isfinite(a).all() and np.isfinite(b).all(), k
        if 10.0**-k >= 1e-10:
            accel = float(drag_only.dynamics(x, u)[drag_only.model.state_index("x_dot")])
            assert accel == pytest.approx(-0.3 * 10.0 ** (-2 * k) / base["m"], rel=4 * np.finfo(float).eps), k


@pytest.mark.parametrize("vel", [(4.0, -3.0, 1.0), (1e-3, 0.0, 0.0), (0.0, 8.0, -6.0)])
def test_jacobian_matches_central_differences_away_from_zero(base, vel):
    """Central differences with step h: truncation h^2 |f'''| / 6 and rounding eps |f| / h.

    |f'''| of the drag is at most about 6 c_D / (m |v|) and the rest is polynomial of degree
    <= 2 in v, so with h = 1e-6 |v| both are below 1e-9 |f| for these states; 1e-7 relative to
    the largest entry leaves a margin of 100.
    """
    fns = fns_of(base.replace(**ALL_ON, w_x=1.0))
    x = state(v=np.array(vel) + np.array([1.0, 0, 0]), angles=(0.2, -0.1, 0.4), rates=(0.3, -0.2, 0.1))
    u = np.array([300.0, 280.0, 310.0, 290.0])
    a = np.array(fns.jacobian(x, u)[0])
    h = 1e-6 * max(1.0, np.linalg.norm(x[[1, 3, 5]]))
    fd = np.zeros_like(a)
    for j in range(12):
        e = np.zeros(12)
        e[j] = h
        fd[:, j] = (f(fns, x + e, u) - f(fns, x - e, u)) / (2 * h)
    np.testing.assert_allclose(a, fd, rtol=0, atol=1e-7 * max(1.0, np.abs(a).max()))


# --- flight ----------------------------------------------------------------------------------
def test_quadratic_drag_slows_a_released_vehicle_along_the_closed_form(base):
    """Level, thrust = weight, c_Dx only, v0 along x: m v' = -c v^2, v(t) = v0 / (1 + c v0 t / m).

    CVODES at rtol = atol = 1e-12 over 5 s: the error is of order 1e-10 m/s (global error of
    the tolerances times the time scale); 1e-8 m/s leaves a margin.
    """
    c, v0, t_end = 0.25, 15.0, 5.0
    params = base.replace(c_Dx=c)
    fns = fns_of(params)
    m = params["m"]
    w_h = math.sqrt(m * params["g"] / (4 * params.b))
    run = simulate(fns, state(v=(v0, 0, 0)), [Segment(0.0, (w_h,) * 4)], t_end, dt=0.05)
    want = v0 / (1 + c * v0 * run.t / m)
    np.testing.assert_allclose(run.state("x_dot"), want, rtol=0, atol=1e-8)
    np.testing.assert_allclose(run.state("x"), m / c * np.log1p(c * v0 * run.t / m), rtol=0, atol=1e-8)
    for name in ("z_dot", "phi", "theta", "psi", "y_dot"):
        assert np.abs(run.state(name)).max() < 1e-9, name


def test_vehicle_drifts_to_the_wind_speed(base):
    """Rotor drag k_d only, level, hover speeds held, wind w along x and y, at rest at t = 0.

    Equal speeds and in-plane H forces: the hub moments cancel pairwise and the attitude stays
    level, so m v' = -4 W k_d (v - w): v(t) = w (1 - exp(-t / T)), T = m / (4 W k_d).
    """
    k_d, wind = 3e-4, (4.0, -2.0)
    params = base.replace(k_d=k_d, w_x=wind[0], w_y=wind[1])
    fns = fns_of(params)
    m = params["m"]
    w_h = math.sqrt(m * params["g"] / (4 * params.b))
    tc = m / (4 * w_h * k_d)
    t_end = 8 * tc
    run = simulate(fns, state(), [Segment(0.0, (w_h,) * 4)], t_end, dt=t_end / 200)
    for name, w in zip(("x_dot", "y_dot"), wind):
        np.testing.assert_allclose(run.state(name), w * (1 - np.exp(-run.t / tc)), rtol=0, atol=1e-8)
    assert abs(run.state("x_dot")[-1] - wind[0]) < 1e-3 * abs(wind[0])  # exp(-8) = 3.4e-4
    for name in ("z_dot", "phi", "theta", "psi"):
        assert np.abs(run.state(name)).max() < 1e-9, name


def test_wind_is_a_runtime_parameter_of_an_aero_model(base):
    """dynamics_p with another wind equals the model rebuilt with that wind."""
    params = base.replace(**ALL_ON)
    fns = fns_of(params)
    other = fns_of(params.replace(w_x=5.0, w_y=-3.0, w_z=1.0))
    p = np.array([q.value for q in fns.model.parameters])
    names = [q.name for q in fns.model.parameters]
    p[names.index("w_x")], p[names.index("w_y")], p[names.index("w_z")] = 5.0, -3.0, 1.0
    x = state(v=(2.0, 1.0, 0.0), angles=(0.1, 0.2, 0.3))
    u = [290.0, 280.0, 300.0, 310.0]
    np.testing.assert_allclose(f(fns, x, u, p), f(other, x, u), rtol=1e-14, atol=1e-14)
    assert not np.allclose(f(fns, x, u), f(other, x, u))


@pytest.mark.parametrize("inputs", ["wrench", "voltage", "speed_command"])
def test_other_input_modes_have_the_same_aero_forces(base, inputs):
    """The aero terms in modes where the speeds are inputs of the stage or states.

    At the same rotor speeds, the translational accelerations equal the speed-input model's.
    """
    params = base.replace(**ALL_ON, w_x=1.0)
    ref = fns_of(params)
    other = fns_of(params.replace(inputs=inputs))
    x = state(v=(5.0, -2.0, 1.0), angles=(0.1, -0.2, 0.3), rates=(0.2, 0.1, -0.3))
    speeds = np.array([290.0, 285.0, 295.0, 300.0])
    mode = other.model.mode
    if inputs == "wrench":
        u = np.array(other.model.mixer.subs(other.model.parameter_values).evalf(), float) @ speeds**2
        xo = x
    else:
        u = np.array(mode.inputs_for_speeds(params.replace(inputs=inputs), speeds))
        xo = np.concatenate([x, speeds, np.zeros(other.model.nx - 16)])
    np.testing.assert_allclose(f(other, xo, u)[[1, 3, 5]], f(ref, x, speeds)[[1, 3, 5]], rtol=1e-10, atol=1e-10)


def quaternion_state(v=(0.0, 0.0, 0.0), angles=(0.0, 0.0, 0.0), omega=(0.0, 0.0, 0.0)):
    """The 13-entry state of the quaternion form: velocity, q of the ZYX angles
    (q = q_z(psi) q_y(theta) q_x(phi), scalar first) and body rates."""
    (cf, sf), (ct, st), (cp, sp_) = ((math.cos(a / 2), math.sin(a / 2)) for a in angles)
    q = (
        cp * ct * cf + sp_ * st * sf,
        cp * ct * sf - sp_ * st * cf,
        cp * st * cf + sp_ * ct * sf,
        sp_ * ct * cf - cp * st * sf,
    )
    x = np.zeros(13)
    x[[1, 3, 5]] = v
    x[6:10] = q
    x[10:13] = omega
    return x


def test_generated_c_takes_the_wind_at_run_time():
    """The aero preset's C (quaternion form): P_step_p with a gust in P_params equals CasADi's
    step_p (bit for bit in double, as tests/test_c_params.py finds for the other parameters)
    and differs from the step in still air."""
    from quadgen.codegen.compiled import compile_model

    params = load_parameters("aero")
    assert params.options.rotation == "quaternion"
    fns = fns_of(params)
    c_model = compile_model(params)
    names = [q.name for q in fns.model.parameters]
    p = np.array([q.value for q in fns.model.parameters])
    gust = p.copy()
    gust[names.index("w_x")], gust[names.index("w_z")] = 6.0, -1.5
    x = quaternion_state(v=(3.0, 0.5, 0.0), angles=(0.05, 0.1, 0.2), omega=(0.1, -0.1, 0.05))
    u = np.array([290.0, 285.0, 280.0, 286.0])
    dt = 0.002
    from quadgen.codegen.functions import check_parameter_vector

    np.testing.assert_array_equal(check_parameter_vector(fns.model, gust), gust)  # a negative wind is valid
    assert c_model.params_check(gust) == 0
    c_gust = c_model.step_p(x, u, dt, gust)
    np.testing.assert_array_equal(c_gust, np.array(fns.step_p(x, u, dt, gust)).ravel())
    assert not np.allclose(c_gust, c_model.step_p(x, u, dt, p), rtol=0, atol=1e-9)
