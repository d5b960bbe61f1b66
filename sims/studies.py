"""The registry behind ``quadgen simulate``: each study's config, ``run``, ``plot`` and table.

Every study module exposes ``run(config) -> result`` and ``plot(result, folder)``; this module
turns command-line options into configs and writes the output (default ``results/``).
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from quadgen.sims import lqr_hover, motor_step, paper_studies, tilt

DEFAULT_OUT = "results"


@dataclass(frozen=True)
class StudyEntry:
    name: str
    help: str
    make_config: Callable  # (params, args) -> config
    module: object


# Command-line option -> config field.  Options not given are absent from ``args``
# (argparse.SUPPRESS), so every default lives once, in the config dataclass.
OPTION_FIELDS = {
    "paper": {},
    "tilt": {"roll": "roll_deg", "pitch": "pitch_deg", "time": "hold_time"},
    "motor": {"motor": "motor", "step": "step_volts"},
    "lqr": {"dt": "dt", "duration": "duration"},
}


def _given(args, name: str) -> dict:
    return {field: getattr(args, opt) for opt, field in OPTION_FIELDS[name].items() if hasattr(args, opt)}


def _paper_config(params, args):
    return paper_studies.PaperStudiesConfig(params, motor_in_the_loop=not getattr(args, "no_motor", False))


def _tilt_config(params, args):
    return tilt.TiltConfig(params, **_given(args, "tilt"))


def _motor_config(params, args):
    return motor_step.MotorStepConfig(params, **_given(args, "motor"))


def _lqr_config(params, args):
    return lqr_hover.LqrConfig(params, **_given(args, "lqr"))


def config_default(name: str, option: str):
    """The default of a study option, read from its config dataclass (for --help)."""
    config = {"tilt": tilt.TiltConfig, "motor": motor_step.MotorStepConfig, "lqr": lqr_hover.LqrConfig}[name]
    return config.__dataclass_fields__[OPTION_FIELDS[name][option]].default


STUDIES = {
    "paper": StudyEntry("paper", "the paper's four vertical studies, with the motor in the loop", _paper_config, paper_studies),
    "tilt": StudyEntry("tilt", "tilt and hold: lateral motion against a = g tan(theta)", _tilt_config, tilt),
    "motor": StudyEntry("motor", "voltage step on one motor against the linearisation", _motor_config, motor_step),
    "lqr": StudyEntry("lqr", "LQR hover recovery on the nonlinear model through the generated C", _lqr_config, lqr_hover),
}


def run_study(name: str, params, args, out: Path, as_json: bool) -> dict:
    """Run, plot, print; returns the study's JSON-ready dict (with its figure paths)."""
    entry = STUDIES[name]
    progress = lambda msg: print(msg, file=sys.stderr, flush=True)  # noqa: E731
    result = entry.module.run(entry.make_config(params, args), progress=progress)
    figures = entry.module.plot(result, out)
    data = result.as_dict()
    data.setdefault("figures", figures)  # the paper studies list theirs per study as well
    if not as_json:
        print(entry.module.summary_table(result))
        print("figures: " + ", ".join(figures))
    return data


def main_for(name: str):
    """A ``main(argv=None)`` for a study module: ``quadgen simulate <name> ...``."""

    def main(argv: list[str] | None = None) -> int:
        from quadgen.sims.cli import main as cli_main

        return cli_main(["simulate", name, *(argv or [])])

    return main


def dump(data) -> str:
    return json.dumps(data, indent=2)
