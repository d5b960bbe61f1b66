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
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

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


def _int_at_least(text: str, lowest: int) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < lowest:
        raise argparse.ArgumentTypeError(f"{text!r} must be >= {lowest}")
    return value


def positive_int(text: str) -> int:
    return _int_at_least(text, 1)


def non_negative_int(text: str) -> int:
    return _int_at_least(text, 0)


@dataclass(frozen=True)
class Bounded:
    """An argparse ``type=`` for a number in a documented range: finite, within [low, high] (low
    excluded with ``low_open``), an integer with ``integer``.  Every numeric option has one, so
    that 0, a negative, NaN, inf or an absurd value is refused in one line before any work; the
    range is shown in ``--help`` (:attr:`text`)."""

    low: float | None
    high: float | None
    unit: str = ""
    integer: bool = False
    low_open: bool = False

    @property
    def text(self) -> str:
        unit = f" {self.unit}" if self.unit else ""
        kind = "an integer" if self.integer else "a number"
        if self.low is None:
            return f"{kind} <= {self.high:g}{unit}"
        if self.high is None:
            return f"{kind} {'>' if self.low_open else '>='} {self.low:g}{unit}"
        if self.low_open:
            return f"{kind} > {self.low:g} and <= {self.high:g}{unit}"
        return f"{kind} from {self.low:g} to {self.high:g}{unit}"

    def __call__(self, text: str):
        number = _int_at_least(text, -(2**63)) if self.integer else finite_float(text)
        return self.check(number, repr(text))

    def check(self, number, what: str):
        """``number`` if it lies in the range, else ArgumentTypeError naming ``what``."""
        below = self.low is not None and (number <= self.low if self.low_open else number < self.low)
        if below or (self.high is not None and number > self.high):
            raise argparse.ArgumentTypeError(f"{what} must be {self.text}")
        return number


# The ranges of the studies' and commands' options (one object per flag, so that studies sharing
# a flag share its parser).  Beyond them a run is not meaningful on a multirotor model.
DURATION = Bounded(0.0, 3600.0, "s", low_open=True)
STEP = Bounded(0.0, 1.0, "s", low_open=True)  # an RK4 step or a control period
ANGLE = Bounded(-89.0, 89.0, "deg")  # a held roll or pitch: within the Euler angles' range
ROTOR = Bounded(1, 16, integer=True)  # a rotor's number (quadgen.model.airframe.MAX_ROTORS)
SPEED = Bounded(-100.0, 100.0, "m/s")  # a velocity component
DISTANCE = Bounded(-1000.0, 1000.0, "m")  # a move or a position component

# Work beyond which a study would run for minutes on a 2-core machine: it is refused before it
# starts unless asked for (``--yes-long``, or the study's ``run`` from Python).  Each is 10 to 100
# times the default run.
LONG_RUN_PERIODS = 100_000  # LQR and failure: control periods of a run (1,000 s at 10 ms)
LONG_RUN_SOLVES = 10_000  # MPC: IPOPT solves x horizon intervals (the default is 80 x 10)
LONG_RUN_VEHICLE_PERIODS = 5_000_000  # Monte Carlo: samples x control periods (default 1,000 x 500)
LONG_RUN_TRIMS = 2_000  # forward sweep: trims (the default is 31)


def _long(work: float, limit: float, what: str) -> str | None:
    return None if work <= limit else f"{what} is {work:,.0f}, beyond {limit:,.0f}: a run of many minutes"


def option(default, flag: str, parse: Callable | None, help: str, **argparse_kw):
    """A config field that is also a command-line option ``--flag`` of its study.

    ``parse`` is the argparse type (None for a switch, see ``action`` in ``argparse_kw``);
    ``help`` names the unit in brackets.  The default is shown in ``--help``.
    """
    meta = {"flag": flag, "parse": parse, "help": help, "argparse": argparse_kw}
    return field(default=default, metadata={"cli": meta})


def cli_options(config_class) -> list[tuple[str, dict]]:
    """``(field name, metadata)`` of every option of a config class, in field order."""
    return [
        (f.name, {**f.metadata["cli"], "default": f.default})
        for f in dataclasses.fields(config_class)
        if "cli" in f.metadata
    ]


def _shown(default) -> str:
    if default is None:
        return "automatic"
    if isinstance(default, tuple) and not default:
        return "none"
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
    for _name, meta in cli_options(config_class):
        flag = meta["flag"]
        if flag in seen:
            owner, parse = seen[flag]
            if parse is not meta["parse"] or parse is None:
                raise ValueError(
                    f"--{flag} is declared by both {owner} and {config_class.__name__}, with different parsers"
                )
            continue
        seen[flag] = (config_class.__name__, meta["parse"])
        kw = dict(meta["argparse"])
        if meta["parse"] is not None:
            kw["type"] = meta["parse"]
            if "choices" not in kw:
                kw.setdefault("metavar", flag.upper().replace("-", "_"))
        shown = (
            ""
            if kw.get("action") == "store_false" or kw.get("action") == "store_true"
            else (f" (default {_shown(meta['default'])})")
        )
        if isinstance(meta["parse"], Bounded):
            shown += f"; {meta['parse'].text}"
        parser.add_argument(f"--{flag}", dest=_dest(flag), default=argparse.SUPPRESS, help=meta["help"] + shown, **kw)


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

    params: Parameters
    dt: float = 0.01
    max_t_end: float | None = None
    motor_in_the_loop: bool = option(True, "no-motor", None, "skip the motor-in-the-loop runs", action="store_false")
    rtol: float = 1e-12
    atol: float = 1e-12


@dataclass(frozen=True)
class TiltConfig:
    """Tilt and hold, and the manoeuvre to the same attitude from level."""

    params: Parameters
    roll_deg: float = option(0.0, "roll", ANGLE, "roll angle to hold [deg]")
    pitch_deg: float = option(10.0, "pitch", ANGLE, "pitch angle to hold [deg]")
    hold_time: float = option(5.0, "time", Bounded(0.0, 600.0, "s", low_open=True), "hold time [s]")
    rotate_time: float = 0.5  # [s] of the bang-bang manoeuvre from level
    dt: float = 0.01  # [s] output spacing


@dataclass(frozen=True)
class MotorStepConfig:
    """A voltage step on one motor from hover."""

    params: Parameters
    motor: int = option(1, "motor", ROTOR, "which motor (1 to the number of rotors)")
    step_volts: float = option(
        0.5,
        "step",
        Bounded(-100.0, 100.0, "V"),
        "voltage step above hover [V]; at least minus the hover voltage, since the rotor does not reverse",
    )
    duration: float | None = None  # [s]; default 8 of the motor's slowest time constants
    samples: int = 800


@dataclass(frozen=True)
class LqrConfig:
    """Discrete LQR recovery closed on the generated C, at hover or in steady flight.

    ``control_period`` [s] is the LQR's sample time; the C model integrates it in equal RK4
    steps of at most ``dt`` [s], which must not exceed the model's largest stable RK4 step
    (default: half of it, rounded down to one significant digit).  ``velocity`` [m/s] (inertial)
    designs and flies the LQR about the steady-flight trim at that velocity instead of hover
    (docs/conventions.md "Trim in steady flight"); the reference then moves, x*(t) = x* + v t.
    """

    params: Parameters
    velocity: tuple[float, float, float] = option(
        (0.0, 0.0, 0.0),
        "velocity",
        SPEED,
        "design and fly the LQR about the steady-flight trim at this inertial velocity [m/s] (lqr only)",
        nargs=3,
        metavar=("VX", "VY", "VZ"),
    )
    dt: float | None = option(
        None, "dt", STEP, "RK4 step of the simulation [s], at most the model's largest stable step"
    )
    control_period: float = option(0.01, "control-period", STEP, "LQR sample time [s]")
    duration: float = option(10.0, "duration", DURATION, "run length [s] (lqr: 10 s, mpc: 4 s)")
    failed_rotor: tuple[int, ...] = option(
        (),
        "failed-rotor",
        ROTOR,
        "rotor K stops: its input is held at 0 (no thrust or moment but [aero] k_h's lumped lift); the trim, the design and the flight do without it (repeatable)",
        action="append",
    )
    hold_roll_deg: float | None = option(
        None, "hold-roll", ANGLE, "trim at this roll angle [deg] (fully actuated airframes)"
    )
    hold_pitch_deg: float | None = option(
        None, "hold-pitch", ANGLE, "trim at this pitch angle [deg] (fully actuated airframes)"
    )
    roll_deg: float = option(15.0, "roll", ANGLE, "initial roll upset [deg] (lqr)")
    pitch_deg: float = option(-10.0, "pitch", ANGLE, "initial pitch upset [deg] (lqr)")
    offset: tuple[float, float, float] = option(
        (1.0, -1.0, 0.5), "offset", DISTANCE, "initial position error [m] (lqr)", nargs=3, metavar=("DX", "DY", "DZ")
    )

    def long_run(self) -> str | None:
        """Why this run would take many minutes (``LONG_RUN_PERIODS``), or None."""
        return _long(self.duration / self.control_period, LONG_RUN_PERIODS, "--duration / --control-period")

    @property
    def held_attitude(self) -> tuple[float, float] | None:
        """(roll, pitch) [rad] of the trim where --hold-roll or --hold-pitch is given, else None."""
        if self.hold_roll_deg is None and self.hold_pitch_deg is None:
            return None
        return (math.radians(self.hold_roll_deg or 0.0), math.radians(self.hold_pitch_deg or 0.0))

    position_weight: float = 10.0
    angle_weight: float = 10.0
    input_weight: float = 1e-4  # per unit^2 of each input (rad/s or V; a motor command as Omega_full u)
    velocity_weight: float = 1.0


@dataclass(frozen=True)
class FailureConfig:
    """A rotor fails in hover; after a detection delay the LQR is redesigned on the rest.

    Until ``fail_time`` [s] the LQR of the healthy hover flies (the LQR study's weights and
    control period, inputs clipped to the actuator limits); then rotor ``rotor`` gives no force and
    no moment (its input is held at 0).  ``detection_delay`` [s] later the controller is redesigned
    about the hover trim without that rotor, where one exists (docs/conventions.md "Trim with N
    rotors") and its linearisation can be stabilised; where none exists (a quadrotor), or its
    linearisation cannot (the tilted hexa without rotor 1), the healthy LQR flies on.
    """

    params: Parameters
    rotor: int = option(1, "fail-rotor", ROTOR, "the rotor that fails")
    fail_time: float = option(1.0, "fail-time", DURATION, "time of the failure [s]")
    detection_delay: float = option(
        0.1, "detection-delay", Bounded(0.0, 60.0, "s"), "from the failure to the switch to the redesigned LQR [s]"
    )
    duration: float = option(10.0, "duration", DURATION, "run length [s] (lqr: 10 s, mpc: 4 s)")
    dt: float | None = option(
        None, "dt", STEP, "RK4 step of the simulation [s], at most the model's largest stable step"
    )
    control_period: float = 0.01  # [s], the LQR study's
    position_weight: float = 10.0
    angle_weight: float = 10.0
    input_weight: float = 1e-4
    velocity_weight: float = 1.0
    lost_altitude: float = 20.0  # [m] below the start a run that has not recovered is stopped

    def long_run(self) -> str | None:
        """Why this run would take many minutes (``LONG_RUN_PERIODS``), or None."""
        return _long(self.duration / self.control_period, LONG_RUN_PERIODS, "--duration / the control period")


@dataclass(frozen=True)
class MpcConfig:
    """Nonlinear MPC of a point-to-point move from hover, closed on the generated C.

    Every ``control_period`` [s] IPOPT solves a direct multiple-shooting problem of ``horizon``
    intervals over the model's RK4 step; the plant is integrated in the RK4 steps of the LQR
    study (:func:`quadgen.sims.lqr_hover.integration_step`), which also sets the steps inside
    one shooting interval.  ``dx, dy, dz`` [m] is the move.  The weights are the LQR study's.
    """

    params: Parameters
    horizon: int = option(10, "horizon", Bounded(1, 200, integer=True), "MPC horizon [control periods]")
    duration: float = option(4.0, "duration", DURATION, "run length [s] (lqr: 10 s, mpc: 4 s)")
    dx: float = option(0.0, "dx", DISTANCE, "MPC move along x [m]")
    dy: float = option(2.0, "dy", DISTANCE, "MPC move along y [m]")
    dz: float = option(1.0, "dz", DISTANCE, "MPC move along z (up) [m]")
    control_period: float = 0.05  # [s]; a multiple of the LQR study's control period
    settle_radius: float = 0.05  # [m] "reached": the position error stays within this radius
    input_weight_ratio: float = 0.1  # the MPC's R over the LQR's: bolder, so that the limits are reached
    ipopt_tol: float = 1e-6
    max_iter: int = 100

    def long_run(self) -> str | None:
        """Why this run would take many minutes (``LONG_RUN_SOLVES``), or None."""
        solves = self.duration / self.control_period
        return _long(solves * self.horizon, LONG_RUN_SOLVES, "IPOPT solves x --horizon")


# --- Monte Carlo robustness (quadgen.sims.montecarlo) ------------------------------------------
class KeyValues(tuple):
    """``(("m", 0.2), ("Ix", 0.3), ...)`` as typed on the command line, ``m=0.2,Ix=0.3``."""

    def __str__(self) -> str:
        return ",".join(f"{k}={v:g}" for k, v in self)

    def as_dict(self) -> dict[str, float]:
        return dict(self)


def key_values(text: str) -> KeyValues:
    """``k=v,k=v`` with finite numbers >= 0 and no key twice; ``""`` or ``none`` is empty."""
    if text.strip().lower() in ("", "none"):
        return KeyValues()
    pairs, seen = [], set()
    for item in text.split(","):
        key, eq, value = item.partition("=")
        key = key.strip()
        if not eq or not key:
            raise argparse.ArgumentTypeError(f"{item!r} is not KEY=VALUE (e.g. m=0.2,Ix=0.3)")
        if key in seen:
            raise argparse.ArgumentTypeError(f"{key!r} is given twice")
        number = finite_float(value.strip())
        if number < 0:
            raise argparse.ArgumentTypeError(f"{key}={value.strip()}: must be >= 0")
        seen.add(key)
        pairs.append((key, number))
    return KeyValues(pairs)


INITIAL_KEYS = {"tilt": "deg", "offset": "m", "yaw": "deg"}
# The ranges of --initial's keys: a tilt below 90 deg (the Euler angles' range), a yaw of at most
# half a turn, offsets of a kilometre at most.
INITIAL_RANGES = {
    "tilt": Bounded(0.0, 89.0, "deg"),
    "offset": Bounded(0.0, 1000.0, "m"),
    "yaw": Bounded(0.0, 180.0, "deg"),
}
# A spread is relative (a half-width or a standard deviation over the nominal value): at most 1.
SPREAD_RANGE = Bounded(0.0, 1.0)
# An absolute spread, in the parameter's SI unit (a wind of a few m/s; at most 1,000 units).
ABSOLUTE_SPREAD_RANGE = Bounded(0.0, 1000.0)


def _values_within(rng: Bounded, flag: str) -> Callable[[str], KeyValues]:
    """The parser of ``flag``: key_values, each value within ``rng``."""

    def parse(text: str) -> KeyValues:
        given = key_values(text)
        for key, value in given:
            rng.check(value, key)
        return given

    parse.__doc__ = f"``{flag}``: key_values, each value {rng.text}."
    return parse


spreads = _values_within(SPREAD_RANGE, "--spread")
absolute_spreads = _values_within(ABSOLUTE_SPREAD_RANGE, "--spread-abs")


def upset(text: str) -> KeyValues:
    """``--initial``: key_values restricted to :data:`INITIAL_KEYS`, each within its range."""
    given = key_values(text)
    for key, value in given:
        if key not in INITIAL_KEYS:
            raise argparse.ArgumentTypeError(f"unknown key {key!r}; valid: {', '.join(INITIAL_KEYS)}")
        INITIAL_RANGES[key].check(value, key)
    return given


@dataclass(frozen=True)
class MonteCarloConfig:
    """Monte Carlo robustness of the nominal LQR (the lqr study's design) on perturbed vehicles.

    Sample ``i`` draws its parameters and its upset from ``numpy.random.default_rng([seed, i])``
    alone, so a result does not depend on how the samples are split into chunks, workers or
    threads.  ``spread`` holds relative half-widths (uniform) or relative standard deviations
    (normal) of model parameters; ``initial`` the upset: roll and pitch each uniform in
    [-tilt, tilt] deg, yaw in [-yaw, yaw] deg, and x, y, z each uniform in [-offset, offset] m.
    The loop is closed every ``control_period`` [s] (the lqr study's); ``dt`` [s] is the RK4 step.
    """

    params: Parameters
    samples: int = option(1000, "samples", Bounded(1, 10_000_000, integer=True), "number of perturbed vehicles")
    seed: int = option(0, "seed", Bounded(0, 2**32 - 1, integer=True), "seed of every sample's generator")
    spread: KeyValues = option(
        KeyValues((("m", 0.2), ("Ix", 0.3), ("Iy", 0.3), ("Iz", 0.3), ("b", 0.1), ("d", 0.1))),
        "spread",
        spreads,
        "relative spread of model parameters, NAME=FRACTION,... (names as in model.json's model_parameters)",
    )
    absolute_spread: KeyValues = option(
        KeyValues(),
        "spread-abs",
        absolute_spreads,
        "absolute spread of model parameters, NAME=VALUE,... in each parameter's SI unit, about its nominal "
        "value (a wind component about 0: w_x=2); a parameter is spread one way or the other",
    )
    from_identification: str | None = option(
        None,
        "from-identification",
        str,
        "identification.json of quadgen identify: draw its estimates (b, d, Ix, Iy, Iz, tau, those of this model) "
        "jointly normal from its mean and covariance instead of --spread",
    )
    distribution: str = option(
        "uniform",
        "distribution",
        str,
        "uniform: the spread is the half-width; normal: the spread is one sigma",
        choices=("uniform", "normal"),
    )
    initial: KeyValues = option(
        KeyValues((("tilt", 15.0), ("offset", 1.0))),
        "initial",
        upset,
        "upset: roll, pitch uniform in +-tilt [deg], x, y, z uniform in +-offset [m], yaw uniform in +-yaw [deg]",
    )
    duration: float = option(5.0, "mc-duration", DURATION, "run length of every sample [s]")
    dt: float | None = option(None, "mc-dt", STEP, "RK4 step [s], at most the nominal model's largest stable step")
    scheduler: str | None = option(
        None,
        "scheduler",
        str,
        "address of a running Dask scheduler (tcp://HOST:PORT); default: an "
        "in-process LocalCluster sized to the machine",
    )
    workers: int | None = option(
        None, "workers", Bounded(1, 1024, integer=True), "worker processes of the local cluster (default: one per core)"
    )
    threads: int = option(1, "threads", Bounded(1, 256, integer=True), "threads per worker (or in a local run)")
    chunk: int | None = option(
        None, "chunk", Bounded(1, 10_000_000, integer=True), "samples per Dask task (default: about 4 tasks per worker)"
    )
    executor: str = option(
        "auto",
        "executor",
        str,
        "dask, local (this process only), or auto: local below 64 samples without --scheduler, "
        "or without the dask extra",
        choices=("auto", "dask", "local"),
    )
    control_period: float = 0.01  # [s], LqrConfig's default: the same discrete design

    def long_run(self) -> str | None:
        """Why this run would take many minutes (``LONG_RUN_VEHICLE_PERIODS``), or None."""
        work = self.samples * self.duration / self.control_period
        return _long(work, LONG_RUN_VEHICLE_PERIODS, "--samples x --mc-duration / the control period")

    settle_position: float = 0.05  # [m] recovery band on every position error
    settle_angle_deg: float = 1.0  # [deg] recovery band on roll, pitch and yaw error
    hold: float = 1.0  # [s] a recovered run stays in the band at least this long before the end
    worst: int = 5  # worst cases reported with their parameters and trajectories
    envelope_points: int = 201  # time points of the envelope figure
    envelope_bins: int = 400  # histogram bins per time point (quantile resolution)


@dataclass(frozen=True)
class ForwardConfig:
    """Steady-flight trims along x from 0 to ``max_speed`` [m/s] in steps of ``step`` [m/s]."""

    params: Parameters
    max_speed: float = option(
        15.0, "max-speed", Bounded(0.0, 100.0, "m/s", low_open=True), "largest flight speed of the sweep [m/s]"
    )
    step: float = option(0.5, "speed-step", Bounded(0.0, 100.0, "m/s", low_open=True), "speed step of the sweep [m/s]")

    def long_run(self) -> str | None:
        """Why this sweep would take many minutes (``LONG_RUN_TRIMS``), or None."""
        return _long(self.max_speed / self.step, LONG_RUN_TRIMS, "--max-speed / --speed-step")


@dataclass(frozen=True)
class FlipConfig:
    """A full flip (360 deg) by a bang-bang body torque, in every rotational formulation.

    Two manoeuvres: about the pitch axis y_B (through theta = +-90 deg, the ZYX singularity) and
    about the horizontal body axis n = (sin beta, cos beta, 0) at ``axis_deg`` = beta [deg] from y_B
    towards x_B (45: the diagonal of the 'x' frame).  ``flip_time`` [s] is the whole flip;
    ``thrust`` [N] is held throughout (default m g); ``dt`` [s] is the RK4 step.
    """

    params: Parameters
    flip_time: float = option(
        1.0, "flip-time", Bounded(0.0, 60.0, "s", low_open=True), "duration of the 360 deg flip [s]"
    )
    axis_deg: float = option(
        45.0,
        "flip-axis",
        Bounded(-360.0, 360.0, "deg"),
        "axis of the second flip, from y_B towards x_B [deg] (the first is about y_B)",
    )
    thrust: float | None = option(
        None,
        "flip-thrust",
        Bounded(0.0, 10_000.0, "N", low_open=True),
        "total thrust held during the flip [N]; automatic: the weight m g",
    )
    dt: float = 1e-3  # [s] RK4 step
