"""quadgen identify: the log readers, the filters, the estimator against known vehicles
(synthetic logs of quadgen's own model), the coverage of its intervals, and real logs (three
Crazyflie microSD logs and a PX4 ULog)."""

from __future__ import annotations

import json
import math
import struct
import tomllib
import zlib
from pathlib import Path

import numpy as np
import pytest

from quadgen.model.errors import QuadgenError
from quadgen.model.parameters import load_parameters, parse_parameters, preset_path
from quadgen.sims.cli import main
from quadgen.sims.identification import estimate, filters
from quadgen.sims.identification.crazyflie_log import decode
from quadgen.sims.identification.logs import G_STANDARD, read_log
from quadgen.sims.identification.synthetic import (
    Excitation,
    MotionCapture,
    SensorModel,
    csv_text,
    default_full_speed,
    fly,
    synthesize,
)

DATA = Path(__file__).parent / "data"
CRAZYFLIE = DATA / "crazyflie"
ULOG = DATA / "ulog" / "sample_px4_events.ulg"
# The windows of Eschmann et al. (IROS 2024) for these logs: thrust, roll and pitch, yaw.
CRAZYFLIE_WINDOWS = {"log10": [(35, 65)], "log15": [(55, 80)], "log16": [(32, 38), (45, 49)]}
CRAZYFLIE_HOLDOUT = ("log15", (80, 90))
TRUTH_KEYS = ("b", "d", "Ix", "Iy", "tau")


def _truth(p):
    return {"b": p.b, "d": p.d, "Ix": p["Ix"], "Iy": p["Iy"], "Iz": p["Iz"], "tau": p["tau"]}


@pytest.fixture(scope="module")
def vehicle():
    """The Crazyflie preset, the synthetic vehicle of these tests, flown 12 s at 500 Hz."""
    params = load_parameters("crazyflie")
    full = 1.6 * math.sqrt(params["m"] * params["g"] / (4 * params.b))  # hover at a command of 0.63
    return params, full, fly(params, 12.0, 500.0, seed=0, full_speed=full)


@pytest.fixture(scope="module")
def start(vehicle):
    """The base file a user starts from: the truth off by 20-30 % (b, d, inertia) and tau 0.02 s."""
    params, full, _ = vehicle
    return params.replace(
        CT=params["CT"] * 1.2, CP=params["CP"] * 0.8, Ix=params["Ix"] * 1.3, Iy=params["Iy"] * 0.8, tau=0.02
    )


@pytest.fixture(scope="module")
def fitter(vehicle, start):
    _, full, _ = vehicle
    settings = estimate.Settings(full_speed=full)
    return settings, estimate.Vehicle(start, settings)


# --- the Crazyflie decoder and the readers ---------------------------------------------------------
def test_the_crazyflie_decoder_reads_the_records_as_a_plain_struct_layout_does():
    """The decoder against an independent reading: numpy's structured dtype of the record
    (uint16 id, uint64 us, 6 float32, 4 uint32) from the end of the header on."""
    data = (CRAZYFLIE / "log10").read_bytes()
    log = decode(data, "log10")
    assert log.crc_ok and log.trailing_bytes == 0
    event = log.events["fixedFrequency"]
    header_end = data.index(b"motor.m4(I)\x00") + len(b"motor.m4(I)\x00")
    record = np.dtype([("id", "<u2"), ("t", "<u8"), ("f", "<f4", 6), ("m", "<u4", 4)])
    raw = np.frombuffer(data[header_end:-4], dtype=record)
    assert np.all(raw["id"] == 0xFFFF)
    assert np.array_equal(event.timestamp_us, raw["t"])
    names = ["acc.x", "acc.y", "acc.z", "gyro.x", "gyro.y", "gyro.z"]
    assert np.array_equal(np.column_stack([event.variables[n] for n in names]), raw["f"].astype(float))
    assert np.array_equal(np.column_stack([event.variables[f"motor.m{i}"] for i in range(1, 5)]), raw["m"])


def test_a_cut_off_or_foreign_crazyflie_log_is_reported():
    data = (CRAZYFLIE / "log16").read_bytes()
    cut = decode(data[:100_007], "cut")  # a power loss: no CRC, a record cut in two
    assert not cut.crc_ok and cut.trailing_bytes > 0
    assert len(cut.events["fixedFrequency"].timestamp_us) == (100_007 - 131) // 50
    with pytest.raises(QuadgenError, match="not a Crazyflie microSD log"):
        decode(b"\x00" + data[1:], "x")
    v1 = bytes([0xBC]) + struct.pack("<H", 1) + data[3:]
    with pytest.raises(QuadgenError, match="version 1; quadgen reads version 2"):
        decode(v1, "x")
    assert zlib.crc32(data[:-4]) == struct.unpack("<I", data[-4:])[0]


def test_a_crazyflie_log_is_read_in_si_units_and_the_body_frame():
    """Before take-off (motors off, the first second) the accelerometer reads +1 g on z and the
    gyro nothing: g in the sensor's unit is the standard 9.80665 m/s^2, deg/s become rad/s."""
    log = read_log(CRAZYFLIE / "log10", "crazyflie")
    rest = log.t < log.t[0] + 1.0
    assert np.all(log.commands[rest] == 0)
    assert np.mean(log.accel[rest, 2]) == pytest.approx(G_STANDARD, rel=0.01)
    assert np.max(np.abs(np.mean(log.accel[rest, :2], axis=0))) < 0.02 * G_STANDARD
    assert np.max(np.abs(np.mean(log.gyro[rest], axis=0))) < 0.02  # rad/s
    assert log.command_kind == "normalized" and log.commands.max() <= 1.0
    assert log.rate == pytest.approx(1011, rel=0.01)


def _csv(path, rows, header="t,u1,u2,u3,u4,gx,gy,gz,ax,ay,az"):
    path.write_text(header + "\n" + "\n".join(",".join(str(v) for v in r) for r in rows) + "\n")
    return path


@pytest.mark.parametrize(
    ("header", "rows", "message"),
    [
        ("t,u1,u2,u3,u4,gx,gy,ax,ay,az", [[0, 1, 1, 1, 1, 0, 0, 0, 0, 9.8]] * 3, "no column 'gz'"),
        (None, [[0.0] + [0.5] * 10, [0.002] + [0.5] * 10, [0.001] + [0.5] * 10], "does not increase at sample 2"),
        (None, [[0.0] + [0.5] * 10, [0.001, "x"] + [0.5] * 9], "line 3: 'x' is not a number"),
        (None, [[0.0] + [1.5] * 4 + [0.0] * 6, [0.001] + [1.5] * 4 + [0.0] * 6], "outside \\[0, 1\\]"),
    ],
)
def test_a_bad_csv_is_one_line_naming_the_file_and_the_fault(tmp_path, header, rows, message):
    path = _csv(tmp_path / "bad.csv", rows, header or "t,u1,u2,u3,u4,gx,gy,gz,ax,ay,az")
    with pytest.raises(QuadgenError, match=message) as err:
        read_log(path, "csv", "normalized")
    assert str(path) in str(err.value) and "\n" not in str(err.value)


def test_gaps_split_a_log_and_rates_are_put_on_one_time_base(tmp_path):
    t = np.arange(0, 2.0, 0.002)
    t = np.delete(t, np.arange(400, 410))  # a 20 ms gap
    rows = [[ti, 0.5, 0.5, 0.5, 0.5, 0.0, 0.0, math.sin(ti), 0.0, 0.0, 9.8] for ti in t]
    log = read_log(_csv(tmp_path / "gap.csv", rows), "csv", "normalized")
    assert len(log.segments) == 2 and log.segments[0] == (0, 400)
    assert any("1 gaps split the log into 2 segments" in n for n in log.notes)
    assert np.allclose(log.gyro[:, 2], np.sin(log.t), atol=1e-12)


# --- the filters ------------------------------------------------------------------------------------
def test_the_rotor_speed_lag_is_the_exact_solution_also_across_a_gap():
    """A step of the command at 10 ms: Omega = 1 - exp(-(t - 0.01) / tau) with the command held,
    also over a 100 ms gap that the second segment continues."""
    t = np.r_[np.arange(100) * 0.001, 0.2 + np.arange(50) * 0.001]
    c = np.ones((150, 1))
    c[:10] = 0
    y = filters.rotor_speed_lag(c, t, 0.02, [(0, 100), (100, 150)], [False, True])
    exact = np.where(t > 0.01, 1 - np.exp(-(t - 0.01) / 0.02), 0)
    assert np.max(np.abs(y[:, 0] - exact)) < 1e-14


def test_the_derivative_of_the_integral_is_the_derivative_of_the_signal():
    """D (integral omega_dot) = D omega for a smooth omega, to the trapezoid rule's O(dt^2)
    (what makes the two sides of the angular-acceleration residual see one filter)."""
    dt = 0.001
    t = np.arange(0, 2, dt)
    omega = np.column_stack([np.sin(2 * np.pi * 3 * t), np.cos(2 * np.pi * 7 * t)])
    omega_dot = np.column_stack([2 * np.pi * 3 * np.cos(2 * np.pi * 3 * t), -2 * np.pi * 7 * np.sin(2 * np.pi * 7 * t)])
    window = filters.savgol_window(0.04, dt, 3)
    a = filters.smooth(omega, window, 3, [(0, len(t))], dt, deriv=1)
    b = filters.differentiated_integral(omega_dot, window, 3, [(0, len(t))], dt)
    inner = slice(window, -window)
    trapezoid = (2 * np.pi * 7) ** 3 * dt**2 / 12  # |omega'''| dt^2 / 12, the larger sinusoid
    assert np.max(np.abs(a[inner] - b[inner])) < 2 * trapezoid


# --- the estimator on known vehicles -------------------------------------------------------------------
def test_a_synthetic_log_is_identified_to_its_truth(vehicle, start, fitter):
    """The preset flown by quadgen's model with noise, biases, gaps and the lag; the fit starts
    20-30 % off and ends within 4 standard errors, and within 1 % (tau 2 %), of the truth."""
    params, full, flight = vehicle
    settings, veh = fitter
    result = estimate.identify(start, [synthesize(params, seed=3, trajectory=flight)], settings, veh)
    truth = _truth(params)
    for name in TRUTH_KEYS:
        e = result.estimates[name]
        assert abs(e.value - truth[name]) < 4 * e.se, (name, e.value, truth[name], e.se)
        assert e.value == pytest.approx(truth[name], rel=0.02 if name == "tau" else 0.01), name
        assert e.start != pytest.approx(truth[name], rel=0.05), name  # it did move


def test_d_and_iz_together_are_refused_naming_what_separates_them(vehicle, start):
    params, full, flight = vehicle
    with pytest.raises(QuadgenError, match="fixes only d / Iz.*torsion-pendulum.*--inertia-ratio"):
        estimate.identify(
            start, [synthesize(params, trajectory=flight)], estimate.Settings(("d", "Iz"), full_speed=full)
        )


def test_a_log_without_excitation_is_refused_naming_what_is_missing(tmp_path, capsys):
    """A hover with constant commands: nothing moves the yaw equation."""
    t = np.arange(0, 3, 0.002)
    rows = [[ti, 0.6, 0.6, 0.6, 0.6, 0, 0, 0, 0, 0, 9.81] for ti in t]
    path = _csv(tmp_path / "hover.csv", rows)
    code = main(
        [
            "identify",
            "--params",
            "crazyflie",
            "--log",
            str(path),
            "--command",
            "normalized",
            "--estimate",
            "d",
            "--tau",
            "0.05",
        ]
    )
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["quadgen: error: the log does not excite d: its fit needs yaw moments (yaw turns)"]


@pytest.mark.slow
def test_the_inertia_ratio_ties_iz_and_lets_d_be_estimated(vehicle, start, fitter):
    params, full, flight = vehicle
    ratio = params["Iz"] / ((params["Ix"] + params["Iy"]) / 2)
    settings = estimate.Settings(full_speed=full, inertia_ratio=ratio)
    result = estimate.identify(start, [synthesize(params, seed=1, trajectory=flight)], settings)
    iz = result.estimates["Iz"]
    assert iz.derived and iz.value == pytest.approx(
        ratio * (result.estimates["Ix"].value + result.estimates["Iy"].value) / 2
    )
    assert abs(iz.value - params["Iz"]) < 4 * iz.se


def test_the_intervals_shrink_as_one_over_the_square_root_of_the_duration(vehicle, start, fitter):
    """The same log fitted over 2.5 s and over 10 s: every standard error by a factor 2 (within
    the spread of an effective sample size estimated from the residuals, 25 %)."""
    params, full, flight = vehicle
    settings, veh = fitter
    log = synthesize(params, seed=5, trajectory=flight)
    t0 = log.t[0] + 1.0
    short = estimate.identify(start, [estimate.Selection(log, ((t0, t0 + 2.5),))], settings, veh)
    long = estimate.identify(start, [estimate.Selection(log, ((t0, t0 + 10.0),))], settings, veh)
    for name in TRUTH_KEYS:
        assert short.estimates[name].se / long.estimates[name].se == pytest.approx(2.0, rel=0.25), name


def test_the_model_is_evaluated_only_where_the_fitted_samples_filters_read(vehicle, fitter):
    """Two windows of a synthetic log (12 s, a gap between them): predict evaluates the model on
    the fitted runs and half a filter window beside each, not on the whole log, and gives what the
    filters over the whole segments give.  The Savitzky-Golay smoothing of the specific force is
    the same bits (the same sums); the angular acceleration, D of a running integral that starts
    elsewhere, agrees within the rounding of the whole log's integral: per channel, sum |D_j|
    times the cumulative sum's bound n eps sum |v dt| (Higham, Accuracy and Stability, eq. 4.4)."""
    params, full, flight = vehicle
    settings, veh = fitter
    log = synthesize(params, seed=2, trajectory=flight)
    t0 = log.t[0]
    problem = estimate.Problem(
        params, [estimate.Selection(log, ((t0 + 1.0, t0 + 4.0), (t0 + 7.0, t0 + 9.0)))], settings, veh
    )
    half = problem.window // 2
    runs = len(problem.fit_segments)  # of fitted samples: the two windows, split at the log's gaps
    assert len(problem._support) <= int(problem.fit.sum()) + runs * 2 * half < 0.6 * len(problem.t)
    theta = problem.start()
    tau, factor = params["tau"], params["thrust_model_factor"]
    got = problem.predict(theta, tau, factor)

    speeds = problem.rotor_speeds(tau, factor)
    y, _ = problem._imu(problem.x_all, speeds, theta[: problem._map.shape[1]], False)
    order = settings.filter_order
    force = filters.smooth(y[:, :3], problem.window, order, problem.segments, problem.dt)[problem.fit]
    rates = filters.differentiated_integral(y[:, 3:], problem.window, order, problem.segments, problem.dt)
    np.testing.assert_array_equal(got[:, :3], force)
    d_gain = np.sum(np.abs(filters._coefficients(problem.window, order, 1, problem.dt)))
    eps = np.finfo(float).eps
    bound = np.zeros_like(y[:, 3:])
    for a, b in problem.segments:
        bound[a:b] = d_gain * (b - a) * eps * np.sum(np.abs(y[a:b, 3:]) * problem.dt, axis=0)
    assert np.all(np.abs(got[:, 3:] - rates[problem.fit]) <= bound[problem.fit])


@pytest.mark.slow
@pytest.mark.exhaustive  # 30-35 s: in the exhaustive lane (.ci/run), not in the whole suite
@pytest.mark.xdist_group("identification-coverage")  # on its own: the other worker takes the module
def test_the_95_percent_intervals_hold_the_truth_95_percent_of_the_time(vehicle, start, fitter):
    """200 seeded noise realisations of one flight (gyro noise 0.005 rad/s, accelerometer noise
    0.3 m/s^2 and offsets on x and y, two gaps): the truth inside each 95 % interval in 95 % of
    the runs, within the binomial bound (three standard deviations of a Binomial(200, 0.95):
    +-4.6 %).  The mean standardised error is zero within its three standard errors: the
    estimator is unbiased at this gyro noise, the differentiated gyro's noise included."""
    params, full, flight = vehicle
    settings, veh = fitter
    truth = _truth(params)
    runs = 200
    short = (flight[0][:2500], flight[1][:2500], flight[2][:2500], flight[3][:2500])  # 5 s
    sensors = SensorModel(gyro_bias=(0.0, 0.0, 0.0))
    z = {n: [] for n in TRUTH_KEYS}
    for seed in range(runs):
        result = estimate.identify(
            start, [synthesize(params, seed=seed, trajectory=short, sensors=sensors)], settings, veh
        )
        for name in TRUTH_KEYS:
            e = result.estimates[name]
            z[name].append((e.value - truth[name]) / e.se)
    bound = 3 * math.sqrt(0.95 * 0.05 / runs)
    for name in TRUTH_KEYS:
        zs = np.array(z[name])
        inside = np.mean(np.abs(zs) <= estimate.Z95)
        assert abs(inside - 0.95) <= bound, (name, inside)
        assert abs(zs.mean()) <= 3 / math.sqrt(runs) * max(zs.std(), 1.0), (name, zs.mean())


@pytest.mark.slow
def test_the_filter_window_does_not_bias_tau(vehicle, start, fitter):
    """Zero phase: a window 2.5 times longer (100 ms, longer than tau itself) gives the same
    tau within the two fits' standard errors; a causal filter of that length would shift it by
    about half its length."""
    params, full, flight = vehicle
    settings, veh = fitter
    log = synthesize(params, seed=2, trajectory=flight)
    base = estimate.identify(start, [log], settings, veh).estimates["tau"]
    wide = estimate.identify(start, [log], estimate.Settings(full_speed=full, filter_window=0.1)).estimates["tau"]
    assert abs(wide.value - params["tau"]) < 4 * wide.se
    assert abs(wide.value - base.value) < 4 * math.hypot(wide.se, base.se)
    assert abs(wide.value - params["tau"]) < 0.1 * 0.05  # far below half the window


@pytest.mark.slow
def test_the_motor_stand_in_does_not_change_the_estimates(vehicle, fitter):
    """With --full-speed given and tau estimated, identification reads nothing of [motor]."""
    params, full, flight = vehicle
    settings, veh = fitter
    log = synthesize(params, seed=4, trajectory=flight)
    a = estimate.identify(params, [log], settings)
    other = params.replace(R=params["R"] * 2, Ke=params["Ke"] * 0.9, Kt=params["Kt"] * 0.9, V_nom=5.0)
    b = estimate.identify(other, [log], settings)
    for name in TRUTH_KEYS:
        assert a.estimates[name].value == pytest.approx(b.estimates[name].value, rel=1e-9), name


# --- the thrust curve of normalised commands (PX4's THR_MDL_FAC) -----------------------------------------
THRUST_CURVE_TRUTH = 0.6  # about a Crazyflie's (docs/how-to/identify.md)


@pytest.fixture(scope="module")
def curved_vehicle():
    """The Crazyflie preset with the thrust f u^2 + (1 - f) u of its commands, f = 0.6, flown 8 s."""
    params = load_parameters("crazyflie").replace(thrust_model_factor=THRUST_CURVE_TRUTH)
    full = 1.6 * math.sqrt(params["m"] * params["g"] / (4 * params.b))
    return params, full, fly(params, 8.0, 500.0, seed=0, full_speed=full)


@pytest.mark.slow
def test_the_thrust_model_factor_is_identified_and_without_it_b_is_biased(curved_vehicle, start):
    """Started from f = 1 (a thrust quadratic in the command), the fit of f recovers 0.6 with the
    other coefficients, each within 4 standard errors; the same log fitted with f held at 1 puts
    b far off (the curve's slope and value at hover need both) and fits the thrust channel worse."""
    params, full, flight = curved_vehicle
    log = synthesize(params, seed=3, trajectory=flight)
    truth = {**_truth(params), "thrust_model_factor": THRUST_CURVE_TRUTH}
    names = (*estimate.DEFAULT_ESTIMATE, "thrust_model_factor")
    assert start["thrust_model_factor"] == 1.0
    fitted = estimate.identify(start, [log], estimate.Settings(names, full_speed=full))
    for name in names:
        e = fitted.estimates[name]
        assert abs(e.value - truth[name]) < 4 * e.se, (name, e.value, truth[name], e.se)
    assert fitted.estimates["thrust_model_factor"].unit == ""
    held = estimate.identify(start, [log], estimate.Settings(full_speed=full))
    assert abs(held.estimates["b"].value - truth["b"]) > 20 * held.estimates["b"].se
    f_z = lambda r: next(c for c in r.channels if c.name == "f_z").rmse  # noqa: E731
    assert f_z(held) > 1.5 * f_z(fitted)


def test_a_thrust_steeper_than_quadratic_is_refused_as_outside_the_model(vehicle, start):
    """Commands u' = u^(1/1.25) of a quadratic-thrust flight: the thrust is u'^2.5, convex beyond
    any f in [0, 1], so the estimate of f lands above 1 and is refused in one line."""
    params, full, flight = vehicle
    steeper = (flight[0], flight[1] ** (1 / 1.25), *flight[2:])
    names = (*estimate.DEFAULT_ESTIMATE, "thrust_model_factor")
    with pytest.raises(QuadgenError, match=r"thrust_model_factor = 1\.\d+ \+- .*outside \[0, 1\]") as info:
        estimate.identify(
            start, [synthesize(params, seed=3, trajectory=steeper)], estimate.Settings(names, full_speed=full)
        )
    assert "\n" not in str(info.value)


def test_the_thrust_model_factor_needs_normalised_commands(tmp_path, capsys):
    t = np.arange(0, 3, 0.002)
    rows = [[ti, 400 + 50 * math.sin(9 * ti), 400, 400, 400, 0, 0, 0, 0, 0, 9.81] for ti in t]
    path = _csv(tmp_path / "speeds.csv", rows)
    argv = ["identify", "--params", "crazyflie", "--log", str(path), "--command", "speed"]
    assert main([*argv, "--estimate", "b,thrust_model_factor", "--tau", "0.05"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--estimate thrust_model_factor: it shapes normalised commands" in err[0]


@pytest.mark.slow
def test_identify_writes_the_thrust_model_factor_and_the_file_builds_as_motor_commands(tmp_path, capsys):
    """The command line end to end: a synthetic log of f = 0.6, identified with f; the file has
    [motor] thrust_model_factor with its interval in the comment, and built with motor_command
    inputs its hover commands hold the identified thrust: 4 k_T (f u^2 + (1 - f) u) = m g."""
    base = tmp_path / "curved.toml"
    base.write_text(
        preset_path("crazyflie").read_text().replace("[motor]", f"[motor]\nthrust_model_factor = {THRUST_CURVE_TRUTH}")
    )
    log = tmp_path / "flight.csv"
    assert main(["identify", "--params", str(base), "--synthesize", str(log), "--duration", "6", "--rate", "400"]) == 0
    capsys.readouterr()
    out = tmp_path / "ident"
    argv = ["identify", "--params", "crazyflie", "--log", str(log), "--command", "normalized", "--window", "1.5:6"]
    estimate_names = "b,d,Ix,Iy,tau,thrust_model_factor"
    assert main([*argv, "--estimate", estimate_names, "--full-speed", "2500", "--out", str(out), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    f = report["estimates"]["thrust_model_factor"]
    assert f["ci95"][0] < THRUST_CURVE_TRUTH < f["ci95"][1] or pytest.fail(f)
    # the report's correlation keeps a long name apart from its neighbours (it read "tauthrust_model_factor")
    header, *rows = (out / "identification.txt").read_text().split("correlation:\n", 1)[1].split("\n\n")[0].splitlines()
    names = report["correlation"]["names"]
    assert "thrust_model_factor" in names and header.split() == names
    assert [row.split()[0] for row in rows] == names and all(len(row.split()) == len(names) + 1 for row in rows)
    text = (out / "identified.toml").read_text()
    assert "thrust_model_factor = " in text and "full_speed = 2500" in text and "f = " in text
    identified = parse_parameters(tomllib.loads(text), "identified")
    assert identified["thrust_model_factor"] == pytest.approx(f["value"], rel=1e-12)
    assert identified["full_speed"] == 2500.0
    from quadgen.codegen.functions import build_functions
    from quadgen.codegen.trim import solve_hover
    from quadgen.model import build_model

    commands = identified.replace(inputs="motor_command")
    u = solve_hover(build_functions(build_model(commands))).u[0]
    k_t = identified.b * 2500.0**2
    thrust = 4 * k_t * (f["value"] * u**2 + (1 - f["value"]) * u)
    assert thrust == pytest.approx(identified["m"] * identified["g"], rel=1e-10)


# --- the command -----------------------------------------------------------------------------------------
@pytest.mark.slow
def test_identify_writes_a_file_that_loads_with_its_provenance(tmp_path, capsys):
    """synthesize, then identify with --out: the identified file loads, names the log and its
    sha256, has the estimates in place, and the JSON report has every estimate with its interval."""
    log = tmp_path / "flight.csv"
    assert (
        main(["identify", "--params", "crazyflie", "--synthesize", str(log), "--duration", "6", "--rate", "400"]) == 0
    )
    assert f"Omega_full = {default_full_speed(load_parameters('crazyflie')):g} rad/s" in capsys.readouterr().out
    out = tmp_path / "ident"
    argv = ["identify", "--params", "crazyflie", "--log", str(log), "--command", "normalized"]
    assert main([*argv, "--window", "1.5:6", "--out", str(out), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    text = (out / "identified.toml").read_text()
    identified = parse_parameters(tomllib.loads(text), "identified")
    assert report["logs"][0]["sha256"] in text and "1.5-6 s" in text
    assert identified.b == pytest.approx(report["estimates"]["b"]["value"], rel=1e-12)
    assert identified["tau"] == pytest.approx(report["estimates"]["tau"]["value"], rel=1e-12)
    # the speed of a full command the fit used, written, not left to be computed from the new d
    assert (
        identified["full_speed"] == report["settings"]["full_speed_rad_s"] and "full_speed" not in identified.computed
    )
    for name in TRUTH_KEYS:
        lo, hi = report["estimates"][name]["ci95"]
        assert lo < report["estimates"][name]["value"] < hi
    assert {p.name for p in out.iterdir()} >= {"identified.toml", "identification.json", "identify_fit.png"}


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--window", "100:120"], "outside flight.csv, which runs from"),
        (["--estimate", "b,mass"], "--estimate mass: one of"),
        (["--format", "bin"], "argument --format: invalid choice"),
        (["--window", "3:1"], "needs finite T0 < T1"),
        (
            ["--estimate", "b,c_Dx"],
            "--estimate c_Dx: the file has no [aero] terms, so its model has no c_Dx; add to the file an [aero] "
            "table with a non-zero starting value (e.g. c_Dx = 0.01)",
        ),
    ],
)
def test_bad_identify_input_is_one_line_and_exit_2(tmp_path, capsys, extra, message):
    log = tmp_path / "flight.csv"
    assert (
        main(["identify", "--params", "crazyflie", "--synthesize", str(log), "--duration", "3", "--rate", "200"]) == 0
    )
    capsys.readouterr()
    argv = ["identify", "--params", "crazyflie", "--log", str(log), "--command", "normalized", *extra]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message.replace("\\", "") in err[0] or pytest.fail(err)


def test_a_window_before_any_log_is_refused(capsys):
    assert main(["identify", "--window", "1:2"]) == 2
    assert "comes before any --log" in capsys.readouterr().err


# --- real logs -------------------------------------------------------------------------------------------
def _crazyflie_argv() -> list[str]:
    """identify of the three Crazyflie logs in their windows, log15's last 10 s held out; the
    preset's Omega_max at V_nom, the default --full-speed, is Foerster's speed at full command,
    and Iz is tied by Foerster's Iz / ((Ix + Iy) / 2) = 1.761."""
    argv = ["identify", "--params", "crazyflie", "--format", "crazyflie", "--inertia-ratio", "1.761"]
    for name, windows in CRAZYFLIE_WINDOWS.items():
        argv += ["--log", str(CRAZYFLIE / name)]
        for a, b in windows:
            argv += ["--window", f"{a}:{b}"]
        if name == CRAZYFLIE_HOLDOUT[0]:
            argv += ["--holdout", "{}:{}".format(*CRAZYFLIE_HOLDOUT[1])]
    return argv


@pytest.fixture(scope="module")
def crazyflie_result(tmp_path_factory):
    """The three Crazyflie logs of Eschmann et al. fitted in their windows, log15's last 10 s held out."""
    out = tmp_path_factory.mktemp("crazyflie")
    assert main([*_crazyflie_argv(), "--out", str(out), "--no-figures"]) == 0
    return json.loads((out / "identification.json").read_text()), out


@pytest.fixture(scope="module")
def crazyflie_curve_result(tmp_path_factory):
    """The same fit with the thrust curve's f of PX4's thrust model estimated too."""
    out = tmp_path_factory.mktemp("crazyflie-curve")
    argv = [*_crazyflie_argv(), "--estimate", "b,d,Ix,Iy,tau,thrust_model_factor", "--out", str(out), "--no-figures"]
    assert main(argv) == 0
    return json.loads((out / "identification.json").read_text()), out


# Foerster 2015's thrust-stand polynomial of one rotor, T = 2.130295e-11 pwm^2 + 1.032633e-6 pwm
# + 5.484560e-4 N, pwm = 65535 u: its u^2 and u terms at u = 1 are 0.09149 and 0.06767 N, so
# PX4's f = 0.09149 / (0.09149 + 0.06767) (the constant, 0.3 % of the full thrust, left out).
FOERSTER_THRUST_CURVE = 2.130295e-11 * 65535**2 / (2.130295e-11 * 65535**2 + 1.032633e-6 * 65535)


@pytest.mark.slow
def test_the_crazyflie_thrust_curve_is_foersters_within_its_interval(crazyflie_result, crazyflie_curve_result):
    """f's 95 % interval holds Foerster's 0.575 (a thrust stand, not these logs), the held-out
    window's thrust channel is fitted better than with f = 1, and the README and the identify
    page say so in these numbers."""
    report, _ = crazyflie_curve_result
    f = report["estimates"]["thrust_model_factor"]
    assert FOERSTER_THRUST_CURVE == pytest.approx(0.5748, abs=1e-4)
    assert f["ci95"][0] < FOERSTER_THRUST_CURVE < f["ci95"][1]
    quadratic = crazyflie_result[0]["holdout"]["identified"]["f_z"]
    curved = report["holdout"]["identified"]["f_z"]
    assert curved < quadratic
    root = Path(__file__).resolve().parents[1]
    readme, page = (root / "README.md").read_text(), (root / "docs" / "how-to" / "identify.md").read_text()

    def shown(entry, scale, digits):
        lo, hi = entry["ci95"]
        return f"{entry['value'] * scale:.{digits}f} [{lo * scale:.{digits}f}, {hi * scale:.{digits}f}]"

    est = report["estimates"]
    for text in (readme, page):
        assert f"f = {shown(f, 1, 2)}" in text
        assert f"f_z RMSE {quadratic:.2f} -> {curved:.2f} m/s^2" in text
    assert f"Ix, Iy {shown(est['Ix'], 1e5, 2)}, {shown(est['Iy'], 1e5, 2)}" in page
    assert f"k_T {shown(report['normalized_commands']['k_T'], 1, 3)} N" in page
    k_t_quadratic = crazyflie_result[0]["normalized_commands"]["k_T"]["value"]
    assert f"({k_t_quadratic:.3f} with f = 1)" in page
    correlation = report["correlation"]
    i, j = correlation["names"].index("b"), correlation["names"].index("thrust_model_factor")
    assert f"f ({correlation['matrix'][i][j]:.2f})" in page


@pytest.mark.slow
def test_the_crazyflie_logs_give_every_coefficient_with_an_interval(crazyflie_result):
    """k_T, k_Q, Ix, Iy, Iz and tau, each with an interval that excludes 0; k_T beside the
    published values: Foerster's 0.1597 N at full command (thrust stand) and Eschmann et al.'s
    0.150 N, whose notebook scales acc.z by 9.18 instead of 9.81 (0.150 * 9.81 / 9.18 = 0.160 N)."""
    report, _ = crazyflie_result
    est, per_rotor = report["estimates"], report["normalized_commands"]
    for name in ("b", "d", "Ix", "Iy", "Iz", "tau"):
        lo, hi = est[name]["ci95"]
        assert 0 < lo < est[name]["value"] < hi, name
    k_t = per_rotor["k_T"]["value"]
    assert k_t == pytest.approx(0.1597, rel=0.05)
    assert k_t == pytest.approx(0.150 * 9.81 / 9.18, rel=0.05)
    assert 0.002 < per_rotor["k_Q/k_T"]["value"] < 0.008  # m: Foerster 0.0060, Eschmann 0.0045
    assert 0.03 < est["tau"]["value"] < 0.1  # s: Eschmann 0.072


@pytest.mark.slow
def test_no_figures_writes_out_without_figures(crazyflie_result):
    """--no-figures (the fixture's): the identified file and the reports, no figure; the one with
    figures is test_identify_writes_a_file_that_loads_with_its_provenance."""
    _, out = crazyflie_result
    assert {p.name for p in out.iterdir()} == {"identified.toml", "identification.json", "identification.txt"}


@pytest.mark.slow
def test_the_identified_crazyflie_replays_a_held_out_window_better_and_builds(crazyflie_result, tmp_path):
    """log15 80-90 s, not fitted: the identified file predicts the angular acceleration and the
    specific force closer than the preset it started from, and quadgen build takes the file."""
    report, out = crazyflie_result
    held = report["holdout"]
    assert held["samples"] > 5000
    for channel in ("f_z", "omega_dot_x", "omega_dot_y", "omega_dot_z"):
        assert held["identified"][channel] < held["base"][channel], channel
    assert main(["build", "--params", str(out / "identified.toml"), "--out", str(tmp_path / "build")]) == 0


@pytest.mark.slow
def test_a_px4_ulog_is_read_in_flu_and_its_hover_gives_the_thrust_balance(tmp_path, capsys):
    """pyulog's SITL flight (tests/data/ulog/SOURCE.md): sensor_combined at 250 Hz, the 10 Hz
    commands held; in the hover the specific force is +g on z (FRD turned into FLU).  The
    vehicle's geometry comes from the log itself (quadgen import px4 of the .ulg: its CA_ROTOR*
    parameters); its mass, 0.8 kg, cancels below.  The thrust coefficient fitted with tau fixed
    holds, within its 95 % interval, the hover balance m mean(f_z) / mean(sum u^2), the closed
    form of the force equation alone."""
    log = read_log(ULOG, "ulog")
    assert log.rate == pytest.approx(250, rel=0.02)
    assert any("resampled onto the gyro's" in n and "commands at 10.0 Hz" in n for n in log.notes)
    # actuator_motors is PX4's relative thrust; this SITL log flies PX4's default THR_MDL_FAC 0: x = control
    assert any("actuator_motors (relative thrust) through THR_MDL_FAC = 0" in n for n in log.notes)
    hover = (log.t > 20) & (log.t < 26)
    assert np.mean(log.accel[hover, 2]) == pytest.approx(9.8, rel=0.03)
    base = tmp_path / "iris.toml"
    assert main(["import", "px4", str(ULOG), "--base", "paper", "--out", str(base)]) == 0
    params = load_parameters(base).replace(m=0.8)
    assert params.n_rotors == 4 and params.geometry[0].position[1] == pytest.approx(-0.245, rel=1e-6)  # FRD y 0.245
    settings = estimate.Settings(("b",), full_speed=1.0, tau=0.02)
    selection = estimate.Selection(log, ((18.0, 27.0),))
    result = estimate.identify(params, [selection], settings)
    problem = estimate.Problem(params, [selection], settings)
    regressor = np.sum(problem.rotor_speeds(settings.tau, params["thrust_model_factor"])[problem.fit] ** 2, axis=1)
    closed = 0.8 * np.mean(problem.measured[:, 2]) / np.mean(regressor)
    lo, hi = result.estimates["b"].interval
    assert lo < closed < hi, (lo, closed, hi)


def test_the_extras_table_names_pyulog():
    from quadgen.model.extras import EXTRA_OF

    assert EXTRA_OF["pyulog"] == ("ulog", "pyulog")


@pytest.mark.slow
def test_the_readme_table_is_the_identification_of_the_crazyflie_logs(crazyflie_result):
    """The README's numbers are this run's, rounded as printed there."""
    report, _ = crazyflie_result
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    row = {
        line.split("|")[1].strip(): line.split("|")[2].strip() for line in readme.splitlines() if line.startswith("| ")
    }
    est, per_rotor = report["estimates"], report["normalized_commands"]

    def shown(entry, scale, digits):
        lo, hi = entry["ci95"]
        return f"{entry['value'] * scale:.{digits}f} [{lo * scale:.{digits}f}, {hi * scale:.{digits}f}]"

    assert row["k_T [N]"] == shown(per_rotor["k_T"], 1, 3)
    assert row["k_Q / k_T [mm]"] == shown(per_rotor["k_Q/k_T"], 1e3, 1)
    assert row["Ix, Iy [1e-5 kg m^2]"] == f"{shown(est['Ix'], 1e5, 2)}, {shown(est['Iy'], 1e5, 2)}"
    assert row["tau [ms]"] == shown(est["tau"], 1e3, 0)
    held = report["holdout"]
    assert f"omega_dot_x RMSE {held['base']['omega_dot_x']:.1f} -> {held['identified']['omega_dot_x']:.1f}" in readme


def test_the_monte_carlo_draws_the_identified_vehicle_from_its_covariance(tmp_path):
    """--from-identification: the identified parameters are drawn jointly normal with the
    identification's mean and covariance (the sample mean and covariance of 4000 draws within
    their sampling error), an Iz tied by the inertia ratio follows Ix and Iy, and the other
    parameters keep their --spread."""
    from quadgen.sims.montecarlo import Identified

    names = ("Ix", "Iy", "Iz", "b", "d", "m", "tau")
    cov = np.array([[4.0, 1.0, 0.0, 0.2], [1.0, 9.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.5], [0.2, 0.0, 0.5, 2.0]]) * 1e-4
    doc = {
        "settings": {"inertia_ratio": 1.8},
        "estimates": {
            "b": {"value": 2.0},
            "Ix": {"value": 1.0},
            "Iy": {"value": 1.2},
            "tau": {"value": 0.05},
            "Iz": {"value": 1.98, "derived": True},
        },
        "covariance": {"names": ["b", "Ix", "Iy", "tau"], "matrix": cov.tolist()},
    }
    path = tmp_path / "identification.json"
    path.write_text(json.dumps(doc))
    ident = Identified.read(str(path), names)
    assert [names[i] for i in ident.indices] == ["b", "Ix", "Iy", "tau"] and ident.tied_iz == (2, 0, 1, 1.8)
    rng = np.random.default_rng(7)
    base = np.arange(1.0, 8.0)
    draws = np.array([ident.draw(base, rng) for _ in range(4000)])
    picked = draws[:, list(ident.indices)]
    se = np.sqrt(np.diag(cov) / 4000)
    assert np.all(np.abs(picked.mean(axis=0) - ident.mean) < 4 * se)
    assert np.allclose(
        np.cov(picked.T), cov, atol=4 * np.sqrt(2 / 4000) * np.sqrt(np.outer(np.diag(cov), np.diag(cov)))
    )
    assert np.allclose(draws[:, 2], 1.8 * (draws[:, 0] + draws[:, 1]) / 2)
    assert np.all(draws[:, [4, 5]] == base[[4, 5]])  # d and m: not identified, left to --spread


@pytest.mark.slow
def test_simulate_montecarlo_from_the_crazyflie_identification(crazyflie_result, capsys):
    _, out = crazyflie_result
    argv = ["simulate", "montecarlo", "--params", str(out / "identified.toml"), "--samples", "4", "--executor", "local"]
    argv += ["--from-identification", str(out / "identification.json"), "--json", "--out", str(out / "mc")]
    assert main(argv) == 0
    summary = json.loads(capsys.readouterr().out)
    drawn = summary["from_identification"]
    assert drawn["parameters"] == ["b", "d", "Ix", "Iy", "tau"]
    assert summary["spread"]["Ix"] == 0 and summary["spread"]["m"] == 0.2


@pytest.mark.slow
def test_each_rotor_own_thrust_coefficient_is_identified_and_written_to_its_table(vehicle, start, tmp_path):
    """--estimate b_1..b_4: each rotor's own b (a parameter of f once its table holds it) to its
    truth within 4 standard errors; the identified file carries them in the rotor tables."""
    from quadgen.model.presets import preset_path
    from quadgen.sims.identification.parameter_file import identified_file

    params, full, flight = vehicle
    names = ("b_1", "b_2", "b_3", "b_4", "d", "Ix", "Iy", "tau")
    result = estimate.identify(
        start, [synthesize(params, seed=6, trajectory=flight)], estimate.Settings(names, full_speed=full)
    )
    for i in range(1, 5):
        e = result.estimates[f"b_{i}"]
        assert abs(e.value - params.b) < 4 * e.se, (i, e.value, params.b, e.se)
    text = identified_file(result, preset_path("crazyflie").read_text(), "preset:crazyflie", ["a synthetic log"])
    written = parse_parameters(tomllib.loads(text), "identified")
    assert [c.b for c in written.rotor_coefficients] == pytest.approx(
        [result.estimates[f"b_{i}"].value for i in range(1, 5)], rel=1e-12
    )


def test_samples_with_every_motor_off_are_not_fitted(vehicle, start, fitter):
    """A log that ends on the ground: the motors cut after the flight, 1 s at rest with the
    accelerometer at +g.  Those samples are left out and said so, and the flight before them is
    identified as without them.  (Motors off in free fall, the Crazyflie log10's drops, stay.)"""
    params, full, flight = vehicle
    settings, veh = fitter
    t, commands, rates, force = flight
    ground = int(round(1.0 / (t[1] - t[0])))
    settle = int(round(estimate.SETTLE / (t[1] - t[0])))  # the rotors' run-down is not yet the ground
    after = t[-1] + (t[1] - t[0]) * np.arange(1, ground + 1)
    landed = (
        np.concatenate([t, after]),
        np.vstack([commands, np.zeros((ground, 4))]),
        np.vstack([rates, np.zeros((ground, 3))]),
        np.vstack([force, np.tile([0.0, 0.0, params["g"]], (ground, 1))]),
    )
    result = estimate.identify(start, [synthesize(params, seed=8, trajectory=landed, gaps=0)], settings, veh)
    assert result.notes == [
        f"{ground - settle} samples with every motor off and the vehicle held up (on the ground) are not fitted; "
        "choose windows of free flight"
    ]
    for name in TRUTH_KEYS:
        e = result.estimates[name]
        assert abs(e.value - _truth(params)[name]) < 4 * e.se, name


# --- the drag coefficients ([aero]) ----------------------------------------------------------------------
# The Crazyflie with drag of its published order: k_d, k_z as Foerster's rotor drag (ETH 2015,
# about 9.2e-7 and 1.0e-6 N/((m/s)(rad/s))), parasitic drag 0.5 rho Cd A of a few cm^2 of frame,
# flapping k_d times a hub height of about 5 mm, translational lift a few per cent of a rotor's
# hover thrust at 5 m/s.
AERO_TRUTH = {"c_Dx": 2e-3, "c_Dy": 2.5e-3, "c_Dz": 5e-3, "k_d": 9.2e-7, "k_z": 1.0e-6, "k_flap": 5e-9, "k_h": 8e-5}
# a velocity set-point multisine: the flight of aero_vehicle has 1.9, 1.6, 0.6 m/s rms on x, y, z, 3.9 m/s at most
AERO_SPEED = Excitation(speed_amplitude=(12.0, 12.0, 3.0))


def _aero_table(values) -> str:
    return "\n[aero]\n" + "".join(f"{k} = {v!r}\n" for k, v in values.items())


@pytest.fixture(scope="module")
def aero_vehicle(vehicle):
    """The Crazyflie with AERO_TRUTH flown 10 s at 300 Hz about the room (AERO_SPEED), with the
    states a motion-capture system logs."""
    params, full, _ = vehicle
    truth = params.replace(**AERO_TRUTH)
    return truth, full, fly(truth, 10.0, 300.0, seed=0, full_speed=full, excitation=AERO_SPEED, motion=True)


@pytest.mark.slow
def test_the_drag_coefficients_are_identified_where_the_log_has_velocity(aero_vehicle, start, tmp_path):
    """b, d, Ix, Iy, tau and every [aero] coefficient together, from a start 50 % off, with the
    accelerometer offsets fitted (an offset on x or y otherwise leaks into the drag, whose
    regressors have a mean where the mean airspeed is not zero).  Each estimate within 4 standard
    errors of the truth: 12 intervals of a correct covariance all hold 4 standard errors but for a
    chance of 12 * 6.3e-5 < 1e-3.  Measured (seed 3): |z| <= 1.35 (over seeds 3, 10-16: <= 2.6); the
    standard errors relative to the estimates 0.03 (c_Dx, c_Dy, k_d), 0.016 (c_Dz), 0.01 (k_z),
    0.005 (k_flap), 0.14 (k_h, translational lift, the weakest: its v^2 shares the z channel with
    the thrust; 0.10-0.15 over those seeds).  The
    identified file carries the estimates in its [aero] table with their provenance."""
    from quadgen.model.presets import preset_path
    from quadgen.sims.identification.parameter_file import identified_file

    truth_params, full, flight = aero_vehicle
    begin = {k: 1.5 * v for k, v in AERO_TRUTH.items()}
    base = start.replace(**begin)
    names = ("b", "d", "Ix", "Iy", "tau", *AERO_TRUTH)
    settings = estimate.Settings(names, full_speed=full, accel_bias=True)
    log = synthesize(truth_params, seed=3, trajectory=flight, motion_capture=MotionCapture())
    result = estimate.identify(base, [log], settings)
    truth = {**_truth(truth_params), **AERO_TRUTH}
    for name in names:
        e = result.estimates[name]
        assert abs(e.value - truth[name]) < 4 * e.se, (name, e.value, truth[name], e.se)
    for name in AERO_TRUTH:
        assert result.estimates[name].se < (0.2 if name == "k_h" else 0.05) * result.estimates[name].value, name
    base_text = preset_path("crazyflie").read_text() + _aero_table(begin)
    text = identified_file(result, base_text, "a base file", ["a synthetic log"])
    written = parse_parameters(tomllib.loads(text), "identified")
    for name in AERO_TRUTH:
        assert written[name] == pytest.approx(result.estimates[name].value, rel=1e-12), name
        line = next(ln for ln in text.splitlines() if ln.startswith(f"{name} = "))
        assert "identified:" in line and f"the base file's {begin[name]:.6g}" in line, line


@pytest.mark.slow
def test_identify_and_build_a_vehicle_with_drag_from_the_command_line(tmp_path, capsys):
    """--synthesize --speed writes the motion-capture columns; identify --estimate with the drag
    coefficients (k_z, c_Dz from 0: the file has other terms) writes them into [aero], the report
    and the JSON have them, and quadgen build takes the identified file."""
    from quadgen.model.presets import preset_path

    cf = preset_path("crazyflie").read_text()
    truth, base = tmp_path / "truth.toml", tmp_path / "base.toml"
    drag = {k: v for k, v in AERO_TRUTH.items() if k not in ("k_flap", "k_h")}  # the truth: what is estimated
    truth.write_text(cf + _aero_table(drag))
    base.write_text(cf + _aero_table({"c_Dx": 0.01, "c_Dy": 0.01, "k_d": 1e-6}))  # k_z etc. start from 0
    log = tmp_path / "flight.csv"
    argv = ["identify", "--params", str(truth), "--synthesize", str(log), "--duration", "10", "--rate", "300"]
    assert main([*argv, "--speed", "12"]) == 0
    assert "motion capture" in capsys.readouterr().out
    assert log.read_text().splitlines()[0].endswith("ax,ay,az,qw,qx,qy,qz,x,y,z,vx,vy,vz")
    out = tmp_path / "ident"
    names = "b,d,Ix,Iy,tau,c_Dx,c_Dy,c_Dz,k_d,k_z"
    argv = ["identify", "--params", str(base), "--log", str(log), "--command", "normalized", "--accel-bias"]
    assert main([*argv, "--estimate", names, "--out", str(out), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    identified = load_parameters(str(out / "identified.toml"))
    for name in ("c_Dx", "c_Dy", "c_Dz", "k_d", "k_z"):
        e = report["estimates"][name]
        assert identified[name] == pytest.approx(e["value"], rel=1e-12), name
        assert abs(e["value"] - AERO_TRUTH[name]) < 4 * e["se"], (name, e)
        assert e["unit"] == estimate.UNITS[name]
    assert identified["k_h"] == 0.0 and identified["k_flap"] == 0.0  # not estimated: the base file's
    assert "k_d" in (out / "identification.txt").read_text()
    assert main(["build", "--params", str(out / "identified.toml"), "--out", str(tmp_path / "build")]) == 0


def test_drag_coefficients_need_a_log_with_velocity_and_attitude(tmp_path, capsys):
    """A file with [aero] terms and a log without the motion-capture columns: one line naming them."""
    from quadgen.model.presets import preset_path

    log = tmp_path / "flight.csv"
    assert (
        main(["identify", "--params", "crazyflie", "--synthesize", str(log), "--duration", "3", "--rate", "200"]) == 0
    )
    base = tmp_path / "base.toml"
    base.write_text(preset_path("crazyflie").read_text() + _aero_table({"c_Dx": 0.01}))
    capsys.readouterr()
    argv = ["identify", "--params", str(base), "--log", str(log), "--command", "normalized", "--estimate", "c_Dx"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [
        "quadgen: error: the vehicle has [aero] terms, which need the velocity and attitude: the log has no vx, vy, "
        "vz or qw..qz"
    ]


def test_a_log_without_airspeed_does_not_excite_the_drag(tmp_path, capsys):
    """A hover with constant commands, standing still (velocity 0, level): c_Dx is refused,
    naming the flight it needs."""
    from quadgen.model.presets import preset_path

    t = np.arange(0, 3, 0.002)
    rows = [[ti, 0.6, 0.6, 0.6, 0.6, 0, 0, 0, 0, 0, 9.81, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0] for ti in t]
    path = _csv(tmp_path / "hover.csv", rows, header="t,u1,u2,u3,u4,gx,gy,gz,ax,ay,az,qw,qx,qy,qz,x,y,z,vx,vy,vz")
    base = tmp_path / "base.toml"
    base.write_text(preset_path("crazyflie").read_text() + _aero_table({"c_Dx": 0.01}))
    argv = ["identify", "--params", str(base), "--log", str(path), "--command", "normalized"]
    assert main([*argv, "--estimate", "c_Dx", "--tau", "0.05"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"quadgen: error: the log does not excite c_Dx: its fit needs {estimate.EXCITED_BY['c_Dx']}"]


def test_the_motion_capture_columns_round_trip_through_the_csv(vehicle, tmp_path):
    """csv_text writes qw..qz, x, y, z, vx..vz when the log has them; the reader reads them back
    (to the csv's 10 significant digits)."""
    params, full, _ = vehicle
    truth = params.replace(**AERO_TRUTH)
    log = synthesize(truth, 2.0, 200.0, seed=1, full_speed=full, excitation=AERO_SPEED, motion_capture=MotionCapture())
    path = tmp_path / "mocap.csv"
    path.write_text(csv_text(log))
    back = read_log(path, "csv", "normalized")
    for key in ("attitude", "position", "velocity", "accel"):
        assert getattr(back, key) == pytest.approx(getattr(log, key), rel=1e-8, abs=1e-9), key
    assert np.max(np.linalg.norm(log.velocity, axis=1)) > 0.3  # it flies


def test_a_drag_coefficient_the_hover_does_not_determine_is_refused(vehicle):
    """3 s of the rate and thrust multisines without the speed excitation: the vehicle drifts at
    up to about 1 m/s, which moves c_Dx but leaves its standard error above half the estimate."""
    params, full, _ = vehicle
    drag = params.replace(c_Dx=2e-3, k_d=9.2e-7)
    log = synthesize(drag, 3.0, 200.0, seed=1, full_speed=full, motion_capture=MotionCapture())
    settings = estimate.Settings(("b", "c_Dx"), full_speed=full, tau=drag["tau"])
    with pytest.raises(QuadgenError, match=r"not identifiable .* c_Dx = .*needs airspeed along x_B"):
        estimate.identify(drag, [log], settings)


@pytest.mark.slow
def test_a_lag_shorter_than_the_sample_interval_is_refused_in_one_line(tmp_path, capsys):
    """The paper vehicle's 1.4 ms lag in a 300 Hz log (3.3 ms between samples): the fit drives tau
    towards 0, where its Jacobian column vanishes; one line naming the interval and what to give,
    not a singular covariance.  With the lag given, the same log identifies the rest."""
    log = tmp_path / "paper.csv"
    assert main(["identify", "--params", "paper", "--synthesize", str(log), "--duration", "4", "--rate", "300"]) == 0
    capsys.readouterr()
    argv = ["identify", "--params", "paper", "--log", str(log), "--command", "normalized"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "below the log's sample interval 0.00333 s" in err
    assert "--estimate b,d,Ix,Iy --tau SECONDS" in err
    assert main([*argv, "--estimate", "b,d,Ix,Iy", "--tau", "0.00137", "--json"]) == 0
    estimates = json.loads(capsys.readouterr().out)["estimates"]
    assert set(estimates) == {"b", "d", "Ix", "Iy"}


# --- output error (sims/identification/output_error.py) ------------------------------------------------
@pytest.fixture(scope="module")
def output_error_fit(vehicle, start, fitter):
    """The first 5 s of the synthetic flight (gyro noise 0.005 rad/s, offsets on every gyro axis),
    fitted by equation error and then refined by output error."""
    from quadgen.sims.identification import output_error

    params, full, flight = vehicle
    settings, veh = fitter
    short = tuple(a[:2500] for a in flight)
    problem = estimate.Problem(start, [synthesize(params, seed=7, trajectory=short)], settings, veh)
    first = estimate.solve(problem)
    return problem, first, output_error.refine(problem, first)


@pytest.mark.slow
def test_output_error_recovers_the_truth_and_fits_the_gyro_to_its_noise(vehicle, output_error_fit):
    """Each coefficient and gyro offset within 4 standard errors of the truth; the gyro's residual
    RMSE is the sensor's noise (0.005 rad/s) within 5 %: with the model right the residual is the
    noise, whose RMSE over 2000 samples scatters by 1/sqrt(2 n) = 1.6 %; and the coefficients of
    the moments (d, tau) come out tighter than by equation error, which differentiates the gyro."""
    from quadgen.sims.identification.output_error import GYRO_BIASES

    params, _, _ = vehicle
    _, first, refined = output_error_fit
    truth = {**_truth(params), **dict(zip(GYRO_BIASES, SensorModel().gyro_bias))}
    for name in (*TRUTH_KEYS, *GYRO_BIASES):
        e = refined.estimates[name]
        assert abs(e.value - truth[name]) < 4 * e.se, (name, e.value, truth[name], e.se)
    assert refined.method == "output error" and "constrained Gauss-Newton iterations" in refined.notes[-1]
    noise = SensorModel().gyro_noise
    for c in refined.channels[3:]:
        assert c.name.startswith("omega_") and c.rmse == pytest.approx(noise, rel=0.05), c
    for name in ("d", "tau"):
        assert refined.estimates[name].se < first.estimates[name].se, name


@pytest.mark.slow
def test_the_output_error_sensitivities_are_the_simulations_central_differences(output_error_fit):
    """The reduced Jacobian the covariance uses, d yhat / d w through whole runs, against central
    differences of the runs simulated step by step (h = 1e-5 relative: truncation h^2 ~ 1e-10,
    rounding eps / h ~ 1e-11 of the column; 1e-6 of the column's largest entry is far above both)."""
    import casadi as ca

    from quadgen.sims.identification import output_error

    problem, first, refined = output_error_fit
    oe = output_error.OutputErrorProblem(problem)
    u, x_other, _ = oe.data()
    w = np.array([refined.estimates[n].value for n in oe.names])
    nodes = oe.start_nodes(refined.estimates["tau"].value, problem.params["thrust_model_factor"])
    jac = output_error._reduced_jacobian(oe, w, nodes, u, x_other, False)
    a, b = oe.runs[0]
    count = (b - a) * oe.steps

    def run(wv):
        path = oe.step.mapaccum("run", count)(
            nodes[:, a], np.tile(wv[:, None], (1, count)), u[:, :count], x_other[:, :count]
        )
        return np.asarray(path[1])  # y (6, count)

    for col in (oe.names.index("b"), oe.names.index("Ix")):
        h = 1e-5 * abs(w[col])
        up, down = w.copy(), w.copy()
        up[col] += h
        down[col] -= h
        fd = (run(up) - run(down)) / (2 * h)
        np.testing.assert_allclose(jac[:count, :, col], fd.T, rtol=0, atol=1e-6 * np.max(np.abs(fd)))
    assert a == 0 and isinstance(oe.step, ca.Function)


@pytest.mark.slow
def test_identify_output_error_from_the_command_line(tmp_path, capsys):
    """--output-error writes the identified file with its method in the header and the JSON's
    method; --shooting-interval alone, and an interval longer than every run, are one line."""
    log = tmp_path / "flight.csv"
    assert (
        main(["identify", "--params", "crazyflie", "--synthesize", str(log), "--duration", "5", "--rate", "400"]) == 0
    )
    capsys.readouterr()
    out = tmp_path / "oe"
    argv = ["identify", "--params", "crazyflie", "--log", str(log), "--command", "normalized", "--window", "1.5:5"]
    assert main([*argv, "--output-error", "--out", str(out), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["method"] == "output error" and "gyro_bias_x" in report["estimates"]
    text = (out / "identified.toml").read_text()
    assert "Estimates: output error on the IMU, multiple shooting" in text and "gyro_bias" not in text
    parse_parameters(tomllib.loads(text), "identified")
    assert main([*argv, "--shooting-interval", "0.2"]) == 2  # the default's value, given: still refused
    assert "give --output-error too" in capsys.readouterr().err
    assert main([*argv, "--output-error", "--shooting-interval", "9"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "no fitted run is as long as one shooting interval" in err
