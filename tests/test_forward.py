"""The forward-flight study (sims/forward.py): trims against speed and the power curve."""

import json
from pathlib import Path

import numpy as np
import pytest

from quadgen.codegen.functions import build_functions
from quadgen.codegen.trim import solve_hover, solve_trim
from quadgen.model import build_model
from quadgen.model.parameters import load_parameters
from quadgen.sims import forward
from quadgen.sims.cli import main
from quadgen.sims.study_configs import ForwardConfig


def test_isotropic_drag_sweep_follows_the_hand_solution():
    """C_D = c I alone: tan(theta) = c v^2 / (m g) at every speed of the sweep (by hand, see
    test_aero_trim); the trim residual 1e-12 m/s^2 bounds the angle error to ~1e-13 rad."""
    c = 0.02
    params = load_parameters().replace(rotation="exact", c_Dx=c, c_Dy=c, c_Dz=c)
    result = forward.run(ForwardConfig(params, max_speed=15.0, step=1.5))
    assert result.aero_source == params.source
    mg = params["m"] * params["g"]
    want = np.degrees(np.arctan(c * result.speeds**2 / mg))
    np.testing.assert_allclose(result.pitch_deg, want, rtol=0, atol=1e-8)
    thrust = params.b * (result.rotor_speeds**2).sum(axis=1)
    np.testing.assert_allclose(thrust, np.hypot(mg, c * result.speeds**2), rtol=1e-12)


def test_power_curve_and_the_voltage_limit_of_the_aero_preset(tmp_path):
    params = load_parameters("aero")
    assert params.options.rotation == "quaternion"  # the sweep runs in the preset's own form
    result = forward.run(ForwardConfig(params, max_speed=25.0, step=1.0))
    fns = build_functions(build_model(params))
    hover = solve_hover(fns)
    assert result.power[0] == pytest.approx(hover.electrical_power, rel=1e-12)
    # The classic power curve: less power than hover at moderate speed, more when fast.
    assert 0 < result.min_power_speed < 15 and result.power.min() < result.power[0] < result.power[15]
    # The limit is the first speed whose largest voltage exceeds V_nom.
    over = result.voltages.max(axis=1) > params["V_nom"]
    first = int(np.argmax(over))
    assert over.any() and not over[:first].any() and result.limit_speed == result.speeds[first]
    assert "more than motor.V_nom = 12 V" in result.limit_reason
    # A point of the sweep against a trim solved on its own (continuation from hover)
    direct = solve_trim(fns, velocity=(12.0, 0.0, 0.0))
    np.testing.assert_allclose(result.rotor_speeds[12], [r.speed for r in direct.rotors], rtol=1e-10)
    assert all(Path(p).is_file() for p in forward.plot(result, tmp_path))


def test_a_file_without_aero_takes_the_aero_preset_coefficients(paper_params):
    params, source = forward.aero_parameters(paper_params)
    assert params.aero and params.options.rotation == "exact" and "preset:aero" in source
    assert params["m"] == paper_params["m"]


@pytest.mark.slow
def test_cli_forward(tmp_path, capsys):
    assert main(["simulate", "forward", "--max-speed", "4", "--speed-step", "2", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "least power" in out and (tmp_path / "forward.png").is_file()
    assert main(["simulate", "forward", "--max-speed", "0"]) == 2
    capsys.readouterr()
    assert (
        main(
            [
                "simulate",
                "forward",
                "--params",
                "aero",
                "--max-speed",
                "10",
                "--speed-step",
                "5",
                "--out",
                str(tmp_path / "aero"),
                "--json",
            ]
        )
        == 0
    )
    sweep = json.loads(capsys.readouterr().out)
    assert (
        sweep["aero_source"] == "preset:aero" and 20 < sweep["pitch_deg"][-1] < 22
    )  # 21.0 deg at 10 m/s (docs/explanation/studies.md)
