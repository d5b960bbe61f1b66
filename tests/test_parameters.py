"""Parameter files: units, derived values, and one clear error line for every bad input."""

import math
import re
import sys
import warnings

import pytest

from quadgen.codegen.options import CodegenOptions, codegen_options
from quadgen.model import QuadgenWarning, load_parameters
from quadgen.model.errors import ParameterError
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
    # docs/conventions.md: T = CT rho n^2 D^4 with n = Omega / (2 pi); so b = CT rho D^4 / (2 pi)^2.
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


RPM, INCH, OUNCE_FORCE_INCH = 2 * math.pi / 60, 0.0254, 0.0254 * 0.45359237 / 16 * 9.80665
# Units a user might write for each kind of parameter, each with its SI value by hand (not by pint).
UNIT_CASES = {
    "m": [("530 g", 0.53), ("0.53 kg", 0.53), ("1.1684 lb", 1.1684 * 0.45359237)],
    "l": [("22.5 cm", 0.225), ("225 mm", 0.225), ("8.858 in", 8.858 * INCH)],
    "Ix": [("5e4 g*cm^2", 5e-3), ("5 g*m^2", 5e-3), ("5e-3 kg*m^2", 5e-3)],
    "D": [("10 in", 0.254), ("25.4 cm", 0.254)],
    "rho": [("1.255 g/L", 1.255), ("1.255 kg/m^3", 1.255)],
    "V_nom": [("12000 mV", 12.0), ("12 V", 12.0)],
    "rated_speed": [("13027 rpm", 13027 * RPM), ("217.1 rps", 217.1 * 2 * math.pi), ("1364 rad/s", 1364.0)],
    "no_load_speed": [("95400 deg/s", 95400 * math.pi / 180), ("15900 rpm", 15900 * RPM), ("1665 1/s", 1665.0)],
    "R": [("953 mohm", 0.953), ("0.953 ohm", 0.953)],
    "L": [("0.254 mH", 0.254e-3), ("254 uH", 0.254e-3)],
    "Ke": [("0.754 mV/rpm", 0.754e-3 / RPM), ("0.0072 V*s/rad", 0.0072), ("0.0072 V/(rad/s)", 0.0072)],
    "Kt": [("7.2 mN*m/A", 0.0072), ("1.0196 ozf*in/A", 1.0196 * OUNCE_FORCE_INCH)],
    "Jr": [("2.82 g*cm^2", 2.82e-7), ("2.82e-7 kg*m^2", 2.82e-7)],
}
# Hertz where a rotation rate is meant: ambiguous (a rotor at 1 Hz turns at 2 pi rad/s, pint would read
# 1 rad/s).  1/s is SI's rad/s (the radian is 1) and stays accepted.
AMBIGUOUS_FREQUENCIES = [("rated_speed", "2171 Hz"), ("no_load_speed", "0.265 kHz"), ("Ke", "0.0452 V/Hz")]


@pytest.mark.parametrize(("key", "text", "si"), [(k, t, v) for k, cases in UNIT_CASES.items() for t, v in cases])
def test_every_unit_a_user_might_write_converts_to_si(key, text, si, tmp_path):
    line = next(ln for ln in PRESET.splitlines() if ln.split("=")[0].strip() == key)
    path = tmp_path / "units.toml"
    path.write_text(PRESET.replace(line, f'{key} = "{text}"', 1))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", QuadgenWarning)  # a changed motor value may disagree with the rest
        assert load_parameters(path)[key] == pytest.approx(si, rel=1e-12)


@pytest.mark.parametrize(("key", "text"), AMBIGUOUS_FREQUENCIES)
def test_a_frequency_for_a_rotation_rate_is_refused_as_ambiguous(key, text, tmp_path, capsys):
    line = next(ln for ln in PRESET.splitlines() if ln.split("=")[0].strip() == key)
    message = _run_bad(tmp_path, capsys, PRESET.replace(line, f'{key} = "{text}"', 1))
    assert f'motor.{key} = "{text}"' in message and "is a frequency, ambiguous for a rotation rate" in message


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
    "unknown key": (_replace("Ix = 5e-3", "Ix = 5e-3\nIxx = 1.0"), ["body.Ixx", "unknown", "body.Ix"]),
    "unknown section": (PRESET + "\n[bodyy]\n", ["bodyy", "unknown section", "body"]),
    "not a number": (_replace("m = 0.53", 'm = "heavy"'), ["body.m", '"heavy"', "not a number"]),
    "boolean as number": (_replace("m = 0.53", "m = true"), ["body.m", "body.m = true"]),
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
    "option outside list": (
        _replace('rotation = "paper"', 'rotation = "euler"'),
        ["model.rotation", '"euler"', '"exact"'],
    ),
    "bool option": (_replace("inductance = false", 'inductance = "no"'), ["model.inductance", '"no"', "false"]),
    "prefix not identifier": (
        _replace('prefix = "quadrotor"', 'prefix = "quad-rotor"'),
        ["codegen.prefix", '"quad-rotor"', "C identifier"],
    ),
    "prefix keyword": (
        _replace('prefix = "quadrotor"', 'prefix = "static"'),
        ["codegen.prefix", '"static"', "keyword"],
    ),
    "substeps zero": (_replace("substeps = 1", "substeps = 0"), ["codegen.substeps = 0", "from 1 to 64"]),
    "substeps beyond the bound": (
        _replace("substeps = 1", "substeps = 65"),
        ["codegen.substeps = 65", "from 1 to 64", "call P_step more often with a smaller dt"],
    ),
    "invalid toml": ("[body\nm = 1", ["not valid TOML"]),
    "inductance without voltage inputs": (
        _replace("inductance = false", "inductance = true"),
        ["model.inductance = true", 'model.inputs is "speed"', 'inputs = "voltage"'],
    ),
    "zero inductance where modelled": (
        _replace('L = "0.254 mH"', "L = 0")
        .replace('inputs = "speed"', 'inputs = "voltage"')
        .replace("inductance = false", "inductance = true"),
        ["motor.L", "0.0", "> 0", "inductance = false"],
    ),
    "negative inductance": (_replace('L = "0.254 mH"', 'L = "-0.254 mH"'), ["motor.L", '"-0.254 mH"', ">= 0"]),
    "zero rotating inertia with voltage inputs": (
        _replace('Jr = "2.82 g*cm^2"', "Jr = 0").replace('inputs = "speed"', 'inputs = "voltage"'),
        ["motor.Jr", "0.0", "J_rot", "propeller.J", "> 0", "rotor speeds are states", "rotating inertia"],
    ),
    "negative rotor inertia": (_replace('Jr = "2.82 g*cm^2"', "Jr = -1e-7"), ["motor.Jr", "-1e-07", ">= 0"]),
    "mass as a string without unit": (
        _replace("m = 0.53", 'm = "0.53"'),
        ["body.m", 'body.m = "0.53"', "no unit was given", "write 0.53", '"0.53 kg"'],
    ),
    "inertia as a string without unit": (_replace("Ix = 5e-3", 'Ix = "5e-3"'), ["body.Ix", "no unit", '"5e-3 kg*m^2"']),
    "dimensionless unit for a mass": (
        _replace("m = 0.53", 'm = "0.53 dimensionless"'),
        ["body.m", "dimensionless cannot be converted to [kg]"],
    ),
    "unit on a pure number": (
        _replace("CT = 0.121", 'CT = "0.121 m"'),
        ["propeller.CT", "meter cannot be converted", "[dimensionless]"],
    ),
    "empty string": (_replace("m = 0.53", 'm = ""'), ['body.m = ""']),
    "section not a table": (
        "codegen = 1\n" + PRESET[: PRESET.index("[codegen]")],
        ["codegen = 1", "must be a table ([codegen])"],
    ),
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


@pytest.mark.parametrize(
    "old,new,pattern",
    [
        ('Kt = "0.0072 N*m/A"', 'Kt = "0.0080 N*m/A"', r"Ke.*Kt.*differ"),
        ('no_load_speed = "15900 rpm"', 'no_load_speed = "9000 rpm"', r"no_load_speed .* far from V_nom/Ke"),
    ],
)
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


def test_bad_input_messages_have_no_double_spaces_or_empty_names(tmp_path, capsys):
    """Every message of the bad inputs above reads cleanly: no "  ", no empty quotes or names."""
    for case, (text, _) in sorted(BAD_INPUTS.items()):
        line = _run_bad(tmp_path, capsys, text)
        message = line.removeprefix("quadgen: error: ")
        assert "  " not in message, (case, line)
        assert "''" not in message and '""' not in message.replace('= ""', ""), (case, line)
        assert ": :" not in message and " .:" not in message and not message.endswith(":"), (case, line)
    for case, (changes, _) in sorted(REPLACE_CASES.items()):
        with pytest.raises(ParameterError) as caught:
            codegen_options(load_parameters().replace(**changes))
        assert "  " not in str(caught.value) and '""' not in str(caught.value), (case, caught.value)


# --- what is accepted ----------------------------------------------------------------------------
def _write(tmp_path, text, name="p.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_model_and_codegen_tables_may_be_omitted(tmp_path):
    """Defaults of an omitted [model] key are those of the shipped preset, read here from its TOML."""
    import tomllib

    preset = tomllib.loads(PRESET)
    without = PRESET[: PRESET.index("[model]")] + PRESET[PRESET.index("[body]") : PRESET.index("[codegen]")]
    p = load_parameters(_write(tmp_path, without))
    for key, value in preset["model"].items():
        assert getattr(p.options, key) == value, key
    for key, value in preset["codegen"].items():
        assert p.codegen[key] == value, key
    only_frame = without.replace("[body]", '[model]\nframe = "x"\n\n[body]')
    q = load_parameters(_write(tmp_path, only_frame, "x.toml"))
    assert q.options.frame == "x" and q.options.rotation == preset["model"]["rotation"]
    assert q.options.inputs == preset["model"]["inputs"] and q.options.inductance is False


def test_plain_number_string_is_accepted_for_dimensionless_values(tmp_path):
    p = load_parameters(_write(tmp_path, _replace("CT = 0.121", 'CT = "0.121"')))
    assert p["CT"] == 0.121


@pytest.mark.parametrize("inputs", ["speed", "voltage"])
def test_zero_inductance_is_accepted_where_it_is_not_modelled(tmp_path, inputs):
    p = load_parameters(
        _write(tmp_path, _replace('L = "0.254 mH"', "L = 0").replace('inputs = "speed"', f'inputs = "{inputs}"'))
    )
    assert p["L"] == 0.0 and not p.options.inductance
    assert {q.name: q.value for q in p.derived()}["tau_e"] == 0.0


JR_ZERO = _replace('Jr = "2.82 g*cm^2"', "Jr = 0")


@pytest.mark.parametrize("inputs", ["speed", "wrench"])
def test_zero_rotating_inertia_is_a_valid_vehicle_without_rotor_states(tmp_path, capsys, inputs):
    path = _write(tmp_path, JR_ZERO.replace('inputs = "speed"', f'inputs = "{inputs}"'))
    p = load_parameters(path)
    assert p.J_rot == 0.0
    derived = {q.name: q.value for q in p.derived()}
    # tau_m = J_rot R / (Kt Ke) = 0: no mechanical lag; tau_e = L/R does not involve J_rot.
    assert derived["tau_m"] == 0.0 and derived["tau_e"] == pytest.approx(0.254e-3 / 0.953, rel=1e-12)
    assert main(["show", "--params", str(path)]) == 0
    assert "J_rot" in capsys.readouterr().out


def test_zero_rotating_inertia_speed_mode_trims_and_builds(tmp_path, capsys):
    """Hover does not involve J_rot: each rotor gives m g / 4, so Omega = sqrt(m g / (4 b))."""
    import json

    path = _write(tmp_path, JR_ZERO)
    p = load_parameters(path)
    assert main(["trim", "--params", str(path), "--json"]) == 0
    trim = json.loads(capsys.readouterr().out)
    hover = math.sqrt(p["m"] * p["g"] / (4 * p.b))
    speeds = [r["speed_rad_s"] for r in trim["rotors"]]
    # Converged to rounding: the z row balances T/m against g, so a few ulp of g [m/s^2].
    assert trim["residual"] <= 8 * math.ulp(p["g"])
    # dOmega/Omega = (1/2) da/g from the residual (<= 4 eps), plus the ~10 roundings of b and
    # of the reference sqrt(m g / (4 b)): 64 eps covers both.
    assert speeds == pytest.approx([hover] * 4, rel=64 * sys.float_info.epsilon)
    out = tmp_path / "gen"
    assert main(["build", "--params", str(path), "--out", str(out)]) == 0
    model = json.loads((out / "model.json").read_text())
    assert {d["name"]: d["value"] for d in model["derived"]}["J_rot"] == 0.0
    assert model["parameter_file"] == path.name  # the name, not the path as typed (byte-stable builds)


# --- Parameters.replace: the loader's checks, and an honest record of the change ------------------
REPLACE_CASES = {
    "rotation": (dict(rotation="bogus"), ('rotation = "paper"', 'rotation = "bogus"')),
    "prefix": (dict(prefix="static"), ('prefix = "quadrotor"', 'prefix = "static"')),
    "substeps": (dict(substeps=0), ("substeps = 1", "substeps = 0")),
    "negative mass": (dict(m=-1), ("m = 0.53", "m = -1")),
    "nan mass": (dict(m=float("nan")), ("m = 0.53", "m = nan")),
    "mass without unit": (dict(m="0.53"), ("m = 0.53", 'm = "0.53"')),
    "inductance in speed mode": (dict(inductance=True), ("inductance = false", "inductance = true")),
    "zero rotor inertia in voltage mode": (
        dict(inputs="voltage", Jr=0.0),
        ('Jr = "2.82 g*cm^2"', 'Jr = 0.0\n[model]\ninputs = "voltage"'),
    ),
}


@pytest.mark.parametrize("case", sorted(REPLACE_CASES))
def test_replace_raises_what_the_file_gives(tmp_path, capsys, case):
    changes, (old, new) = REPLACE_CASES[case]
    good = _write(tmp_path, PRESET, "bad.toml")  # the path _run_bad writes, so both name one file
    with pytest.raises(ParameterError) as caught:  # codegen_options: the C rules of [codegen], as the CLI checks
        codegen_options(load_parameters(good).replace(**changes))
    error = caught.value
    text = _replace(old, new)
    if "[model]\ninputs" in new:  # move the option into the existing [model] table
        text = _replace(old, new.split("\n")[0]).replace('inputs = "speed"', 'inputs = "voltage"')
    line = _run_bad(tmp_path, capsys, text)
    assert line == f"quadgen: error: {ParameterError(str(good), error.key, error.value, error.reason)}"


def test_replace_rejects_unknown_keys(paper_params):
    with pytest.raises(ParameterError, match=r"^preset:paper: Ixx = 1: unknown key; did you mean 'Ix'\?$"):
        paper_params.replace(Ixx=1)
    with pytest.raises(ParameterError, match=r"^preset:paper: foo = 1: unknown key; valid: .*\bm\b.*substeps"):
        paper_params.replace(foo=1)


def test_replace_records_only_what_changed(paper_params):
    p = paper_params
    assert p.replace(m=0.53, inputs="speed") == p  # same values: nothing recorded
    heavy = p.replace(m=2.0)
    assert heavy.source == "preset:paper with m = 2.0" and heavy.file == "preset:paper"
    assert heavy.changes == (("m", 2.0),) and heavy.sha256 == p.sha256 and heavy["m"] == 2.0
    # A unit string is converted as in a file, and recorded in SI.
    assert p.replace(m="2000 g").source == heavy.source
    # Chained replaces accumulate in schema order, whatever the order of the calls.
    one = p.replace(substeps=4, m=2.0, Ix=6e-3)
    two = p.replace(Ix=6e-3).replace(substeps=4).replace(m=2.0)
    assert one.source == two.source == "preset:paper with m = 2.0, Ix = 0.006, substeps = 4"
    assert one == two
    assert heavy.replace(m=3.0).source == "preset:paper with m = 3.0"


def test_replace_changes_dependent_options_together(paper_params):
    coil = paper_params.replace(inputs="voltage", inductance=True)
    assert coil.source == 'preset:paper with inputs = "voltage", inductance = true'
    with pytest.raises(ParameterError, match=r"model\.inductance = true: .*inductance = false"):
        coil.replace(inputs="speed")
    back = coil.replace(inputs="speed", inductance=False)
    assert back.options == paper_params.options and back.values == paper_params.values


def test_changed_set_is_named_in_show_header_and_model_json(paper_params, tmp_path):
    import json

    from quadgen.codegen.build import build
    from quadgen.model.display import parameter_table

    # 2 kg hovers at 14.7 V per motor, so the supply is doubled as well.
    heavy = paper_params.replace(m=2.0, V_nom=24.0)
    table = parameter_table(heavy)
    assert table.splitlines()[0] == (
        f"Parameters (preset:paper with m = 2.0, V_nom = 24.0; sha256 {paper_params.sha256[:12]} "
        "is of preset:paper, before the changes)"
    )
    mass_row = next(r for r in table.splitlines() if r.strip().startswith("body.m "))
    assert "replace()" in mass_row and "Table I" not in mass_row
    result = build(heavy, tmp_path / "gen", verify=False)
    header = (result.out_dir / "quadrotor.h").read_text()
    assert "from preset:paper with m = 2.0, V_nom = 24.0 (sha256" in header
    model = json.loads((result.out_dir / "model.json").read_text())
    assert model["parameter_file"] == "preset:paper with m = 2.0, V_nom = 24.0"
    assert model["parameter_sha256"] == paper_params.sha256


# --- [aero] wind = [wx, wy, wz]: the file's form of the wind ---------------------------------------
AERO_PRESET = preset_path("aero").read_text()
WIND_LINE = "wind = [0.0, 0.0, 0.0]"


def _aero_with(new_line):
    assert WIND_LINE in AERO_PRESET
    return AERO_PRESET.replace(WIND_LINE, new_line, 1)


def test_wind_array_with_units_is_read_into_the_runtime_components(tmp_path):
    """The array's entries are read as any number of the file: SI, or a string with a unit."""
    p = load_parameters(_write(tmp_path, _aero_with('wind = ["3 m/s", -2, "-7.2 km/h"]')))
    assert (p["w_x"], p["w_y"]) == (3.0, -2.0) and p["w_z"] == pytest.approx(-2.0, rel=1e-15)
    assert load_parameters(_write(tmp_path, _aero_with("wind = [3, 0, 0]"), "q.toml"))["w_x"] == 3.0


def test_wind_components_as_three_keys_are_still_accepted(tmp_path):
    """w_x, w_y, w_z (the names of the runtime parameters) in place of the array, as before."""
    p = load_parameters(_write(tmp_path, _aero_with('w_x = "3 m/s"\nw_z = -1.0')))
    assert (p["w_x"], p["w_y"], p["w_z"]) == (3.0, 0.0, -1.0)


WIND_BAD_INPUTS = {
    "two entries": ("wind = [3, 0]", ["aero.wind", "[3, 0]", "array of three velocities [wx, wy, wz]", "[m/s]"]),
    "four entries": ("wind = [3, 0, 0, 0]", ["aero.wind", "[3, 0, 0, 0]", "array of three"]),
    "not an array": ('wind = "3 m/s"', ["aero.wind", '"3 m/s"', "array of three"]),
    "a table": ("wind = { x = 3 }", ["aero.wind", "{ x = 3 }", "array of three"]),
    "not a number": (
        'wind = [3, "fast", 0]',
        ["aero.wind", '[3, "fast", 0]', 'its y component "fast"', "not a number with a unit (expected [m/s])"],
    ),
    "a boolean": ("wind = [true, 0, 0]", ["aero.wind", "its x component true", "must be a number"]),
    "nested": ("wind = [[3], 0, 0]", ["aero.wind", "its x component [3]", "must be a number"]),
    "nan": ("wind = [0, 0, nan]", ["aero.wind", "its z component nan", "finite"]),
    "wrong dimension": (
        'wind = ["3 m", 0, 0]',
        ["aero.wind", 'its x component "3 m"', "meter cannot be converted to [m/s]"],
    ),
    "string without unit": ('wind = ["3", 0, 0]', ["aero.wind", 'its x component "3"', "no unit was given", '"3 m/s"']),
    "both forms": (
        "wind = [3, 0, 0]\nw_y = 1.0",
        ["aero.wind", "[3, 0, 0]", "given together with aero.w_y", "wind = [wx, wy, wz] or as the keys w_x, w_y, w_z"],
    ),
    "misspelt": ("winds = [3, 0, 0]", ["aero.winds", "unknown key", "did you mean 'aero.wind'?"]),
}


@pytest.mark.parametrize("case", sorted(WIND_BAD_INPUTS))
def test_bad_wind_is_one_line_exit_2(tmp_path, capsys, case):
    line, fragments = WIND_BAD_INPUTS[case]
    message = _run_bad(tmp_path, capsys, _aero_with(line))
    for fragment in fragments:
        assert fragment in message, (fragment, message)
    assert "  " not in message.removeprefix("quadgen: error: ")


def test_wind_in_the_paper_form_is_named_as_the_file_gives_it(tmp_path, capsys):
    paper_with_wind = PRESET + '\n[aero]\nwind = ["2 m/s", 0, 0]\n'
    line = _run_bad(tmp_path, capsys, paper_with_wind)
    assert 'aero.wind = ["2 m/s", 0, 0]: needs rotation = "exact" or "quaternion"' in line
    line = _run_bad(tmp_path, capsys, PRESET + "\n[aero]\nw_y = 2.0\n")
    assert "aero.w_y = 2.0: needs rotation" in line


def test_replace_takes_the_wind_as_array_or_components(tmp_path, capsys):
    aero = load_parameters("aero")
    gust = aero.replace(wind=("3 m/s", -1.0, 0.5))
    assert gust.source == "preset:aero with w_x = 3.0, w_y = -1.0, w_z = 0.5"
    assert gust == aero.replace(w_x=3.0, w_y=-1.0, w_z=0.5) == aero.replace(w_z=0.5).replace(wind=[3, -1, 0.5])
    assert aero.replace(wind=[0, 0, 0]) == aero  # unchanged: nothing recorded
    assert gust.replace(w_y=2.0)["w_x"] == 3.0  # a component keeps the others
    with pytest.raises(ParameterError, match=r"^preset:aero: winds = \[1, 0, 0\]: unknown key; did you mean 'wind'\?$"):
        aero.replace(winds=[1, 0, 0])
    # the same message as the file gives
    good = load_parameters(_write(tmp_path, AERO_PRESET, "bad.toml"))  # the path _run_bad writes
    for changes, line in (
        (dict(wind=[3, "fast", 0]), 'wind = [3, "fast", 0]'),
        (dict(wind=[3, 0]), "wind = [3, 0]"),
        (dict(wind=[3, 0, 0], w_y=1.0), "wind = [3, 0, 0]\nw_y = 1.0"),
    ):
        with pytest.raises(ParameterError) as caught:
            good.replace(**changes)
        assert _run_bad(tmp_path, capsys, _aero_with(line)) == f"quadgen: error: {caught.value}"


def test_aero_preset_printed_and_changed_sets_round_trip(tmp_path, capsys):
    """``quadgen params --preset aero`` reads back to the same set; a changed set's table (what
    replace() and the Monte Carlo workers rebuild from) reads back to the same values."""
    from quadgen.model.parameters import _as_table, parse_parameters

    assert main(["params", "--preset", "aero"]) == 0
    mine = load_parameters(_write(tmp_path, capsys.readouterr().out, "mine.toml"))
    aero = load_parameters("aero")
    assert dict(mine.values) == dict(aero.values) and mine.options == aero.options and mine.sha256 == aero.sha256
    gust = aero.replace(wind=[4.0, -2.5, 1.0])
    assert dict(parse_parameters(_as_table(gust), "t").values) == dict(gust.values)


def test_a_utf8_byte_order_mark_is_accepted(tmp_path):
    """Some Windows editors start a UTF-8 file with a BOM; it is not part of the TOML."""
    from quadgen.model.presets import preset_path

    text = preset_path().read_text()
    plain, marked = tmp_path / "plain.toml", tmp_path / "bom.toml"
    plain.write_text(text)
    marked.write_bytes(b"\xef\xbb\xbf" + text.encode())
    assert load_parameters(marked).values == load_parameters(plain).values


@pytest.mark.parametrize(
    "path, fragment",
    [
        ("", "'': the path is empty"),
        ("/dev/zero", "/dev/zero: is not a regular file"),
        (".", ".: is a folder"),
    ],
)
def test_a_path_that_is_not_a_parameter_file_is_refused_before_reading(path, fragment, capsys):
    """``/dev/zero`` would be read for ever, ``''`` would be the current folder: one line, exit 2."""
    from quadgen.sims.cli import main

    assert main(["trim", "--params", path]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and fragment in err and "Traceback" not in err


def test_a_file_too_large_for_a_parameter_file_is_refused(tmp_path):
    from quadgen.model.parameters import MAX_PARAMETER_FILE_BYTES

    big = tmp_path / "big.toml"
    big.write_bytes(b"#" * (MAX_PARAMETER_FILE_BYTES + 1))
    with pytest.raises(ParameterError, match=f"is {MAX_PARAMETER_FILE_BYTES + 1} bytes"):
        load_parameters(big)


@pytest.mark.slow
def test_a_users_own_value_is_not_labelled_with_the_papers_table(tmp_path, capsys):
    """show, the C header and model.json name the source of each value: the paper's table where
    the value is the paper vehicle's, "this file" for a user's own mass, "computed" for a tau the
    file leaves to its formula, "replace()" for a value changed in Python."""
    import json as json_

    from quadgen.codegen.build import build

    path = tmp_path / "mine.toml"
    path.write_text(_replace("m = 0.53", "m = 0.8"))
    params = load_parameters(path)
    assert [params.origin(k) for k in ("m", "Ix", "tau", "J")] == [
        "this file",
        "Table I",
        "computed",
        "not in the paper",
    ]
    assert params.replace(Iy=6e-3).origin("Iy") == "replace()"
    assert main(["show", "--params", str(path)]) == 0
    row = next(ln for ln in capsys.readouterr().out.splitlines() if ln.strip().startswith("body.m "))
    assert "this file" in row and "Table I" not in row
    result = build(params, tmp_path / "out")
    described = {p["key"]: p["source"] for p in json_.loads((result.out_dir / "model.json").read_text())["parameters"]}
    assert described["body.m"] == "this file" and described["body.Iz"] == "Table I"
    assert described["motor.tau"] == "computed"
    header = (result.out_dir / "quadrotor.h").read_text()
    # the header lists the parameters of the model: C name, value, unit, what it is, key (source)
    assert re.search(r"\* +m += 0\.8 \[kg\]: vehicle mass; body\.m \(this file\)\n", header)
    assert re.search(r"\* +Iz += 0\.0089 \[kg\*m\^2\]: .*; body\.Iz \(Table I\)\n", header)


def test_show_gives_the_wind_as_the_file_writes_it(tmp_path, capsys):
    """One row aero.wind = [wx, wy, wz], the form of a file, not three rows aero.w_x/w_y/w_z."""
    text = preset_path("aero").read_text().replace("wind = [0.0, 0.0, 0.0]", 'wind = ["3 m/s", -1, 0]', 1)
    path = tmp_path / "wind.toml"
    path.write_text(text)
    assert main(["show", "--params", str(path)]) == 0
    rows = [ln.split() for ln in capsys.readouterr().out.splitlines() if ln.strip().startswith("aero.w")]
    assert [r[:4] for r in rows] == [["aero.wind", "[3,", "-1,", "0]"]]


def test_parameters_pickle_and_their_fingerprint_is_their_content():
    """A set pickles (Dask sends it to workers; the read-only values refused), comes back equal and
    read-only, and its fingerprint is that of its content: the same for a set made another way,
    different for another value."""
    import pickle

    for params in (load_parameters(), load_parameters("hexa").replace(m=1.2), load_parameters("aero")):
        again = pickle.loads(pickle.dumps(params))
        assert again == params and again.fingerprint == params.fingerprint
        with pytest.raises(TypeError):
            again.values["m"] = 1.0
    paper = load_parameters()
    assert paper.replace(m=0.6).replace(m=0.53).fingerprint == paper.fingerprint
    assert paper.replace(m=0.6).fingerprint != paper.fingerprint


@pytest.mark.parametrize(
    ("old", "new", "fragment"),
    [
        ("l = 0.225", 'l = "25 furlong"', "body.l = 5029.21 m is outside any multirotor (0.01 to 10 m)"),
        ("m = 0.53", 'm = "5.3 t"', "body.m = 5300 kg is outside any multirotor"),
        ("D = 0.254", 'D = "0.254 km"', "propeller.D = 254 m is outside any multirotor"),
    ],
)
def test_a_value_beyond_any_multirotor_warns(tmp_path, old, new, fragment):
    """A unit slip (an arm of 25 furlong) loads, with a warning naming the key, its SI value and
    the range of real multirotors; every shipped preset loads without one."""
    path = tmp_path / "odd.toml"
    path.write_text(_replace(old, new))
    with pytest.warns(QuadgenWarning, match=re.escape(fragment)):
        load_parameters(path)


def test_no_preset_is_implausible():
    from quadgen.model.presets import preset_names

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for name in preset_names():
            load_parameters(name)


def test_the_codegen_table_is_read_as_written_and_checked_by_codegen(tmp_path):
    """model/ carries [codegen] as written (it knows no C); quadgen.codegen.options refuses what
    would not compile, and the build does so before it writes anything."""
    from quadgen.codegen.build import build

    p = load_parameters(_write(tmp_path, _replace('prefix = "quadrotor"', 'prefix = "while"')))
    assert p.codegen["prefix"] == "while"
    with pytest.raises(ParameterError, match=r'codegen\.prefix = "while": is a C keyword'):
        codegen_options(p)
    out = tmp_path / "gen"
    with pytest.raises(ParameterError, match=r"codegen\.prefix"):
        build(p, out)
    assert not out.exists()
    for changes, key in ((dict(real="half"), "codegen.real"), (dict(substeps=True), "codegen.substeps")):
        with pytest.raises(ParameterError, match=rf"^preset:paper with .*: {re.escape(key)} = "):
            codegen_options(load_parameters().replace(**changes))
    want = CodegenOptions(prefix="q2", substeps=64, real="float")
    assert codegen_options(load_parameters().replace(real="float", substeps=64, prefix="q2")) == want
