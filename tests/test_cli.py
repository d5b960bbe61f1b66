"""The command line: --version, light imports for --help, degrees for every angle, trim's echo."""

import argparse
import json
import math
import subprocess
import sys
from importlib.metadata import version

import numpy as np
import pytest

from quadgen.sims.cli import build_parser, main

HEAVY = ("sympy", "casadi", "pint", "matplotlib", "scipy", "numpy")


def test_version(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    assert exit_.value.code == 0
    assert capsys.readouterr().out.strip() == f"quadgen {version('quadgen')}"


def test_help_and_params_import_nothing_heavy():
    """--help, <cmd> --help and params answer without SymPy, CasADi, pint or matplotlib (the
    time is measured in `quadgen bench`, not here)."""
    probe = (
        "import sys\n"
        "from quadgen.sims import cli\n"
        "for argv in (['--help'], ['simulate', 'all', '--help'], ['build', '--help'], ['params']):\n"
        "    try:\n"
        "        cli.main(argv)\n"
        "    except SystemExit:\n"
        "        pass\n"
        f"print(sorted(m for m in {HEAVY!r} if m in sys.modules))\n"
    )
    proc = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    assert proc.stdout.strip().splitlines()[-1] == "[]"


def _angle_options(parser, prefix=()):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, child in action.choices.items():
                yield from _angle_options(child, (*prefix, name))
        elif action.help and any(w in action.help for w in ("angle", "yaw", "roll", "pitch")):
            yield " ".join(prefix), action


def test_every_angle_option_takes_degrees():
    found = list(_angle_options(build_parser()))
    assert {opt for _, a in found for opt in a.option_strings} >= {"--yaw", "--roll", "--pitch"}
    for command, action in found:
        assert "[deg]" in action.help, f"{command} {action.option_strings[0]}: {action.help}"


def test_trim_yaw_in_degrees_echoed_in_text_and_json(capsys):
    assert main(["trim", "--yaw", "90", "--position", "1", "2", "3", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    psi = data["x"][data["state_names"].index("psi")]
    assert psi == pytest.approx(math.pi / 2, rel=1e-15)
    assert data["yaw_deg"] == 90 and data["position_m"] == [1, 2, 3]
    assert main(["trim", "--yaw", "90", "--position", "1", "2", "3"]) == 0
    assert "at position (1, 2, 3) m, yaw 90 deg" in capsys.readouterr().out


def test_linearize_yaw_in_degrees(capsys):
    assert main(["linearize", "--yaw", "30", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["x"][data["state_names"].index("psi")] == pytest.approx(math.radians(30), rel=1e-15)
    # Yawed hover: thrust along z_B is still vertical, so d x_ddot / d theta = g cos(psi) (eq. 9).
    A = np.array(data["A"])
    names = data["state_names"]
    g = 9.81
    assert A[names.index("x_dot"), names.index("theta")] == pytest.approx(g * math.cos(math.radians(30)), rel=1e-12)


@pytest.mark.parametrize("inputs,prefix", [("speed", "steady_state_"), ("voltage", "")])
def test_trim_json_has_current_and_power_per_rotor(inputs, prefix, tmp_path, capsys):
    """The JSON carries what the text shows: V, i and P per rotor, with P = V i."""
    from quadgen.model.presets import preset_path

    path = tmp_path / "p.toml"
    path.write_text(preset_path().read_text().replace('inputs = "speed"', f'inputs = "{inputs}"', 1))
    assert main(["trim", "--params", str(path), "--json"]) == 0
    rotors = json.loads(capsys.readouterr().out)["rotors"]
    for r in rotors:
        volts, amps, watts = (r[f"{prefix}{k}"] for k in ("voltage_V", "current_A", "electrical_power_W"))
        assert watts == pytest.approx(volts * amps, rel=1e-15) and amps > 0


def test_help_shows_no_markup(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    assert "The quadgen command line" in out and "``" not in out


def test_ctrl_c_is_one_line_exit_130(monkeypatch, capsys, tmp_path):
    """KeyboardInterrupt in any command: one line, the shell's status for SIGINT, no traceback;
    a build interrupted while it runs leaves no staging folder and no output."""
    from quadgen.codegen import build as build_module

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(build_module, "verify_c", interrupted)
    out = tmp_path / "generated"
    assert main(["build", "--out", str(out)]) == 130
    err = capsys.readouterr().err
    assert err.strip() == "quadgen: interrupted" and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []  # neither the output nor its staging folder


@pytest.mark.slow
def test_a_closed_pipe_is_a_quiet_stop(tmp_path):
    """quadgen show | head: the reader goes away after a few bytes; no traceback, and the shell's
    status for SIGPIPE (141)."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "quadgen.sims.cli", "show", "--params", "aero"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    assert proc.stdout.read(20)
    proc.stdout.close()
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == 141 and "Traceback" not in err and "BrokenPipe" not in err, err


def test_build_json_gives_the_folder_and_the_hover_by_hand(tmp_path, capsys):
    """build --json: the files in the folder, the parameter file's sha256, and the hover trim of
    the default preset against its closed form Omega = sqrt(m g / (4 b)); at hover in speed mode A
    is a chain of integrators, so every eigenvalue is 0."""
    import hashlib

    from quadgen.model import load_parameters
    from quadgen.model.parameters import preset_path

    out = tmp_path / "generated"
    assert main(["build", "--out", str(out), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["out_dir"] == str(out) and data["files"] == sorted(p.name for p in out.iterdir())
    assert data["parameter_sha256"] == hashlib.sha256(preset_path().read_bytes()).hexdigest()
    p = load_parameters()
    hover = math.sqrt(p["m"] * p["g"] / (4 * p.b))
    np.testing.assert_allclose(data["trim"]["u"], [hover] * 4, rtol=1e-12)
    assert data["verified_points"] == 64 and data["no_hover_trim"] is None
    assert all(abs(complex(*e) if isinstance(e, list) else e) == 0 for e in data["eigenvalues"])
