"""PX4 geometry in and out: ``quadgen import px4`` and ``quadgen export px4``.

The PX4 files are the rotor lines of PX4's own airframes (tests/data/px4, each naming its source).
The allocator check implements PX4's formula here, as ``ActuatorEffectivenessRotors::
computeEffectivenessMatrix`` writes it (FRD; rows roll, pitch, yaw moment, then F_x, F_y, F_z;
axis normalised; thrust = CT a, moment = CT (p x a) - CT KM a), independently of quadgen's code.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from helpers import first_fast
from quadgen.model.parameters import load_parameters, preset_path
from quadgen.model.px4 import read_px4, read_thrust_model_factor
from quadgen.sims.cli import main

DATA = Path(__file__).parent / "data" / "px4"
AIRFRAMES = ("4001_quad_x", "6001_hexa_x", "10019_omnicopter")
FULL_SPEED = 900.0  # [rad/s], the command-to-speed scale given to both commands
FRD_FLU = np.diag([1.0, -1.0, -1.0])
# b and d pass through the propeller's CT and CP (b = CT rho D^4 / (2 pi)^2, ...) and back: a few
# roundings of ~1.1e-16 each.
ROUND_TRIP_RTOL = 8 * np.finfo(float).eps


def _px4_allocator(rotors) -> np.ndarray:
    columns = []
    for r in rotors:
        axis = np.array(r.axis)
        axis = axis / np.linalg.norm(axis)
        p = np.array(r.position)
        columns.append(np.concatenate([r.ct * np.cross(p, axis) - r.ct * r.km * axis, r.ct * axis]))
    return np.array(columns).T


def _import(tmp_path, name: str, *options) -> Path:
    out = tmp_path / f"{name}.toml"
    assert main(["import", "px4", str(DATA / name), "--out", str(out), *options]) == 0
    return out


@pytest.mark.parametrize("name", first_fast(AIRFRAMES))
def test_px4_geometry_round_trips_and_the_effectiveness_is_px4s(name, tmp_path, capsys):
    px4 = read_px4((DATA / name).read_text(), name)
    path = _import(tmp_path, name, "--full-speed", str(FULL_SPEED))
    params = load_parameters(path)
    assert params.n_rotors == len(px4)
    for r, g in zip(px4, params.rotors):
        assert g.position == (r.position[0], -r.position[1] + 0.0, -r.position[2] + 0.0)
        assert g.spin == (1 if r.km > 0 else -1)
        frd_axis = np.array(r.axis) / math.sqrt(sum(c * c for c in r.axis))
        np.testing.assert_allclose(FRD_FLU @ np.array(g.axis), frd_axis, rtol=2e-16, atol=2e-16)
    # b and d are PX4's: CT = b Omega_full^2, |KM| = d / b
    np.testing.assert_allclose(params.b * FULL_SPEED**2, px4[0].ct, rtol=ROUND_TRIP_RTOL)
    np.testing.assert_allclose(params.d / params.b, abs(px4[0].km), rtol=ROUND_TRIP_RTOL)

    # quadgen's E (FLU, per newton) against PX4's allocator (FRD, per unit u^2)
    E = params.effectiveness()
    ours = px4[0].ct * np.vstack([FRD_FLU @ E[3:6], FRD_FLU @ E[0:3]])
    np.testing.assert_allclose(ours, _px4_allocator(px4), rtol=1e-12, atol=1e-12 * px4[0].ct)

    capsys.readouterr()
    assert main(["export", "px4", "--params", str(path), "--full-speed", str(FULL_SPEED)]) == 0
    back = read_px4(capsys.readouterr().out, "exported")
    for r, b in zip(px4, back):
        assert b.position == r.position  # FLU -> FRD negates again: exact
        np.testing.assert_allclose(b.axis, np.array(r.axis) / math.sqrt(sum(c * c for c in r.axis)), rtol=2e-16)
        np.testing.assert_allclose([b.km, b.ct], [r.km, r.ct], rtol=ROUND_TRIP_RTOL)


def test_export_of_the_paper_x_frame_reads_back_as_its_rotors(tmp_path, capsys):
    """A shorthand frame exports its expanded rotors; importing them gives the same effectiveness."""
    params_file = tmp_path / "x.toml"
    params_file.write_text(preset_path().read_text().replace('frame = "plus"', 'frame = "x"'))
    assert main(["export", "px4", "--params", str(params_file), "--out", str(tmp_path / "x.params")]) == 0
    assert "param set-default CA_ROTOR_COUNT 4" in (tmp_path / "x.params").read_text()
    assert main(["import", "px4", str(tmp_path / "x.params"), "--out", str(tmp_path / "back.toml")]) == 0
    capsys.readouterr()
    back, x = load_parameters(tmp_path / "back.toml"), load_parameters(params_file)
    np.testing.assert_allclose(back.effectiveness(), x.effectiveness(), rtol=1e-15, atol=1e-17)


def test_thr_mdl_fac_and_the_full_speed_round_trip_as_the_motor_command_thrust_model(tmp_path, capsys):
    """PX4's THR_MDL_FAC is [motor] thrust_model_factor both ways, and --full-speed is written as
    [motor] full_speed, so that the motor_command model's thrust at full command is PX4's CT:
    b Omega_full^2 (f 1 + (1 - f) 1) = CT."""
    airframe = tmp_path / "curved.params"
    airframe.write_text((DATA / "6001_hexa_x").read_text() + "param set-default THR_MDL_FAC 0.3\n")
    path = _import(tmp_path, "6001_hexa_x", "--full-speed", str(FULL_SPEED))
    assert load_parameters(path)["thrust_model_factor"] == 1.0  # the base's where it is not set
    default = tmp_path / "default.params"  # PX4's default 0, in every parameter dump: not a measurement
    default.write_text((DATA / "6001_hexa_x").read_text() + "param set-default THR_MDL_FAC 0\n")
    assert main(["import", "px4", str(default), "--out", str(tmp_path / "default.toml")]) == 0
    assert load_parameters(tmp_path / "default.toml")["thrust_model_factor"] == 1.0
    assert "THR_MDL_FAC = 0 is PX4's default" in (tmp_path / "default.toml").read_text()
    out = tmp_path / "curved.toml"
    assert main(["import", "px4", str(airframe), "--out", str(out), "--full-speed", str(FULL_SPEED)]) == 0
    params = load_parameters(out)
    assert params["thrust_model_factor"] == 0.3 and params["full_speed"] == FULL_SPEED
    ct = read_px4(airframe.read_text(), "curved")[0].ct
    np.testing.assert_allclose(params.b * params["full_speed"] ** 2, ct, rtol=ROUND_TRIP_RTOL)
    capsys.readouterr()
    assert main(["export", "px4", "--params", str(out)]) == 0  # the file's full_speed by default
    exported = capsys.readouterr().out
    assert read_thrust_model_factor(exported, "exported") == 0.3
    np.testing.assert_allclose(read_px4(exported, "exported")[0].ct, ct, rtol=ROUND_TRIP_RTOL)


def test_a_thr_mdl_fac_outside_the_unit_interval_is_one_line(tmp_path, capsys):
    path = tmp_path / "bad.params"
    path.write_text((DATA / "6001_hexa_x").read_text() + "param set-default THR_MDL_FAC 1.2\n")
    assert main(["import", "px4", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "THR_MDL_FAC = 1.2: PX4's thrust model factor is in [0, 1]" in err


def test_import_without_full_speed_keeps_the_base_propeller_and_says_so(tmp_path):
    path = _import(tmp_path, "6001_hexa_x")
    text = path.read_text()
    assert "are not used (no --full-speed)" in text and "PX4 does not describe the mass" in text
    params = load_parameters(path)
    assert params.b == load_parameters().b and params.options.rotation == "exact"


@pytest.mark.parametrize(
    "lines,message",
    [
        ("param set-default CA_ROTOR0_PX 0.1\n", "no CA_ROTOR_COUNT"),
        ("param set-default CA_ROTOR_COUNT 0\n", "CA_ROTOR_COUNT = 0: quadgen takes 1 to 16 rotors"),
        ("param set-default CA_ROTOR_COUNT 1\nparam set-default CA_ROTOR0_KM 0\n", "CA_ROTOR0_KM = 0: no spin"),
        (
            "param set-default CA_ROTOR_COUNT 2\nparam set-default CA_ROTOR0_PX 0.2\nparam set-default CA_ROTOR1_CT 5\n",
            "the rotors have different |KM| (0.05) or CT (5, 6.5)",
        ),
    ],
)
def test_bad_px4_files_are_one_line(lines, message, tmp_path, capsys):
    path = tmp_path / "bad.params"
    path.write_text(lines)
    assert main(["import", "px4", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err, err


def test_a_parameter_dump_is_read_too(tmp_path):
    """QGroundControl's .params lines: vehicle, component, name, value, type (tab separated)."""
    dump = "\n".join(
        [
            "# Onboard parameters",
            "1\t1\tCA_ROTOR_COUNT\t4\t6",
            *(
                f"1\t1\tCA_ROTOR{i}_{k}\t{v}\t9"
                for i, (x, y, km) in enumerate(
                    [(0.15, 0.15, 0.05), (-0.15, -0.15, 0.05), (0.15, -0.15, -0.05), (-0.15, 0.15, -0.05)]
                )
                for k, v in (("PX", x), ("PY", y), ("KM", km))
            ),
        ]
    )
    assert read_px4(dump, "dump") == read_px4((DATA / "4001_quad_x").read_text(), "file")
