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
    status for SIGPIPE (141).  The output (every equation of the aero preset expanded, 125 kB)
    is larger than a pipe's 64 KiB, so that quadgen is still writing when the reader goes away:
    an output that fits may be written whole first, and then quadgen rightly exits 0."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "quadgen.sims.cli", "show", "--params", "aero", "--full"],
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


def _numeric_options(parser, path=()):
    """(command path, flag, action) of every option that parses a value, in every subcommand."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _numeric_options(sub, (*path, name))
        elif action.option_strings and action.type is not None:
            yield path, action.option_strings[-1], action


def test_every_numeric_option_of_every_command_has_a_documented_range():
    """A table-driven walk of the parser: every option that takes a number parses it with a
    Bounded range (shown in --help), which refuses 0 or a negative below it, NaN, inf and an
    absurd value, and accepts its own default (--duration 1e6 ran for minutes with 7 GB)."""
    from quadgen.sims.cli import build_parser
    from quadgen.sims.study_configs import Bounded, absolute_spreads, spreads, upset

    key_value_cases = {
        spreads: ["m=nan", "m=inf", "m=-0.1", "m=1e300", "m=1.5"],
        absolute_spreads: ["w_x=nan", "w_x=-1", "w_x=1e300"],
        upset: ["tilt=95", "offset=1e6"],
    }
    checked = 0
    for path, flag, action in _numeric_options(build_parser()):
        where = " ".join((*path, flag))
        if action.type in key_value_cases:  # NAME=VALUE lists: each value within its range
            for text in key_value_cases[action.type]:
                with pytest.raises(argparse.ArgumentTypeError):
                    action.type(text)
            checked += 1
            continue
        if not callable(action.type) or action.type is str:
            continue
        assert isinstance(action.type, Bounded), f"{where} parses numbers without a range ({action.type})"
        rng = action.type
        assert rng.text in action.help, where  # --help states it
        absurd = ["nan", "inf", "-inf", "1e300", "-1e300"]
        if rng.low is not None:
            absurd.append(repr(rng.low) if rng.low_open else repr(rng.low - 1))
        if rng.high is not None:
            absurd.append(repr(rng.high * 10 + 1))
        for text in absurd:
            with pytest.raises(argparse.ArgumentTypeError):
                rng(text)
        default = action.default
        if isinstance(default, (int, float)) and not isinstance(default, bool):
            assert rng(repr(default)) == default, where
        checked += 1
    assert checked >= 40  # every study's and command's numeric options


@pytest.mark.parametrize(
    "argv",
    [
        ["simulate", "lqr", "--duration", "1e6"],
        ["simulate", "mpc", "--horizon", "100000"],
        ["simulate", "montecarlo", "--samples", "0"],
        ["simulate", "forward", "--max-speed", "inf"],
        ["trim", "--pitch", "nan"],
        ["linearize", "--dt", "1e9"],
        ["bench", "--steps", "-1"],
    ],
)
def test_an_absurd_option_is_one_line_and_exit_2_before_any_work(argv, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"argument {argv[-2]}: '{argv[-1]}' must be" in err[0], err


@pytest.mark.parametrize(
    ("argv", "what"),
    [
        (["simulate", "lqr", "--duration", "3000"], "--duration / --control-period is 300,000, beyond 100,000"),
        (["simulate", "mpc", "--horizon", "200", "--duration", "10"], "IPOPT solves x --horizon is 40,000"),
        (["simulate", "montecarlo", "--samples", "100000"], "--samples x --mc-duration / the control period"),
        (["simulate", "forward", "--max-speed", "100", "--speed-step", "0.01"], "--max-speed / --speed-step"),
    ],
)
def test_a_run_of_many_minutes_is_refused_unless_asked_for(argv, what, capsys):
    """Work beyond about ten times the default run is refused before it starts, naming the limit
    and the way past it (--yes-long, or the study's run from Python)."""
    assert main([*argv, "--no-figures"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and what in err[0] and "pass --yes-long to run it anyway" in err[0], err
