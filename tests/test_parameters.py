"""Parameter files: units, derived values, and one clear error line for every bad input."""

import math
import warnings

import pytest

from quadgen.model import QuadgenWarning, load_parameters
from quadgen.model.parameters import preset_path
from quadgen.sims.cli import main

PRESET = preset_path().read_text()


def test_preset_values_are_si(paper_params):
    p = paper_params
    assert p["m"] == 0.53 and p["Iz"] == 8.9e-3
    # Table III in mixed units, converted by hand: rpm -> rad/s, mH -> H, g cm^2 -> kg m^2.
    assert p["rated_speed"] == pytest.approx(13027 * 2 * math.pi / 60, rel=1e-12)
    assert p["no_load_speed"] == pytest.approx(15900 * 2 * math.pi / 60, rel=1e-12)
    assert p["L"] == pytest.approx(0.254e-3, rel=1e-12)
    assert p["Jr"] == pytest.approx(2.82e-3 * 1e-4, rel=1e-12)
    assert p["Ke"] == pytest.approx(0.0072, rel=1e-12) and p["Kt"] == pytest.approx(0.0072, rel=1e-12)
    assert p["J"] == 0.0


def test_derived_factors_per_rad_per_s(paper_params):
    # MODEL.md: T = CT rho n^2 D^4 with n = Omega / (2 pi); so b = CT rho D^4 / (2 pi)^2.
    n = 100.0  # rev/s
    omega = 2 * math.pi * n
    thrust_rev = 0.121 * 1.255 * n**2 * 0.254**4
    torque_rev = 0.0495 / (2 * math.pi) * 1.255 * n**2 * 0.254**5  # CQ = CP / (2 pi)
    assert paper_params.b * omega**2 == pytest.approx(thrust_rev, rel=1e-12)
    assert paper_params.d * omega**2 == pytest.approx(torque_rev, rel=1e-12)
    derived = {q.name: q for q in paper_params.derived()}
    assert derived["tau_e"].value == pytest.approx(0.254e-3 / 0.953, rel=1e-12)
    assert derived["tau_m"].value == pytest.approx(2.82e-7 * 0.953 / 0.0072**2, rel=1e-12)
    assert derived["tau_e"].unit == "s"


def test_units_in_strings_are_converted(tmp_path):
    text = PRESET.replace("m = 0.53 ", 'm = "530 g" ').replace("l = 0.225 ", 'l = "22.5 cm" ')
    path = tmp_path / "p.toml"
    path.write_text(text)
    p = load_parameters(path)
    assert p["m"] == pytest.approx(0.53, rel=1e-12) and p["l"] == pytest.approx(0.225, rel=1e-12)
    assert p.source == str(path) and len(p.sha256) == 64


def _run_bad(tmp_path, capsys, text):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    status = main(["show", "--params", str(path)])
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert status == 2, err
    assert len(lines) == 1, err
    assert "Traceback" not in err
    assert str(path) in lines[0]
    return lines[0]


def _replace(old, new):
    assert old in PRESET, old
    return PRESET.replace(old, new, 1)


BAD_INPUTS = {
    "missing key": (_replace("Iz = 8.9e-3 ", "# Iz "), ["body.Iz", "missing"]),
    "missing option": (_replace('frame = "plus" ', "# frame "), ["model.frame", "missing"]),
    "unknown key": (_replace("Ix = 5e-3", "Ix = 5e-3\nIxx = 1.0"), ["body.Ixx", "unknown", "body.Ix"]),
    "unknown section": (PRESET + "\n[bodyy]\n", ["bodyy", "unknown section", "body"]),
    "not a number": (_replace("m = 0.53", 'm = "heavy"'), ["body.m", "'heavy'", "not a number"]),
    "boolean as number": (_replace("m = 0.53", "m = true"), ["body.m", "True"]),
    "nan": (_replace("m = 0.53", "m = nan"), ["body.m", "nan", "finite"]),
    "inf": (_replace("l = 0.225", "l = inf"), ["body.l", "inf", "finite"]),
    "zero mass": (_replace("m = 0.53", "m = 0"), ["body.m", "= 0", "> 0"]),
    "negative inertia": (_replace("Ix = 5e-3", "Ix = -5e-3"), ["body.Ix", "-0.005", "> 0"]),
    "zero length": (_replace("l = 0.225", "l = 0.0"), ["body.l", "> 0"]),
    "negative diameter": (_replace("D = 0.254", "D = -0.254"), ["propeller.D", "> 0"]),
    "zero resistance": (_replace("R = 0.953", "R = 0"), ["motor.R", "> 0"]),
    "negative propeller inertia": (_replace("J = 0.0", "J = -1e-6"), ["propeller.J", ">= 0"]),
    "wrong dimension": (_replace('L = "0.254 mH"', 'L = "0.254 m"'), ["motor.L", "0.254 m", "dimension"]),
    "triangle inequality": (_replace("Iz = 8.9e-3", "Iz = 2e-2"), ["body.Iz", "0.02", "triangle"]),
    "option outside list": (_replace('rotation = "paper"', 'rotation = "euler"'), ["model.rotation", "'euler'", '"exact"']),
    "bool option": (_replace("inductance = false", 'inductance = "no"'), ["model.inductance", "'no'", "false"]),
    "prefix not identifier": (_replace('prefix = "quadrotor"', 'prefix = "quad-rotor"'), ["codegen.prefix", "'quad-rotor'", "C identifier"]),
    "prefix keyword": (_replace('prefix = "quadrotor"', 'prefix = "static"'), ["codegen.prefix", "'static'", "keyword"]),
    "substeps zero": (_replace("substeps = 1", "substeps = 0"), ["codegen.substeps", "0", ">= 1"]),
    "invalid toml": ("[body\nm = 1", ["not valid TOML"]),
}


@pytest.mark.parametrize("case", sorted(BAD_INPUTS))
def test_bad_input_is_one_line_exit_2(tmp_path, capsys, case):
    text, fragments = BAD_INPUTS[case]
    line = _run_bad(tmp_path, capsys, text)
    for fragment in fragments:
        assert fragment in line, (fragment, line)


def test_missing_file_is_one_line(capsys):
    assert main(["show", "--params", "/nonexistent/q.toml"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "/nonexistent/q.toml" in err


def test_bad_option_is_one_line(capsys):
    assert main(["check-paper", "--frobnicate"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "--frobnicate" in err


@pytest.mark.parametrize("old,new,pattern", [
    ('Kt = "0.0072 N*m/A"', 'Kt = "0.0080 N*m/A"', r"Ke.*Kt.*differ"),
    ('no_load_speed = "15900 rpm"', 'no_load_speed = "9000 rpm"', r"no_load_speed .* far from V_nom/Ke"),
])
def test_inconsistent_motor_data_warns_without_failing(tmp_path, old, new, pattern):
    path = tmp_path / "p.toml"
    path.write_text(_replace(old, new))
    with pytest.warns(QuadgenWarning, match=pattern):
        load_parameters(path)


def test_preset_is_self_consistent():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load_parameters()


def test_params_command_prints_a_loadable_preset(tmp_path, capsys):
    assert main(["params"]) == 0
    path = tmp_path / "mine.toml"
    path.write_text(capsys.readouterr().out)
    mine, preset = load_parameters(path), load_parameters()
    assert dict(mine.values) == dict(preset.values) and mine.sha256 == preset.sha256
