"""Trim in steady flight (docs/conventions.md "Trim in steady flight"), its linearisation, the CLI and the presets."""

import json
import math

import numpy as np
import pytest

from quadgen.codegen.functions import build_functions
from quadgen.codegen.linearize import linearize
from quadgen.codegen.trim import RESIDUAL_TOLERANCE, solve_hover, solve_trim
from quadgen.model import build_model
from quadgen.model.parameters import load_parameters, preset_path
from quadgen.model.presets import preset_names
from quadgen.sims.cli import main

# The trim residual is <= 1e-12 m/s^2; an angle error e changes the balance by about g e, so
# the angles are right to about 1e-13 rad.  1e-10 leaves a margin for the closed forms' own rounding.
ANGLE_TOL = 1e-10


@pytest.fixture(scope="module")
def exact():
    return load_parameters().replace(rotation="exact")


def _fns(params):
    return build_functions(build_model(params))


@pytest.mark.parametrize("rotation", ["paper", "exact"])
def test_without_aero_every_velocity_has_the_hover_solution(paper_params, rotation):
    fns = _fns(paper_params.replace(rotation=rotation))
    hover = solve_hover(fns, yaw=0.4)
    for v in [(10.0, 0.0, 0.0), (-3.0, 7.0, 2.0), (0.0, 0.0, -5.0)]:
        flight = solve_hover(fns, yaw=0.4, velocity=v)
        assert flight.residual <= RESIDUAL_TOLERANCE
        np.testing.assert_allclose(flight.u, hover.u, rtol=1e-12)
        np.testing.assert_allclose(flight.euler_angles, hover.euler_angles, atol=ANGLE_TOL)
        assert flight.velocity == v and tuple(flight.x[[1, 3, 5]]) == v


@pytest.mark.parametrize("v", [2.0, 8.0, 14.0])
def test_isotropic_parasitic_drag_tilt_and_thrust_by_hand(exact, v):
    """C_D = c I: the drag is -c v^2 along -x (inertial), whatever the attitude.  Balance:
    T sin(theta) = c v^2, T cos(theta) = m g, so tan(theta) = c v^2 / (m g) and
    T = sqrt((m g)^2 + (c v^2)^2).
    """
    c = 0.05
    params = exact.replace(c_Dx=c, c_Dy=c, c_Dz=c)
    trim = solve_trim(_fns(params), velocity=(v, 0.0, 0.0))
    mg = params["m"] * params["g"]
    phi, theta, psi = trim.euler_angles
    assert theta == pytest.approx(math.atan(c * v**2 / mg), abs=ANGLE_TOL)
    assert abs(phi) < ANGLE_TOL and psi == 0.0
    thrust = sum(r.thrust for r in trim.rotors)
    assert thrust == pytest.approx(math.hypot(mg, c * v**2), rel=1e-12)
    # flight along y: the vehicle rolls (negative roll tilts z_B towards +y)
    trim_y = solve_trim(_fns(params), velocity=(0.0, v, 0.0))
    assert trim_y.euler_angles[0] == pytest.approx(-math.atan(c * v**2 / mg), abs=ANGLE_TOL)


def test_body_axis_drag_alone_tilts_by_the_same_angle_with_less_thrust(exact):
    """c_Dx only (drag along x_B): v_a = (v cos(theta), 0, v sin(theta)), D = -c v^2 cos(theta) x_B.
    Along x_B: m g sin(theta) = c v^2 cos(theta), so tan(theta) = c v^2 / (m g) again; along z_B
    the drag has no component: T = m g cos(theta).
    """
    c, v = 0.1, 5.0
    params = exact.replace(c_Dx=c)
    trim = solve_trim(_fns(params), velocity=(v, 0.0, 0.0))
    mg = params["m"] * params["g"]
    theta = math.atan(c * v**2 / mg)
    assert trim.euler_angles[1] == pytest.approx(theta, abs=ANGLE_TOL)
    assert sum(r.thrust for r in trim.rotors) == pytest.approx(mg * math.cos(theta), rel=1e-12)


def test_flight_trim_of_the_aero_coefficients_and_its_linearisation_in_the_exact_form():
    """Every aerodynamic term at 10 m/s (the aero preset's coefficients, exact form): residual,
    the flapping moment (nose up) balanced by the rotors (rear rotor faster), and A against
    central differences of f at the trim.

    The pitch balance by hand, level in roll, no rates, body airspeed (u, 0, w) = R^T v: rotor
    1 at +x_B and rotor 3 at -x_B carry T_i = b W_i^2 + k_h u^2 and the axial H force
    -k_z W_i w at the arm l, and each hub's flapping moment about y_B is -k_flap W_i u; so
    l ((b W_3^2 - k_z W_3 w) - (b W_1^2 - k_z W_1 w)) = k_flap u sum_i W_i.
    """
    params = load_parameters("aero").replace(rotation="exact")
    fns = _fns(params)
    trim = solve_hover(fns, velocity=(10.0, 0.0, 0.0))
    assert trim.residual <= RESIDUAL_TOLERANCE
    assert trim.euler_angles[1] > 0  # nose down into the flight
    speeds = [r.speed for r in trim.rotors]
    assert speeds[2] > speeds[0] and speeds[1] == pytest.approx(speeds[3], rel=1e-12)
    phi, theta, psi = trim.euler_angles
    assert abs(phi) < 1e-9 and abs(psi) < 1e-9
    u_b, w_b = 10.0 * math.cos(theta), 10.0 * math.sin(theta)  # R_y(theta)^T (10, 0, 0)
    b, l, k_z, k_flap = params.b, params["l"], params["k_z"], params["k_flap"]
    w1, w3 = speeds[0], speeds[2]
    lhs = l * ((b * w3**2 - k_z * w3 * w_b) - (b * w1**2 - k_z * w1 * w_b))
    # The moment rows balance to 1e-12 rad/s^2 (RESIDUAL_TOLERANCE): Iy 1e-12 N m at most.
    assert lhs == pytest.approx(k_flap * u_b * sum(speeds), abs=params["Iy"] * RESIDUAL_TOLERANCE * 10)
    lin = linearize(fns, trim)
    x, u = trim.x, trim.u
    fd = np.zeros_like(lin.A)
    # h = 1e-6: truncation h^2 |f'''| / 6 ~ 1e-13 and rounding eps |f| / h ~ 1e-10 for |f| <= 1e3.
    h = 1e-6
    for j in range(len(x)):
        e = np.zeros(len(x))
        e[j] = h
        fd[:, j] = (np.array(fns.dynamics(x + e, u)).ravel() - np.array(fns.dynamics(x - e, u)).ravel()) / (2 * h)
    np.testing.assert_allclose(lin.A, fd, rtol=0, atol=1e-7 * max(1.0, np.abs(lin.A).max()))
    assert np.isfinite(lin.B).all()


# Each trim's residual is <= RESIDUAL_TOLERANCE = 1e-12 m/s^2.  A thrust error dT moves the
# balance by dT / m, so a rotor speed is right to dOmega / Omega = dT / (2 T) <= 1e-12 / (2 g)
# ~ 5e-14 (the moment rows, <= 1e-12 rad/s^2, allow a thrust difference of I / l 1e-12 ~ 2e-14 N
# between rotors, less); two trims differ by twice that.  1e-11 leaves a margin of 100.  The
# electrical power grows at most as Omega^4 (R i^2, i = d Omega^2 / Kt): 4 times the speeds'.
SPEED_RTOL = 1e-11
POWER_RTOL = 4 * SPEED_RTOL


def _body_rate_matrix(phi, theta):
    """W(phi, theta), omega = W eta_dot (docs/conventions.md, the exact form)."""
    return np.array(
        [
            [1, 0, -math.sin(theta)],
            [0, math.cos(phi), math.sin(phi) * math.cos(theta)],
            [0, -math.sin(phi), math.cos(phi) * math.cos(theta)],
        ]
    )


@pytest.mark.parametrize(
    ("velocity", "yaw", "wind"),
    [
        ((10.0, 0.0, 0.0), 0.0, (0.0, 0.0, 0.0)),
        ((8.0 * math.cos(0.5), 8.0 * math.sin(0.5), -1.0), 0.5, (1.5 * math.cos(0.5), 1.5 * math.sin(0.5), 0.3)),
        ((10.0, 2.0, 0.5), 0.3, (0.0, 0.0, 0.0)),
    ],
    ids=["10-m-s-along-x", "along-the-heading-climbing-in-wind", "rolled-and-pitched"],
)
def test_exact_and_quaternion_forms_give_the_same_flight_trim(velocity, yaw, wind):
    """The aero preset (quaternion form) and the same file in the exact form: one flight, the
    same attitude, rotor speeds and power, and linearisations related by the change of
    coordinates at the trim.

    The first two flights go along the heading, so the trim is pitched only; the third needs
    roll and pitch together.  The quaternion trim's unknowns are the ZYX roll and pitch of
    q = q_z(yaw) q_y(theta) q_x(phi), so its yaw is the one asked for in every case
    (docs/conventions.md, "Trim in steady flight").

    The error state's delta is the body-axes rotation, delta = W(phi, theta) d(eta), and
    d(omega) = W d(eta_dot) where eta_dot = 0; the positions enter neither form.  So with T =
    diag(I6, W, W) (columns phi, theta, psi and their rates) A_q T = T A_e and B_q = T B_e; the
    entries of A change with the trim like the trim's own error (<= 1e-13 relative, above), so
    1e-11 of the largest entry is allowed.
    """
    quaternion = load_parameters("aero").replace(w_x=wind[0], w_y=wind[1], w_z=wind[2])
    assert quaternion.options.rotation == "quaternion"
    trims, lins = {}, {}
    for params in (quaternion, quaternion.replace(rotation="exact")):
        fns = _fns(params)
        trims[params.options.rotation] = trim = solve_hover(fns, yaw=yaw, velocity=velocity)
        assert trim.residual <= RESIDUAL_TOLERANCE
        lins[params.options.rotation] = linearize(fns, trim)
    te, tq = trims["exact"], trims["quaternion"]
    phi, theta, psi = te.euler_angles
    assert theta > 0.1 and psi == pytest.approx(yaw, abs=ANGLE_TOL)
    assert (abs(phi) > 0.01) == (abs(velocity[1] * math.cos(yaw) - velocity[0] * math.sin(yaw)) > 1.0)  # rolled
    np.testing.assert_allclose(tq.euler_angles, te.euler_angles, rtol=0, atol=ANGLE_TOL)
    np.testing.assert_allclose([r.speed for r in tq.rotors], [r.speed for r in te.rotors], rtol=SPEED_RTOL)
    assert tq.electrical_power == pytest.approx(te.electrical_power, rel=POWER_RTOL)
    w = _body_rate_matrix(phi, theta)
    t = np.zeros((12, 12))
    t[:6, :6] = np.eye(6)
    t[6:9, [6, 8, 10]] = w
    t[9:12, [7, 9, 11]] = w
    a_e, a_q = lins["exact"].A, lins["quaternion"].A
    assert lins["quaternion"].state_names[6:9] == ("delta_x", "delta_y", "delta_z")
    np.testing.assert_allclose(a_q @ t, t @ a_e, rtol=0, atol=1e-11 * np.abs(a_e).max())
    np.testing.assert_allclose(
        lins["quaternion"].B, t @ lins["exact"].B, rtol=0, atol=1e-11 * np.abs(lins["exact"].B).max()
    )


def test_cli_trim_velocity_reports_attitude_and_power(capsys):
    """The aero preset (quaternion form) at 10 m/s: pitched nose down, the Euler angles and the
    quaternion of that pitch, q = (cos(theta/2), 0, sin(theta/2), 0)."""
    assert main(["trim", "--params", "aero", "--velocity", "10", "0", "0", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["velocity_m_s"] == [10.0, 0.0, 0.0]
    assert 0 < out["euler_deg"][1] < 45
    theta = math.radians(out["euler_deg"][1])
    q = [out["x"][out["state_names"].index(n)] for n in ("qw", "qx", "qy", "qz")]
    np.testing.assert_allclose(q, [math.cos(theta / 2), 0.0, math.sin(theta / 2), 0.0], rtol=0, atol=ANGLE_TOL)
    assert out["electrical_power_W"] == pytest.approx(sum(r["steady_state_electrical_power_W"] for r in out["rotors"]))
    assert main(["trim", "--params", "aero", "--velocity", "10", "0", "0"]) == 0
    text = capsys.readouterr().out
    assert text.startswith("Flight trim (preset:aero)") and "pitch" in text and "electrical power" in text


def test_cli_infeasible_flight_names_its_limit(capsys):
    assert main(["trim", "--params", "preset:aero", "--velocity", "30", "0", "0"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0
    assert "flight at v = (30, 0, 0) m/s needs" in err and "more than motor.V_nom = 12 V" in err


def test_cli_linearize_at_a_flight_trim(capsys):
    assert main(["linearize", "--params", "aero", "--velocity", "10", "0", "0", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert np.isfinite(np.array(out["A"])).all() and np.array(out["A"]).shape == (12, 12)  # the error model


def test_presets_by_name(capsys, tmp_path, monkeypatch):
    assert main(["params", "--preset", "aero"]) == 0
    assert capsys.readouterr().out == preset_path("aero").read_text()
    assert main(["params"]) == 0
    assert capsys.readouterr().out == preset_path("paper").read_text()
    assert main(["params", "--preset", "nope"]) == 2
    assert "valid: " + ", ".join(preset_names()) in capsys.readouterr().err
    aero = load_parameters("aero")
    assert aero.source == "preset:aero" and aero.options.rotation == "quaternion" and aero.aero
    assert load_parameters("preset:aero").values == aero.values
    # a folder of that name (quadgen build --out aero) does not hide the preset; a file wins over it
    monkeypatch.chdir(tmp_path)
    (tmp_path / "aero").mkdir()
    assert load_parameters("aero").source == "preset:aero"
    (tmp_path / "aero").rmdir()
    (tmp_path / "aero").write_text(preset_path("paper").read_text())
    assert load_parameters("aero").source == "aero" and not load_parameters("aero").aero
    assert main(["show", "--params", "preset:nope"]) == 2
    assert "no such preset" in capsys.readouterr().err


def test_default_preset_is_unchanged_by_the_aero_schema(paper_params):
    assert paper_params.source == "preset:paper" and not paper_params.aero
    assert paper_params.options.rotation == "paper"


def test_flapping_with_its_physical_sign_leaves_no_real_unstable_mode_at_10_m_s():
    """The README's "changed after 0.3.0": with the nose-up flapping moment, the aero preset's
    linearisation at 10 m/s has no real unstable eigenvalue (0.3's nose-down sign gave two, at
    +1.14 and +1.15 1/s) but two unstable oscillatory pairs, real parts +0.62 and +0.67 1/s as
    the README states, and the rear rotor turns faster than the front one."""
    fns = _fns(load_parameters("aero"))
    trim = solve_hover(fns, velocity=(10.0, 0.0, 0.0))
    eig = np.linalg.eigvals(linearize(fns, trim).A)
    unstable = eig[eig.real > 1e-6]
    assert np.all(np.abs(unstable.imag) > 1e-3), unstable  # none real
    assert sorted({round(float(e.real), 2) for e in unstable}) == [0.62, 0.67]
    assert len(unstable) == 4
    speeds = [r.speed for r in trim.rotors]
    assert speeds[2] > speeds[0]
