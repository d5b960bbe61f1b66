"""Simulation studies: closed forms, stability claims, figures, CLI and JSON."""

import json
import math

import numpy as np
import pytest

from helpers import (
    COVERING_CONFIGURATIONS,
    REPRESENTATIVE_CONFIGURATION,
    assert_png,
    config_id,
    first_fast,
    sweep,
    z16_of_the_paper,
)
from quadgen.codegen.trim import steady_speed
from quadgen.model import load_parameters
from quadgen.sims import lqr_hover, motor_step, paper_studies, tilt
from quadgen.sims.cli import main


@pytest.fixture(scope="module")
def paper_result(paper_params, tmp_path_factory):
    result = paper_studies.run(paper_studies.PaperStudiesConfig(paper_params))
    written = paper_studies.plot(result, tmp_path_factory.mktemp("paper"))
    assert len(written) == 7  # 4 study figures, 3 motor figures (two studies share pulses)
    return result


def test_paper_studies_match_the_closed_forms(paper_result, paper_params):
    m, g = paper_params["m"], paper_params["g"]
    by_key = {s.study.key: s for s in paper_result.studies}
    for s in paper_result.studies:
        # CVODES at rtol = atol = 1e-12 over <= 16 s: the 1e-9 m (measured 4.6e-10 m).
        assert s.max_error < 1e-9, (s.study.name, s.max_error)
        assert s.max_acceleration_error < 1e-12
    main = by_key["19.8N"]
    assert main.z_end == pytest.approx(z16_of_the_paper(load_parameters()), abs=1e-6)
    a = 19.8 / m - g  # hand: apex = z(2) + v(2)^2 / (2 g), at t = 2 + v(2)/g
    assert main.apex == pytest.approx(0.5 * a * 4 + (2 * a) ** 2 / (2 * g), rel=1e-12)
    assert main.t_apex == pytest.approx(2 + 2 * a / g, rel=1e-12)
    assert by_key["19.8N-velocity"].v_end == pytest.approx(2 * a - g * 14, abs=1e-9)
    twice = by_key["15N-twice"]
    assert {1.0, 3.0, 4.0} <= set(twice.run.t.tolist())


def test_motor_in_the_loop_feasibility(paper_result, paper_params):
    p = paper_params
    for s in paper_result.studies:
        thrust = max(q.thrust for q in s.study.pulses)
        omega = math.sqrt(thrust / (4 * p.b))
        volts = p["R"] * p.d * omega**2 / p["Kt"] + p["Ke"] * omega  # hand: steady-state motor voltage
        assert s.motor.needed_voltage == pytest.approx(volts, rel=1e-12)
        assert s.motor.feasible == (volts <= 12.0)
        # Equivalently: feasible iff the thrust is below the maximum at V_nom.
        assert s.motor.feasible == (thrust <= 4 * p.b * steady_speed(p, 12.0) ** 2)
        if s.motor.feasible:
            assert s.motor.saturated is None
        else:
            assert np.max(s.motor.saturated.state("z")) < np.max(s.motor.requested.state("z"))
            assert np.max(s.motor.saturated.input("V_1")) == 12.0
    infeasible = [s.study.key for s in paper_result.studies if not s.motor.feasible]
    assert infeasible == ["19.8N", "19.8N-velocity"]


def test_motor_lag_costs_little_altitude_when_feasible(paper_result, paper_params):
    """Spin-up from rest takes a few motor time constants; the altitude lost is at most the
    full thrust missing for that long, carried to the end: (T/m) * n_switch * 5 tau_0 * t_end."""
    p = paper_params
    tau_0 = p.J_rot * p["R"] / (p["Kt"] * p["Ke"])  # slowest: at zero speed, no drag
    for s in paper_result.studies:
        if not s.motor.feasible:
            continue
        thrust = max(q.thrust for q in s.study.pulses)
        bound = thrust / p["m"] * 2 * len(s.study.pulses) * 5 * tau_0 * s.t_end
        assert abs(float(s.motor.requested.state("z")[-1]) - s.z_end) < bound


@pytest.mark.slow
def test_paper_figures_and_short_horizon(paper_result, paper_params, tmp_path):
    for s in paper_result.studies:
        assert len(s.figures) == 2
        for f in s.figures:
            assert_png(f)
    assert paper_result.studies[1].figures[1] == paper_result.studies[2].figures[1]  # same pulses, one figure
    short = paper_studies.run(paper_studies.PaperStudiesConfig(paper_params, max_t_end=1.5, motor_in_the_loop=False))
    assert all(s.t_end == 1.5 and s.max_error < 1e-9 for s in short.studies)
    paper_studies.plot(short, tmp_path)


@pytest.mark.slow
def test_simulate_paper_cli_json(tmp_path, capsys):
    assert main(["simulate", "paper", "--json", "--out", str(tmp_path)]) == 0
    data = json.loads(capsys.readouterr().out)
    names = [s["name"] for s in data["studies"]]
    assert len(names) == 4
    for s in data["studies"]:
        for key in (
            "name",
            "thrust",
            "t_end",
            "z_end",
            "v_end",
            "apex",
            "t_apex",
            "max_error",
            "figures",
            "needed_voltage",
            "feasible",
        ):
            assert key in s
    main_study = data["studies"][1]
    assert main_study["thrust"] == [[0.0, 2.0, 19.8]]
    assert main_study["z_end"] == pytest.approx(z16_of_the_paper(load_parameters()), abs=1e-6)
    assert [s["feasible"] for s in data["studies"]] == [True, False, False, True]


@pytest.mark.slow
def test_simulate_paper_cli_table(tmp_path, capsys):
    assert main(["simulate", "paper", "--out", str(tmp_path), "--no-motor"]) == 0
    out = capsys.readouterr().out
    assert "apex about 209 m" in out and "-134.49 m" in out and f"{z16_of_the_paper(load_parameters()):.6f}" in out


# --- tilt ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("roll,pitch", first_fast([(0.0, 10.0), (-12.0, 0.0), (8.0, 6.0)]))
def test_tilt_hold_matches_g_tan_theta(paper_params, roll, pitch, tmp_path):
    result = tilt.run(tilt.TiltConfig(paper_params, roll_deg=roll, pitch_deg=pitch, hold_time=3.0))
    g = paper_params["g"]
    assert result.accel_x == pytest.approx(g * math.tan(math.radians(pitch)), rel=1e-14, abs=1e-15)
    for r in result.runs:
        assert result.hold_error(r) < 1e-9  # CVODES at 1e-12 over 3 s; attitude stays put exactly
    paper, exact, quaternion = result.runs
    assert (paper.rotation, exact.rotation, quaternion.rotation) == ("paper", "exact", "quaternion")
    assert np.max(np.abs(paper.hold.x - exact.hold.x)) < 1e-9  # at rest the two Euler formulations coincide
    for name in ("x", "y", "z", "x_dot", "y_dot", "z_dot"):  # and the quaternion form with them
        assert np.max(np.abs(quaternion.hold.state(name) - exact.hold.state(name))) < 1e-9, name
    for name in ("phi", "theta", "psi"):
        assert np.max(np.abs(quaternion.hold.angle(name) - exact.hold.angle(name))) < 1e-9, name
    assert_png(tilt.plot(result, tmp_path)[0])


def test_tilt_manoeuvre_formulations(paper_params):
    single = tilt.run(tilt.TiltConfig(paper_params, roll_deg=0.0, pitch_deg=10.0, hold_time=1.0)).as_dict()
    both = tilt.run(tilt.TiltConfig(paper_params, roll_deg=10.0, pitch_deg=10.0, hold_time=1.0)).as_dict()
    sp, se, sq = single["runs"]
    bp, be, bq = both["runs"]
    # Single-axis: W(phi, theta) acts on one rate only and the forms agree.
    assert abs(sp["manoeuvre_x"] - se["manoeuvre_x"]) < 1e-6
    # Combined roll and pitch: the exact kinematics couple the axes (yaw builds up).
    assert abs(be["manoeuvre_attitude_deg"][2]) > 0.1 and abs(bp["manoeuvre_attitude_deg"][2]) < 0.01
    assert abs(bp["manoeuvre_x"] - be["manoeuvre_x"]) > 0.01
    # The quaternion form integrates the exact form's physics in body rates: the same path and
    # attitude, to CVODES's tolerance (1e-12 relative) amplified over the 1.5 s run.
    for q, e in ((sq, se), (bq, be)):
        for key in ("manoeuvre_x", "manoeuvre_y", "manoeuvre_z"):
            assert q[key] == pytest.approx(e[key], abs=1e-8), key
        np.testing.assert_allclose(q["manoeuvre_attitude_deg"], e["manoeuvre_attitude_deg"], atol=1e-7)


def test_pitch_manoeuvre_against_quadrature_of_the_designed_attitude(paper_params):
    """Pure pitch, paper form: theta(t) is the bang-bang double integrator's profile, thrust m g
    during the tilt, so x'' = g sin(theta(t)) and z'' = g (cos(theta(t)) - 1); then the hold
    adds v t + g tan(theta) t^2 / 2.  The gyroscopic coupling (J_rot Omega_r theta_dot) tilts
    the roll by ~1e-5 rad, which moves x by far less than the 1e-6 m allowed."""
    from scipy.integrate import quad

    g = paper_params["g"]
    theta_t, t_r, hold = math.radians(10.0), 0.5, 1.0
    alpha = 4 * theta_t / t_r**2

    def theta(s):
        return 0.5 * alpha * s**2 if s <= t_r / 2 else theta_t - 0.5 * alpha * (t_r - s) ** 2

    opts = dict(points=[t_r / 2], epsabs=1e-13, epsrel=1e-13, limit=200)
    vx = quad(lambda s: g * math.sin(theta(s)), 0, t_r, **opts)[0]
    x_r = quad(lambda s: (t_r - s) * g * math.sin(theta(s)), 0, t_r, **opts)[0]
    vz = quad(lambda s: g * (math.cos(theta(s)) - 1), 0, t_r, **opts)[0]
    z_r = quad(lambda s: (t_r - s) * g * (math.cos(theta(s)) - 1), 0, t_r, **opts)[0]
    x_end = x_r + vx * hold + 0.5 * g * math.tan(theta_t) * hold**2
    z_end = z_r + vz * hold
    result = tilt.run(tilt.TiltConfig(paper_params, pitch_deg=10.0, hold_time=hold, rotate_time=t_r)).as_dict()
    paper_run = result["runs"][0]
    assert paper_run["rotation"] == "paper"
    assert paper_run["manoeuvre_x"] == pytest.approx(x_end, abs=1e-6)
    assert paper_run["manoeuvre_z"] == pytest.approx(z_end, abs=1e-6)
    assert paper_run["manoeuvre_attitude_deg"][1] == pytest.approx(10.0, abs=1e-6)


@pytest.mark.slow
def test_simulate_tilt_cli(tmp_path, capsys):
    assert main(["simulate", "tilt", "--pitch", "5", "--time", "2", "--json", "--out", str(tmp_path)]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["closed_form_x"] == pytest.approx(0.5 * 9.81 * math.tan(math.radians(5)) * 4, rel=1e-12)
    assert data["figures"] and all(r["hold_max_error"] < 1e-9 for r in data["runs"])


# --- motor step ----------------------------------------------------------------------------------
@pytest.mark.parametrize("inductance", [False, True])
def test_motor_step_against_linearisation(paper_params, inductance, tmp_path):
    p = paper_params.replace(inputs="voltage", inductance=inductance)
    result = motor_step.run(motor_step.MotorStepConfig(p, motor=2, step_volts=0.5))
    omega_h = math.sqrt(p["m"] * p["g"] / (4 * p.b))
    J = p.J_rot
    if inductance:
        block = np.array([[-2 * p.d * omega_h / J, p["Kt"] / J], [-p["Ke"] / p["L"], -p["R"] / p["L"]]])
        want = sorted(-1 / np.linalg.eigvals(block).real)
        np.testing.assert_allclose(result.time_constants, want, rtol=1e-9)
    else:
        tau = 1 / (2 * p.d * omega_h / J + p["Kt"] * p["Ke"] / (p["R"] * J))
        assert result.time_constants[0] == pytest.approx(tau, rel=1e-9)
        assert result.closed_form_tau == pytest.approx(tau, rel=1e-12)
    # Steady state after 8 slowest time constants: the closed-form root, up to e^-8 of the change.
    final = steady_speed(p, result.hover_voltage + 0.5)
    change = final - omega_h
    assert abs(result.speed[-1] - final) <= 2 * math.exp(-8) * abs(change)
    # Departure from the linear response: the neglected d (dOmega)^2 through the motor's lag.
    lam = 1 / max(result.time_constants) if not inductance else 2 * p.d * omega_h / J + p["Kt"] * p["Ke"] / (p["R"] * J)
    bound = p.d * result.final_speed_change**2 / (J * lam)
    assert np.max(np.abs(result.speed - result.linear_speed)) <= 1.1 * bound
    assert result.current[-1] == pytest.approx(p.d * result.speed[-1] ** 2 / p["Kt"], rel=1e-3)
    assert_png(motor_step.plot(result, tmp_path)[0])


# --- LQR -----------------------------------------------------------------------------------------
def _decay_bound(result, run):
    """Linear closed loop: |x_n - x*| <= C rho^n |x_0 - x*|; C (transient growth of a
    non-normal Ad - Bd K) is taken as 100."""
    rho = np.max(np.abs(result.closed_loop_eigenvalues))
    n = len(run.t) - 1
    return 100 * rho**n * np.max(np.abs(run.error[0]))


def test_lqr_recovers_and_respects_limits(paper_params, tmp_path):
    result = lqr_hover.run(lqr_hover.LqrConfig(paper_params))
    assert np.max(np.abs(result.closed_loop_eigenvalues)) < 1
    assert result.K.shape == (4, 12)
    for r in result.runs:
        assert r.diverged_at is None and result.final_error(r) < _decay_bound(result, r)
    clipped = result.runs[1]
    assert np.all(clipped.u >= result.u_min) and np.all(clipped.u <= result.u_max)
    assert_png(lqr_hover.plot(result, tmp_path)[0])


@pytest.mark.slow
def test_lqr_in_the_quaternion_form_is_the_exact_forms_design_and_recovers(paper_params):
    """At a yaw-0 hover the tangent-space error state (position, velocity, delta, omega) is the
    Euler state to first order (delta = (phi, theta, psi), omega = the Euler rates), so A, B and
    the LQR gain equal the exact form's (to the Riccati solver's rounding), and the quaternion
    loop, flown on u = u* - K e(x), recovers from the same upset."""
    exact = lqr_hover.run(lqr_hover.LqrConfig(paper_params.replace(rotation="exact")))
    quaternion = lqr_hover.run(lqr_hover.LqrConfig(paper_params.replace(rotation="quaternion")))
    assert quaternion.K.shape == exact.K.shape == (4, 12)
    assert quaternion.error_names[6:9] == ("delta_x", "delta_y", "delta_z")
    as_euler = {
        "delta_x": "phi",
        "delta_y": "theta",
        "delta_z": "psi",
        "omega_x": "phi_dot",
        "omega_y": "theta_dot",
        "omega_z": "psi_dot",
    }
    columns = [exact.error_names.index(as_euler.get(n, n)) for n in quaternion.error_names]
    np.testing.assert_allclose(quaternion.K, exact.K[:, columns], rtol=1e-9, atol=1e-9 * np.max(np.abs(exact.K)))
    for q_run, e_run in zip(quaternion.runs, exact.runs):
        assert q_run.diverged_at is None and quaternion.final_error(q_run) < _decay_bound(quaternion, q_run)
        # The start: the same roll and pitch, read back off q.
        np.testing.assert_allclose(q_run.euler[0], e_run.euler[0], atol=1e-15)


@pytest.mark.slow
@pytest.mark.parametrize("rotation", ["exact", "quaternion"])
def test_lqr_in_steady_flight_on_the_aero_preset_recovers(rotation):
    """The issue's check: the flight trim at 10 m/s on the aero preset is tilted, and its
    linearisation is stable under the LQR study's design (spectral radius of Ad - Bd K < 1).
    Flown on the nonlinear model about the moving reference x*(t) = x* + v t, both runs recover
    from the study's upset (relative to the trim attitude) as the linear bound says."""
    from quadgen.model import load_parameters

    params = load_parameters("aero").replace(rotation=rotation)
    result = lqr_hover.run(lqr_hover.LqrConfig(params, velocity=(10.0, 0.0, 0.0)))
    assert abs(result.trim_euler[1]) > math.radians(5) and abs(result.trim_euler[0]) < 1e-9
    assert np.max(np.abs(result.closed_loop_eigenvalues)) < 1
    for r in result.runs:
        assert r.diverged_at is None and result.final_error(r) < _decay_bound(result, r)
        # The run started at the trim attitude plus the upset.
        np.testing.assert_allclose(r.euler[0], np.array(result.trim_euler) + np.radians([15.0, -10.0, 0.0]), atol=1e-12)
    data = result.as_dict()
    assert data["velocity_m_s"] == [10.0, 0.0, 0.0]
    assert "steady flight at v = (10, 0, 0) m/s" in lqr_hover.summary_table(result)


def test_lqr_saturation_saves_a_large_upset(paper_params):
    result = lqr_hover.run(lqr_hover.LqrConfig(paper_params, roll_deg=30, pitch_deg=-20, offset=(3.0, -3.0, 2.0)))
    unclipped, clipped = result.runs
    assert unclipped.diverged_at is not None and np.min(unclipped.u[0]) < 0  # asked for negative speeds
    assert clipped.diverged_at is None and clipped.saturated_steps > 0
    assert result.final_error(clipped) < _decay_bound(result, clipped)


def test_lqr_matches_a_python_control_design(paper_params):
    import control

    from quadgen.codegen.functions import build_functions
    from quadgen.codegen.linearize import linearize
    from quadgen.codegen.trim import solve_hover
    from quadgen.model import build_model

    fns = build_functions(build_model(paper_params))
    lin = linearize(fns, solve_hover(fns), dt=0.01)
    Q, R = np.diag(np.arange(1.0, 13.0)), 1e-3 * np.eye(4)
    K = lqr_hover.design(lin.Ad, lin.Bd, Q, R)
    K_ref, *_ = control.dlqr(lin.Ad, lin.Bd, Q, R)
    np.testing.assert_allclose(K, K_ref, rtol=1e-6, atol=1e-8 * np.max(np.abs(K_ref)))


@pytest.mark.slow
def test_simulate_motor_and_lqr_cli(tmp_path, capsys):
    assert main(["simulate", "motor", "--json", "--out", str(tmp_path), "--step", "0.2"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["step_volts"] == 0.2 and data["figures"]
    assert main(["simulate", "lqr", "--duration", "3", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "spectral radius" in out and "gain K" in out
    assert main(["simulate", "bogus"]) == 2


@pytest.mark.parametrize(
    "argv,fragment",
    [
        (["simulate", "tilt", "--roll", "95"], "must be a number from -89 to 89 deg"),
        (["simulate", "tilt", "--pitch", "nan"], "finite"),
        (["simulate", "motor", "--step", "inf"], "finite"),
        (["simulate", "motor", "--motor", "7"], "--motor 7: must be 1, 2, 3 or 4"),
        (["simulate", "lqr", "--dt", "0"], "> 0"),
        (["trim", "--yaw", "nan"], "finite"),
    ],
)
def test_simulate_bad_options_are_one_line(argv, fragment, tmp_path, capsys):
    assert main([*argv, *(["--out", str(tmp_path)] if argv[0] == "simulate" else [])]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and fragment in err and "Traceback" not in err


# --- guards at the limits of the model ------------------------------------------------------------
def _params_file(tmp_path, config):
    """The default preset with the [model] table of ``config``, as a file."""
    from quadgen.model.presets import preset_path

    text = preset_path().read_text()
    for key, preset in (("rotation", "paper"), ("inputs", "speed"), ("frame", "plus")):
        text = text.replace(f'{key} = "{preset}"', f'{key} = "{config[key]}"', 1)
    text = text.replace("inductance = false", f"inductance = {str(config['inductance']).lower()}", 1)
    path = tmp_path / f"{config_id(config)}.toml"
    path.write_text(text)
    return path


# Short horizons for speed (a smoke test of every study; each study's own tests check its numbers).
SWEEP_OPTIONS = (
    "--json --no-figures --time 1 --duration 2 --horizon 5 --samples 16 --mc-duration 2 --max-speed 3 --speed-step 1.5"
).split()


# The covering configurations (every form, input mode and frame at least once) and the aero
# preset: `simulate all` takes 4 to 5 s per configuration, and each study's own tests sweep the
# forms and modes it depends on, so all 30 would add a minute to the suite for no new path.
@pytest.mark.parametrize(
    "config",
    [
        *sweep(COVERING_CONFIGURATIONS, covering=REPRESENTATIVE_CONFIGURATION),
        pytest.param("aero", marks=pytest.mark.slow),
    ],
    ids=lambda c: c if c == "aero" else config_id(c),
)
def test_simulate_all_in_every_configuration(config, tmp_path, capsys):
    """Every study runs and reports in the covering configurations, and on the aero preset (short
    horizons for speed, ``--no-figures``: each study's figures are tested above).  The paper
    studies match their closed forms in every one: a start state the form cannot fly (q = 0 in
    the quaternion form) would fall freely, far outside CVODES's rtol = atol = 1e-12 over 16 s
    (4.8e-10 m measured; 1e-8 allowed)."""
    path = "aero" if config == "aero" else _params_file(tmp_path, config)
    out = tmp_path / "figures"
    assert main(["simulate", "all", "--params", str(path), "--out", str(out), *SWEEP_OPTIONS]) == 0
    data = json.loads(capsys.readouterr().out)
    assert sorted(data) == ["failure", "flip", "forward", "lqr", "montecarlo", "motor", "mpc", "paper", "tilt"]
    assert max(s["max_error"] for s in data["paper"]["studies"]) < 1e-8
    assert all(r["hold_max_error"] < 1e-9 for r in data["tilt"]["runs"])
    assert data["mpc"]["max_bound_violation"] <= max(data["mpc"]["bound_tolerance"])
    lqr = data["lqr"]
    saturated = lqr["runs"][1]
    assert saturated["diverged_at"] is None and saturated["final_max_error"] is not None
    assert all(lo >= 0 for lo in lqr["u_min"])
    # Without figures: none listed, none drawn, nothing written.
    assert all(study["figures"] == [] for study in data.values())
    assert all(s["figures"] == [] for s in data["paper"]["studies"])
    assert not out.exists()


@pytest.mark.slow
def test_simulate_all_on_an_airframe_runs_what_applies_and_names_the_rest(tmp_path, capsys):
    """The hexacopter: tilt and flip compare with the paper form, the paper's quadrotor only, and
    are named as not run; every other study runs, the failure study recovering."""
    out = tmp_path / "figures"
    assert main(["simulate", "all", "--params", "hexa", "--out", str(out), *SWEEP_OPTIONS]) == 0
    captured = capsys.readouterr()
    data = json.loads(captured.out)
    assert sorted(data) == ["failure", "flip", "forward", "lqr", "montecarlo", "motor", "mpc", "paper", "tilt"]
    for name in ("tilt", "flip"):
        assert "the paper form models the paper's quadrotor only" in data[name]["not_run"]
        assert f"{name}: not run:" in captured.err
    assert data["failure"]["ended"] == "end of the run" and data["lqr"]["runs"][1]["diverged_at"] is None
    assert main(["simulate", "tilt", "--params", "hexa", "--no-figures"]) == 2


def test_simulate_no_figures_text_says_so_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "figures"
    assert main(["simulate", "tilt", "--time", "1", "--no-figures", "--out", str(out)]) == 0
    assert capsys.readouterr().out.rstrip().endswith("figures: none (--no-figures)")
    assert not out.exists()


@pytest.mark.parametrize("inputs,inductance", [("speed", False), ("voltage", False), ("voltage", True)])
def test_lqr_dt_beyond_the_stable_step_is_refused(inputs, inductance, paper_params, tmp_path, capsys):
    from quadgen.codegen.functions import build_functions
    from quadgen.codegen.linearize import linearize
    from quadgen.codegen.trim import solve_hover
    from quadgen.model import build_model

    config = dict(rotation="paper", inputs=inputs, frame="plus", inductance=inductance)
    fns = build_functions(build_model(paper_params.replace(**config)))
    limit = linearize(fns, solve_hover(fns)).max_stable_dt
    if not math.isfinite(limit):  # speed inputs: no stable mode at hover, any step is allowed
        assert inputs == "speed"
        return
    path = _params_file(tmp_path, config)
    assert main(["simulate", "lqr", "--params", str(path), "--dt", f"{1.01 * limit:.6g}", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and f"{limit:.4g} s" in err and "stable RK4 step" in err


def test_lqr_default_step_is_within_the_stable_step(paper_params):
    config = lqr_hover.LqrConfig(paper_params.replace(inputs="voltage", inductance=True), duration=0.1)
    step, n_sub = lqr_hover.integration_step(config, 0.79e-3)
    assert step <= 0.5 * 0.79e-3 and n_sub * step == pytest.approx(config.control_period, rel=1e-15)
    assert lqr_hover.integration_step(lqr_hover.LqrConfig(paper_params), math.inf) == (0.01, 1)


def test_lqr_voltage_messages_name_volts(paper_params, tmp_path):
    """The unclipped law asks for negative volts from a large upset; the report says so in V."""
    result = lqr_hover.run(lqr_hover.LqrConfig(paper_params.replace(inputs="voltage"), duration=1.0))
    unclipped, clipped = result.runs
    text = lqr_hover.summary_table(result)
    assert result.input_unit == "V" and "rad/s" not in text.split("gain K")[1].split("\n", 1)[1]
    assert unclipped.diverged_at is not None and "V;" in text and "negative voltage" in text
    assert clipped.diverged_at is None and np.all(clipped.u <= result.u_max)


def test_motor_step_below_zero_speed_is_refused(paper_params, tmp_path, capsys):
    from quadgen.codegen.trim import steady_voltage

    omega_h = math.sqrt(paper_params["m"] * paper_params["g"] / (4 * paper_params.b))
    hover_volts, _ = steady_voltage(paper_params, omega_h)
    assert main(["simulate", "motor", "--step", "-20", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and f"{-hover_volts:.4g} V" in err and "does not reverse" in err
    assert not any(tmp_path.iterdir())
    # The largest step down is allowed: the rotor coasts to a stop and does not reverse.
    result = motor_step.run(motor_step.MotorStepConfig(paper_params, step_volts=-hover_volts * (1 - 1e-9)))
    assert np.all(result.speed >= 0)


@pytest.mark.parametrize(
    "argv, flag",
    [
        (["simulate", "lqr", "--dt", "1"], "--dt"),
        (["simulate", "montecarlo", "--mc-dt", "1", "--samples", "4"], "--mc-dt"),
    ],
)
def test_an_rk4_step_longer_than_the_control_period_is_refused(argv, flag, tmp_path, capsys):
    """Speed inputs have no stable-step limit at hover, so a step of 1 s passed that check and the
    run silently used the 0.01 s control period instead; it is refused, naming the period."""
    assert main([*argv, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and f"{flag} 1 s: longer than the control period 0.01 s" in err
    assert not any(tmp_path.iterdir())


@pytest.mark.slow
def test_cli_lqr_takes_the_upset_that_the_docs_describe(capsys):
    """--roll, --pitch and --offset set the initial upset: the docs' 30 deg case diverges unclipped
    and recovers clipped, as test_lqr_saturation_saves_a_large_upset finds through the API."""
    argv = ["simulate", "lqr", "--roll", "30", "--pitch", "-20", "--offset", "3", "-3", "2", "--no-figures", "--json"]
    assert main(argv) == 0
    runs = json.loads(capsys.readouterr().out)["runs"]
    assert runs[0]["diverged_at"] is not None and runs[1]["diverged_at"] is None


def test_the_paper_study_names_the_bn12_only_for_the_papers_motor(paper_params):
    """A user's own motor is not labelled the BN12 in the table or the figure legend."""
    from quadgen.sims.paper_studies import motor_name

    assert motor_name(paper_params) == "the BN12"
    assert motor_name(paper_params.replace(R=0.8)) == "the file's motor"
    assert motor_name(paper_params.replace(m=0.7)) == "the BN12"  # the vehicle, not the motor


@pytest.mark.slow
@pytest.mark.parametrize("fmt", ["svg", "pdf"])
def test_a_study_writes_its_trajectories_and_figures_in_the_format_asked(fmt, tmp_path, capsys):
    """Every study writes every array of its result as NAME.npz (it wrote only figures and a JSON
    summary), named by its path in the result, and its figures as --format asks."""
    import numpy as np

    from quadgen.sims import lqr_hover

    out = tmp_path / "lqr"
    assert main(["simulate", "lqr", "--out", str(out), "--format", fmt, "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["figures"] == [str(out / f"lqr_hover.{fmt}")] and (out / f"lqr_hover.{fmt}").stat().st_size > 1000
    arrays = np.load(data["trajectories"])
    assert list(arrays["state_names"][:3]) == ["x", "x_dot", "y"]
    result = lqr_hover.run(lqr_hover.LqrConfig(load_parameters()))
    np.testing.assert_array_equal(arrays["K"], result.K)
    np.testing.assert_array_equal(arrays["runs.1.x"], result.runs[1].x)
    assert not any(k.startswith("config") for k in arrays)
