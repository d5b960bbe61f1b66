"""The flip study (sims/flip.py): closed forms, the singularity of the exact Euler form, the paper
form's divergence, the CLI.

Tolerances come from the method, as in tests/test_quaternion.py: RK4 is fourth order, so the
error of a run with step h is e_h ~ (x_h - x_{h/2}) 16/15 (Richardson); a check allows twice that
estimate plus rounding, ``ROUNDING_ULPS`` eps per step (the attitude is of unit size).  Attitudes
are compared as rotations, by the angle of R_a^T R_b.

With the paper's Ix = Iy every horizontal body axis is principal, so the torque-free part of
Euler's equations vanishes and the closed form of the flip is the rotation by alpha(t) about the
fixed axis n.  The rotors' gyroscopic torque is not in it: the closed-form checks take J_rot = 0
(Jr = J = 0, allowed with wrench inputs).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.spatial.transform import Rotation

from helpers import ALL_CONFIGURATIONS, assert_png, config_id
from quadgen.codegen.functions import build_functions
from quadgen.model import build_model, load_parameters
from quadgen.model.errors import QuadgenError
from quadgen.sims import flip
from quadgen.sims.cli import main
from quadgen.sims.simulate import SimulationResult, simulate
from quadgen.sims.study_configs import FlipConfig

EPS = np.finfo(float).eps
ROUNDING_ULPS = 64.0  # per RK4 step, as in tests/test_quaternion.py
H = 1e-3  # [s], the study's default step
FLIP_TIME = 1.0


def _functions(params):
    base, _ = flip.flip_parameters(params)
    return {r: build_functions(build_model(base.replace(rotation=r))) for r in ("paper", "exact", "quaternion")}


@pytest.fixture(scope="module")
def rigid():
    """The paper's vehicle without rotor inertia: the closed form is the motion."""
    params = load_parameters().replace(Jr=0.0, J=0.0)
    return params, _functions(params)


@pytest.fixture(scope="module")
def vehicle():
    """The paper's vehicle as it is (J_rot = 2.82e-7 kg m^2)."""
    params = load_parameters()
    return params, _functions(params)


def _profile(params, beta_deg):
    return flip.make_profile(
        flip.flip_parameters(params)[0], "pitch" if beta_deg == 0 else "diagonal", beta_deg, FLIP_TIME, None
    )


def _tolerance(fns, profile):
    """Per sample of the h run: (run at h, 2 * Richardson estimate + rounding) [rad]."""
    coarse, fine = flip.fly(fns, profile, H), flip.fly(fns, profile, H / 2)
    same_times = 2 * np.arange(len(coarse.run.t))  # the h/2 run, stopped nearer a singularity, is longer
    estimate = 16 / 15 * (coarse.attitude.inv() * fine.attitude[same_times]).magnitude()
    steps = np.maximum(np.arange(len(coarse.run.t)), 1)
    return coarse, 2 * estimate + ROUNDING_ULPS * EPS * steps


# --- closed forms ----------------------------------------------------------------------------
@pytest.mark.parametrize("beta_deg", [0.0, 45.0, 30.0])
def test_quaternion_form_follows_the_fixed_axis_closed_form(rigid, beta_deg):
    """q(t) = (cos(alpha/2), sin(alpha/2) n) at every sample, and the flip ends level at rest."""
    params, fns = rigid
    profile = _profile(params, beta_deg)
    run, tol = _tolerance(fns["quaternion"], profile)
    assert run.completed and run.run.t[-1] == pytest.approx(FLIP_TIME, abs=1e-15)
    ratio = run.closed_form_error / tol
    assert np.max(ratio) <= 1.0, f"largest error {np.max(run.closed_form_error):.3e} rad, {np.max(ratio):.2f} x tol"
    assert run.final_error <= tol[-1]  # q(T) = -1: the identity rotation
    assert np.linalg.norm(run.body_rate[-1]) <= 1e-12 * profile.peak_rate + ROUNDING_ULPS * EPS * len(tol)
    # alpha reaches 360 deg with zero rate, by construction of M = 2 pi I_n / t1^2.
    assert profile.angle(FLIP_TIME) == pytest.approx(2 * math.pi, rel=1e-15)
    assert profile.rate(FLIP_TIME) == pytest.approx(0.0, abs=1e-12)


def test_quaternion_path_against_quadrature(rigid):
    """Thrust U1 along z_B = R e_z = cos(alpha) e_z + sin(alpha) (n x e_z), n x e_z = (cos beta,
    -sin beta, 0): x(T) = int_0^T (T - s) (U1/m) sin(alpha) cos(beta) ds, and likewise y, z."""
    params, fns = rigid
    profile = _profile(params, 45.0)
    a, b = flip.fly(fns["quaternion"], profile, H), flip.fly(fns["quaternion"], profile, H / 2)
    accel = profile.thrust / params["m"]
    opts = dict(points=[profile.half_time], epsabs=1e-13, epsrel=1e-13, limit=200)
    T, beta, g = profile.duration, profile.beta, params["g"]
    sin_term = quad(lambda s: (T - s) * accel * math.sin(profile.angle(s)), 0, T, **opts)[0]
    cos_term = quad(lambda s: (T - s) * (accel * math.cos(profile.angle(s)) - g), 0, T, **opts)[0]
    want = {"x": sin_term * math.cos(beta), "y": -sin_term * math.sin(beta), "z": cos_term}
    for name, value in want.items():
        got, finer = a.run.state(name)[-1], b.run.state(name)[-1]
        tol = 2 * 16 / 15 * abs(got - finer) + ROUNDING_ULPS * EPS * len(a.run.t) * (1 + abs(got)) + 1e-12
        assert abs(got - value) <= tol, (name, got, value, tol)


def test_pitch_flip_paper_form_completes_and_equals_the_quaternion_form(rigid):
    """About y_B alone with phi = psi = 0 the Euler-angle rate is the body rate: the paper form is
    then the double integrator theta'' = M / Iy, which RK4 integrates exactly (to rounding)."""
    params, fns = rigid
    profile = _profile(params, 0.0)
    paper = flip.fly(fns["paper"], profile, H)
    steps = np.maximum(np.arange(len(paper.run.t)), 1)
    assert paper.completed and np.all(paper.closed_form_error <= ROUNDING_ULPS * EPS * steps)
    np.testing.assert_allclose(
        paper.run.state("theta"),
        profile.angle(paper.run.t),
        rtol=0,
        atol=ROUNDING_ULPS * EPS * len(steps) * 2 * math.pi,
    )


def test_diagonal_flip_exact_form_agrees_with_the_quaternion_form(vehicle):
    """theta peaks at 90 - beta = 45 deg, far from the singularity: two RK4 runs of the same motion
    differ by at most the sum of their errors."""
    params, fns = vehicle
    profile = _profile(params, 45.0)
    exact, tol_e = _tolerance(fns["exact"], profile)
    quat, tol_q = _tolerance(fns["quaternion"], profile)
    assert exact.completed
    assert np.degrees(np.max(np.abs(exact.euler[:, 1]))) == pytest.approx(45.0, abs=0.01)
    diff = (quat.attitude.inv() * exact.attitude).magnitude()
    assert np.all(diff <= tol_e + tol_q), np.max(diff / (tol_e + tol_q))


def test_paper_form_diverges_with_the_angle(rigid):
    """The paper form integrates phi'' = tau_x / Ix, theta'' = tau_y / Iy (psi stays 0 with Ix = Iy), so it
    flies Ry(alpha cos beta) Rx(alpha sin beta) instead of the rotation by alpha about n.  Its error
    against the quaternion form is that closed form's, about alpha^2 sin(beta) cos(beta) / 2 at small
    angles (the commutator of the two elementary rotations), and grows with alpha up to 180 deg."""
    params, fns = rigid
    profile = _profile(params, 45.0)
    paper = flip.fly(fns["paper"], profile, H)
    quat, tol_q = _tolerance(fns["quaternion"], profile)
    t = paper.run.t
    alpha = profile.angle(t)
    s, c = math.sin(profile.beta), math.cos(profile.beta)
    paper_closed = Rotation.from_euler("ZYX", np.column_stack([0 * alpha, alpha * c, alpha * s]))
    steps = np.maximum(np.arange(len(t)), 1)
    assert np.all((paper_closed.inv() * paper.attitude).magnitude() <= ROUNDING_ULPS * EPS * steps)
    want = (profile.attitude(t).inv() * paper_closed).magnitude()
    manoeuvre = flip.FlipManoeuvre(profile, (paper, quat), 0.0, 0.0)
    got = manoeuvre.error_against("paper")
    assert np.all(np.abs(got - want) <= tol_q + ROUNDING_ULPS * EPS * steps)
    small = (alpha >= math.radians(1)) & (alpha <= math.radians(10))
    np.testing.assert_allclose(got[small], alpha[small] ** 2 * s * c / 2, rtol=0.02)
    assert np.max(got[alpha <= math.radians(1)]) < 2e-4  # rad: ~0 at small angles
    rising = alpha <= math.pi
    assert np.all(np.diff(got[rising]) > 0)
    assert math.degrees(got[np.argmin(np.abs(alpha - math.pi / 2))]) > 30  # 33.3 deg at alpha = 90 deg


# --- the singularity of the exact Euler form ---------------------------------------------------
def test_exact_form_is_stopped_at_the_singularity(vehicle):
    """Pitch flip: theta = 90 deg at alpha = pi/2, t* = t1 / sqrt(2).  The run stops at the first sample
    with |cos theta| <= h |omega|, within the last steps before t*; unchecked, the same run ends in NaN."""
    params, fns = vehicle
    profile = _profile(params, 0.0)
    run = flip.fly(fns["exact"], profile, H)
    s = run.singularity
    t_star = profile.half_time / math.sqrt(2)
    assert s is not None and not run.completed
    assert t_star - 2 * H <= s.t <= t_star
    assert 89.0 < math.degrees(s.theta) < 90.0
    assert abs(s.cos_theta) <= H * s.body_rate and s.condition >= 1 / abs(s.cos_theta)
    assert "within one RK4 step" in s.reason
    assert np.all(np.isfinite(run.run.x)) and run.run.t[-1] == s.t
    rates = np.linalg.norm(run.body_rate[:-1], axis=1)
    assert np.all(np.abs(np.cos(run.euler[:-1, 1])) > H * rates)  # the first such sample
    # Up to the stop the exact form flies the quaternion form's motion (gyroscopic term included), within
    # RK4's own error estimate: its error grows about 15-fold in the last step (1.2e-6 rad), still bounded.
    exact, tol_e = _tolerance(fns["exact"], profile)
    quat, tol_q = _tolerance(fns["quaternion"], profile)
    n = len(exact.run.t)
    assert n == len(run.run.t)
    diff = (quat.attitude[:n].inv() * exact.attitude).magnitude()
    assert np.all(diff <= tol_e + tol_q[:n]), np.max(diff / (tol_e + tol_q[:n]))
    raw = simulate(
        fns["exact"], np.zeros(12), profile.segments(fns["exact"].model), profile.duration, integrator="rk4", dt=H
    )
    assert not np.all(np.isfinite(raw.x))  # what the check keeps out of the report


def test_exact_form_is_stopped_even_where_it_passes_quietly(rigid):
    """With J_rot = 0 roll and yaw stay exactly 0 and the singular terms are 0 / cos theta: the unchecked
    run crosses 90 deg without a blow-up, yet its representation is singular there, and it is stopped."""
    params, fns = rigid
    profile = _profile(params, 0.0)
    raw = simulate(
        fns["exact"], np.zeros(12), profile.segments(fns["exact"].model), profile.duration, integrator="rk4", dt=H
    )
    assert np.all(np.isfinite(raw.x)) and np.max(raw.state("theta")) > math.radians(359)
    run = flip.fly(fns["exact"], profile, H)
    assert run.singularity is not None and 89.0 < math.degrees(run.singularity.theta) < 90.0


def _exact_run(theta, h_rates=0.0):
    names = ("x", "x_dot", "y", "y_dot", "z", "z_dot", "phi", "phi_dot", "theta", "theta_dot", "psi", "psi_dot")
    x = np.zeros((len(theta), 12))
    x[:, 8] = theta
    x[:, 9] = h_rates
    return SimulationResult(
        np.arange(len(theta)) * 0.1, x, np.zeros((len(theta), 4)), names, ("U1", "U2", "U3", "U4"), "rk4"
    )


def test_singularity_detector_crossing_and_non_finite_states():
    """A step that jumps across 90 deg is caught by the sign of cos theta even when the rates give no
    warning; a non-finite state stops the run at the sample before it."""
    k, reason = flip.find_singularity(_exact_run([1.0, 1.5, 1.65, 1.7]), 0.1)
    assert k == 1 and "crosses theta = +90 deg" in reason
    run = _exact_run([0.1, 0.2, 0.3])
    run.x[2, 6] = np.nan
    assert flip.find_singularity(run, 0.1) == (1, "a state became non-finite")
    assert flip.find_singularity(_exact_run([0.0, 0.1, 0.2], h_rates=1.0), 0.01) is None


# --- the study, its limits and its CLI ------------------------------------------------------------
def test_study_result_on_the_default_vehicle():
    result = flip.run(FlipConfig(load_parameters()))
    pitch, diagonal = result.manoeuvres
    assert [r.completed for r in pitch.runs] == [True, False, True]  # paper, exact, quaternion
    assert all(r.completed for r in diagonal.runs)
    assert pitch.by_rotation("quaternion").final_error < math.radians(0.1)  # gyroscopic torque only
    assert diagonal.by_rotation("quaternion").final_error < 1e-9  # plus frame at 45 deg: Omega_r = 0
    assert diagonal.by_rotation("paper").final_error > math.radians(90)
    data = json.loads(json.dumps(result.as_dict()))
    assert data["manoeuvres"][0]["runs"][1]["singularity"]["theta_deg"] == pytest.approx(89.72, abs=0.01)
    assert any("wrench inputs" in n for n in data["notes"])
    text = flip.summary_table(result)
    assert "STOPPED" in text and "paper form against the quaternion form" in text


def test_a_flip_beyond_the_rotors_names_the_shortest_flip_time():
    """'+' frame, pitch: rotor 1 needs U1/(4b) - M/(2 b l) >= 0, so M <= U1 l / 2 and the shortest flip
    is T = 2 sqrt(2 pi Iy / (U1 l / 2))."""
    params = load_parameters()
    thrust = params["m"] * params["g"]
    shortest = 2 * math.sqrt(2 * math.pi * params["Iy"] / (thrust * params["l"] / 2))
    with pytest.raises(QuadgenError, match=f"shortest flip at this thrust takes {shortest:.4g} s"):
        flip.run(FlipConfig(params, flip_time=0.99 * shortest))
    result = flip.run(FlipConfig(params, flip_time=1.001 * shortest, dt=2e-3))
    assert result.manoeuvres[0].max_rotor_speed <= result.manoeuvres[0].omega_max


@pytest.mark.slow
def test_cli_flip_writes_its_figures(tmp_path, capsys):
    assert main(["simulate", "flip", "--out", str(tmp_path), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert [m["name"] for m in data["manoeuvres"]] == ["pitch", "diagonal"]
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "flip.npz",
        "flip_attitude.png",
        "flip_path.png",
        "flip_rates.png",
    ]
    for path in data["figures"]:
        assert_png(path)


@pytest.mark.parametrize(
    "argv,fragment",
    [
        (["--flip-time", "-1"], "> 0"),
        (["--flip-axis", "nan"], "finite"),
        (["--flip-thrust", "0"], "> 0"),
        (["--flip-time", "0.2"], "shortest flip"),
        (["--flip-axis", "1e300"], "must be a number from -360 to 360 deg"),
        (["--flip-time", "1e6"], "must be a number > 0 and <= 60 s"),
    ],
)
def test_cli_flip_bad_options_are_one_line(argv, fragment, tmp_path, capsys):
    assert main(["simulate", "flip", *argv, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and fragment in err and "Traceback" not in err


# The study replaces the file's inputs and rotation, so the frame is what remains to vary:
# both frames, and the file's rotation and inputs at a few of their values.
FLIP_CONFIGS = [
    c
    for c in ALL_CONFIGURATIONS
    if (c["rotation"], c["inputs"], c["inductance"]) in (("quaternion", "speed", False), ("paper", "voltage", True))
]


@pytest.mark.slow
@pytest.mark.parametrize("config", FLIP_CONFIGS, ids=config_id)
def test_flip_in_every_configuration(config):
    """The study flies wrench inputs whatever the file's inputs, and every rotational form whatever
    the file's rotation: the same outcome in every configuration."""
    result = flip.run(FlipConfig(load_parameters().replace(**config), dt=2e-3))
    pitch, diagonal = result.manoeuvres
    assert [r.completed for r in pitch.runs] == [True, False, True]
    assert all(r.completed for r in diagonal.runs)
    for m in result.manoeuvres:
        assert m.by_rotation("quaternion").final_error < math.radians(0.1)
    assert flip.summary_table(result)


def test_flip_on_the_aero_preset_drops_the_aero_terms():
    result = flip.run(FlipConfig(load_parameters("aero"), dt=2e-3))
    assert any("[aero]" in n for n in result.notes)
    assert result.manoeuvres[1].by_rotation("quaternion").completed
