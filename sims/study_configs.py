"""What each study can be asked: its config dataclass, and the command-line options built from it.

Each option is written once, as a dataclass field with :func:`option` metadata: its flag, its
parser and its help text.  ``quadgen simulate <study> --help`` and the configs read the same
fields, so a default cannot drift.  The module is light (no SymPy, CasADi or matplotlib), so
that ``quadgen --help`` answers at once.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable

if TYPE_CHECKING:  # pragma: no cover - annotations only
    from quadgen.model.parameters import Parameters


# --- argument parsers (argparse ``type=``): one line on a bad value -------------------------
def finite_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r} must be a finite number")
    return value


def positive_float(text: str) -> float:
    value = finite_float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be a finite number > 0")
    return value


def positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r} must be >= 1")
    return value


def option(default, flag: str, parse: Callable | None, help: str, **argparse_kw):
    """A config field that is also a command-line option ``--flag`` of its study.

    ``parse`` is the argparse type (None for a switch, see ``action`` in ``argparse_kw``);
    ``help`` names the unit in brackets.  The default is shown in ``--help``.
    """
    meta = {"flag": flag, "parse": parse, "help": help, "argparse": argparse_kw}
    return field(default=default, metadata={"cli": meta})


def cli_options(config_class) -> list[tuple[str, dict]]:
    """``(field name, metadata)`` of every option of a config class, in field order."""
    return [(f.name, {**f.metadata["cli"], "default": f.default})
            for f in dataclasses.fields(config_class) if "cli" in f.metadata]


def _shown(default) -> str:
    if default is None:
        return "automatic"
    if isinstance(default, bool):
        return "on" if default else "off"
    return f"{default:g}" if isinstance(default, float) else str(default)


def _dest(flag: str) -> str:
    return f"option:{flag}"


def add_options(parser: argparse.ArgumentParser, config_class, seen: dict[str, tuple[str, Callable | None]]) -> None:
    """Add the options of ``config_class`` to ``parser``.

    ``seen`` maps flag -> (config class name, parser) of the options already added.  Two
    studies may share a flag (``--duration`` of the LQR and MPC studies) when both parse it the
    same way: ``simulate all --duration 2`` then sets both, and each study that is not given
    the flag keeps its own default.  The same flag with a different parser is a clash.
    """
    for name, meta in cli_options(config_class):
        flag = meta["flag"]
        if flag in seen:
            owner, parse = seen[flag]
            if parse is not meta["parse"] or parse is None:
                raise ValueError(f"--{flag} is declared by both {owner} and {config_class.__name__}, "
                                 "with different parsers")
            continue
        seen[flag] = (config_class.__name__, meta["parse"])
        kw = dict(meta["argparse"])
        if meta["parse"] is not None:
            kw["type"] = meta["parse"]
            if "choices" not in kw:
                kw.setdefault("metavar", flag.upper().replace("-", "_"))
        shown = "" if kw.get("action") else f" (default {_shown(meta['default'])})"
        parser.add_argument(f"--{flag}", dest=_dest(flag), default=argparse.SUPPRESS,
                            help=meta["help"] + shown, **kw)


def config_from_args(config_class, params, args):
    """A config from the options given on the command line (absent ones keep their default)."""
    given = {}
    for name, meta in cli_options(config_class):
        if hasattr(args, _dest(meta["flag"])):
            given[name] = getattr(args, _dest(meta["flag"]))
    return config_class(params, **given)


# --- the studies' configs --------------------------------------------------------------------
@dataclass(frozen=True)
class PaperStudiesConfig:
    """The paper's section IV studies.  ``max_t_end`` [s] shortens every horizon (tests);
    ``dt`` [s] is the output spacing; rtol, atol are CVODES's tolerances."""

    params: "Parameters"
    dt: float = 0.01
    max_t_end: float | None = None
    motor_in_the_loop: bool = option(True, "no-motor", None, "skip the motor-in-the-loop runs",
                                     action="store_false")
    rtol: float = 1e-12
    atol: float = 1e-12


@dataclass(frozen=True)
class TiltConfig:
    """Tilt and hold, and the manoeuvre to the same attitude from level."""

    params: "Parameters"
    roll_deg: float = option(0.0, "roll", finite_float, "roll angle to hold [deg]")
    pitch_deg: float = option(10.0, "pitch", finite_float, "pitch angle to hold [deg]")
    hold_time: float = option(5.0, "time", positive_float, "hold time [s]")
    rotate_time: float = 0.5  # [s] of the bang-bang manoeuvre from level
    dt: float = 0.01  # [s] output spacing


@dataclass(frozen=True)
class MotorStepConfig:
    """A voltage step on one motor from hover."""

    params: "Parameters"
    motor: int = option(1, "motor", int, "which motor", choices=(1, 2, 3, 4))
    step_volts: float = option(0.5, "step", finite_float,
                               "voltage step above hover [V]; at least minus the hover voltage, since the "
                               "rotor does not reverse")
    duration: float | None = None  # [s]; default 8 of the motor's slowest time constants
    samples: int = 800


@dataclass(frozen=True)
class LqrConfig:
    """Discrete LQR hover recovery closed on the generated C.

    ``control_period`` [s] is the LQR's sample time; the C model integrates it in equal RK4
    steps of at most ``dt`` [s], which must not exceed the model's largest stable RK4 step
    (default: half of it, rounded down to one significant digit).
    """

    params: "Parameters"
    dt: float | None = option(None, "dt", positive_float,
                              "RK4 step of the simulation [s], at most the model's largest stable step")
    control_period: float = option(0.01, "control-period", positive_float, "LQR sample time [s]")
    duration: float = option(10.0, "duration", positive_float, "run length [s] (lqr: 10 s, mpc: 4 s)")
    roll_deg: float = 15.0
    pitch_deg: float = -10.0
    offset: tuple[float, float, float] = (1.0, -1.0, 0.5)  # [m] initial position error
    position_weight: float = 10.0
    angle_weight: float = 10.0
    input_weight: float = 1e-4  # per unit^2 of each input (rad/s or V)
    velocity_weight: float = 1.0


@dataclass(frozen=True)
class MpcConfig:
    """Nonlinear MPC of a point-to-point move from hover, closed on the generated C.

    Every ``control_period`` [s] IPOPT solves a direct multiple-shooting problem of ``horizon``
    intervals over the model's RK4 step; the plant is integrated in the RK4 steps of the LQR
    study (:func:`quadgen.sims.lqr_hover.integration_step`), which also sets the steps inside
    one shooting interval.  ``dx, dy, dz`` [m] is the move.  The weights are the LQR study's.
    """

    params: "Parameters"
    horizon: int = option(10, "horizon", positive_int, "MPC horizon [control periods]")
    duration: float = option(4.0, "duration", positive_float, "run length [s] (lqr: 10 s, mpc: 4 s)")
    dx: float = option(0.0, "dx", finite_float, "MPC move along x [m]")
    dy: float = option(2.0, "dy", finite_float, "MPC move along y [m]")
    dz: float = option(1.0, "dz", finite_float, "MPC move along z (up) [m]")
    control_period: float = 0.05  # [s]; a multiple of the LQR study's control period
    settle_radius: float = 0.05  # [m] "reached": the position error stays within this radius
    input_weight_ratio: float = 0.1  # the MPC's R over the LQR's: bolder, so that the limits are reached
    ipopt_tol: float = 1e-6
    max_iter: int = 100


STUDY_CONFIGS = {"paper": PaperStudiesConfig, "tilt": TiltConfig, "motor": MotorStepConfig, "lqr": LqrConfig,
                 "mpc": MpcConfig}
