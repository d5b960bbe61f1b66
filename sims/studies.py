"""The registry behind ``quadgen simulate``: each study's help, config and module.

Every study module exposes ``run(config) -> result``, ``plot(result, folder)`` and
``summary_table(result)``; this module turns command-line options into configs and writes the
output (default ``results/``).  Study modules are imported only when their study runs, so
building the command line stays light.
"""

from __future__ import annotations

import importlib
import json
from dataclasses import dataclass
from pathlib import Path

from quadgen.model.errors import QuadgenError
from quadgen.sims.study_configs import (
    FailureConfig,
    FlipConfig,
    ForwardConfig,
    LqrConfig,
    MonteCarloConfig,
    MotorStepConfig,
    MpcConfig,
    PaperStudiesConfig,
    TiltConfig,
    config_from_args,
)

DEFAULT_OUT = "results"


@dataclass(frozen=True)
class StudyEntry:
    name: str
    help: str
    config: type
    module: str  # imported when the study runs
    # Whether the study compares the three rotational forms, the paper's among them: then it
    # needs the paper's quadrotor (frame = "plus" | "x"), which the paper form is.
    paper_quadrotor_only: bool = False

    def refusal(self, params) -> str | None:
        """Why the study cannot fly ``params`` (one line), or None."""
        if self.paper_quadrotor_only and not params.is_shorthand_frame:
            return (
                f"simulate {self.name} compares the three rotational forms, the paper's among them, and the paper "
                f'form models the paper\'s quadrotor only (frame = "plus" | "x"); {params.source} has '
                f"{params.n_rotors} [[rotor]] tables"
            )
        return None


STUDIES = {
    "paper": StudyEntry(
        "paper",
        "the paper's four vertical studies, with the BN12 motor in the loop",
        PaperStudiesConfig,
        "quadgen.sims.paper_studies",
    ),
    "tilt": StudyEntry(
        "tilt",
        "tilt and hold: lateral motion against a = g tan(theta), the three rotational forms",
        TiltConfig,
        "quadgen.sims.tilt",
        paper_quadrotor_only=True,
    ),
    "motor": StudyEntry(
        "motor",
        "voltage step on one motor: speed and current against the linearisation",
        MotorStepConfig,
        "quadgen.sims.motor_step",
    ),
    "lqr": StudyEntry(
        "lqr",
        "LQR recovery at hover (or in steady flight, --velocity) on the nonlinear model through the generated C",
        LqrConfig,
        "quadgen.sims.lqr_hover",
    ),
    "failure": StudyEntry(
        "failure",
        "a rotor fails in hover: the LQR redesigned on the remaining rotors after a detection delay",
        FailureConfig,
        "quadgen.sims.failure",
    ),
    "mpc": StudyEntry(
        "mpc",
        "nonlinear MPC (CasADi, IPOPT) of a point-to-point move against the clipped LQR",
        MpcConfig,
        "quadgen.sims.mpc",
    ),
    "montecarlo": StudyEntry(
        "montecarlo",
        "Monte Carlo robustness of the LQR on perturbed vehicles, on Dask",
        MonteCarloConfig,
        "quadgen.sims.montecarlo",
    ),
    "forward": StudyEntry(
        "forward",
        "forward flight: pitch, rotor speeds and the power curve of the steady-flight trim from 0 to 15 m/s",
        ForwardConfig,
        "quadgen.sims.forward",
    ),
    "flip": StudyEntry(
        "flip",
        "a 360 deg flip through theta = 90 deg: quaternion form against the Euler forms",
        FlipConfig,
        "quadgen.sims.flip",
        paper_quadrotor_only=True,
    ),
}


def run_study(name: str, params, args, out: Path | None, as_json: bool) -> dict:
    """Run, plot into ``out``, print; returns the study's JSON-ready dict (with its figure paths
    and ``trajectories``, the ``.npz`` of every array of the result).

    With ``out`` None (``--no-figures``) nothing is plotted or written, the figure lists are
    empty and matplotlib (the studies extra) is not needed.  ``args.format`` is the figures'
    format (png, svg or pdf).
    """
    from quadgen.sims import figures_io
    from quadgen.sims.progress import for_command_line

    if out is not None:
        figures_io.require_matplotlib()  # before the study's work, not after it
    entry = STUDIES[name]
    refusal = entry.refusal(params)
    if refusal is not None:
        raise QuadgenError(refusal)
    module = importlib.import_module(entry.module)
    progress = for_command_line(as_json)  # quiet under --json; lines, and bars on a terminal
    config = config_from_args(entry.config, params, args)
    long_run = getattr(config, "long_run", lambda: None)()
    if long_run is not None and not getattr(args, "yes_long", False):
        raise QuadgenError(
            f"simulate {name}: {long_run}; pass --yes-long to run it anyway, or call {entry.module}.run from Python"
        )
    result = module.run(config, progress=progress)
    fmt = getattr(args, "format", "png")
    figures = [] if out is None else module.plot(result, figures_io.FigureFolder(Path(out), fmt))
    data = result.as_dict()
    data.setdefault("figures", figures)  # the paper studies list theirs per study as well
    data["trajectories"] = None if out is None else figures_io.save_arrays(result, out, name)
    if not as_json:
        print(module.summary_table(result))
        print("figures: " + (", ".join(figures) if out is not None else "none (--no-figures)"))
        if data["trajectories"]:
            print(f"trajectories: {data['trajectories']} (numpy .npz, every array of the result by name)")
    return data


def dump(data) -> str:
    return json.dumps(data, indent=2)
