"""The forward-flight study (sims/forward.py): trims against speed and the power curve."""

import json
from pathlib import Path

import numpy as np
import pytest

from quadgen.codegen.functions import build_functions
from quadgen.codegen.trim import solve_hover, solve_trim
from quadgen.model import build_model
from quadgen.model.errors import QuadgenError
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


@pytest.mark.slow
def test_a_coarse_sweep_stays_on_the_branch_of_forward_turning_rotors():
    """Steps of 10 m/s (Newton jumped from 20 to 30 m/s onto the mirror branch, rotors at -254
    rad/s, and reported 2.4 W at 30 m/s): the trims equal those solved on their own, with
    continuation from hover, and every rotor turns forward."""
    params = load_parameters("aero")
    result = forward.run(ForwardConfig(params, max_speed=30.0, step=10.0))
    fns = build_functions(build_model(params))
    assert np.all(result.rotor_speeds > 0)
    direct = solve_trim(fns, velocity=(30.0, 0.0, 0.0))
    np.testing.assert_allclose(result.rotor_speeds[-1], [r.speed for r in direct.rotors], rtol=1e-9)


def test_a_trim_on_rotors_turning_backwards_is_refused():
    """b Omega^2 is even in Omega: from a guess of rotors at -Omega_h Newton finds the mirror hover,
    which is no trim of a vehicle whose rotors do not reverse."""
    fns = build_functions(build_model(load_parameters()))
    hover = solve_hover(fns)
    with pytest.raises(QuadgenError, match=r"converged to rotors turning backwards \(Omega_1 = -"):
        solve_trim(fns, initial_guess=(hover.x, -hover.u))


@pytest.mark.slow
def test_a_sweep_that_ends_early_reports_the_table_up_to_there(monkeypatch):
    """A trim that does not converge ends the sweep: the table keeps the speeds before it, and
    the summary and JSON say where and why (it printed nothing)."""
    real = forward.solve_trim

    def failing(functions, velocity, **kw):
        if velocity[0] >= 2.5:
            raise QuadgenError("flight trim at v = (3, 0, 0) m/s did not converge (residual 1e-11 > 1e-12)")
        return real(functions, velocity=velocity, **kw)

    monkeypatch.setattr(forward, "solve_trim", failing)
    result = forward.run(ForwardConfig(load_parameters("aero"), max_speed=5.0, step=1.0))
    assert result.speeds.tolist() == [0.0, 1.0, 2.0] and result.rotor_speeds.shape == (3, 4)
    assert result.stopped.startswith("no trim at 3 m/s: flight trim at v = (3, 0, 0) m/s did not converge")
    assert "the sweep ends early, before 5 m/s: no trim at 3 m/s" in forward.summary_table(result)
    assert json.loads(json.dumps(result.as_dict()))["stopped"] == result.stopped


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
