"""``quadgen identify``: read the logs, fit, replay the held-out windows, write the identified
parameter file, the report (text and JSON) and the figures.  Everything is computed before any
file is written, so a failed identification leaves a previous output folder as it was."""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from quadgen.model.errors import QuadgenError

SUFFIX_FORMATS = {".csv": "csv", ".ulg": "ulog"}


@dataclass
class LogRequest:
    """One ``--log`` and the ``--window`` and ``--holdout`` options that follow it."""

    path: str
    windows: list[tuple[float, float]] = field(default_factory=list)
    holdout: list[tuple[float, float]] = field(default_factory=list)


def parse_span(text: str) -> tuple[float, float]:
    """``T0:T1`` [s] as two floats (argparse type)."""
    parts = text.split(":")
    try:
        if len(parts) != 2:
            raise ValueError
        t0, t1 = float(parts[0]), float(parts[1])
    except ValueError:
        raise QuadgenError(f"{text!r} is not a time span T0:T1 in seconds (for example 35:65)") from None
    if not (np.isfinite(t0) and np.isfinite(t1)) or t1 <= t0:
        raise QuadgenError(f"{text!r}: a span T0:T1 needs finite T0 < T1")
    return t0, t1


def log_format(path: str, given: str | None) -> str:
    if given is not None:
        return given
    fmt = SUFFIX_FORMATS.get(Path(path).suffix.lower())
    if fmt is None:
        raise QuadgenError(f"{path}: give --format csv|ulog|crazyflie (its name does not end in .csv or .ulg)")
    return fmt


def run(args) -> int:
    from quadgen.codegen.options import load_checked
    from quadgen.model.parameters import preset_of, preset_path
    from quadgen.sims.identification import estimate, report
    from quadgen.sims.identification.logs import read_log
    from quadgen.sims.identification.parameter_file import identified_file

    params = load_checked(args.params)
    if args.synthesize is not None:
        return _synthesize(args, params)
    if not args.logs:
        raise QuadgenError("identify: give --log LOG (or --synthesize FILE.csv to write a synthetic log)")
    logs = [read_log(r.path, log_format(r.path, args.format), args.command) for r in args.logs]
    normalized = logs[0].command_kind == "normalized"
    if any(lg.command_kind != logs[0].command_kind for lg in logs):
        raise QuadgenError("the logs mix speed and normalised commands; identify them one by one")
    if normalized:
        full_speed = args.full_speed if args.full_speed is not None else params["full_speed"]
    else:
        if args.full_speed is not None:
            raise QuadgenError("--full-speed scales normalised commands; this log's commands are rotor speeds")
        full_speed = 1.0
    estimate_names = (
        tuple(n.strip() for n in args.estimate.split(",") if n.strip()) if args.estimate else estimate.DEFAULT_ESTIMATE
    )
    settings = estimate.Settings(
        estimate=estimate_names,
        full_speed=full_speed,
        inertia_ratio=args.inertia_ratio,
        accel_bias=args.accel_bias,
        filter_window=args.filter_window,
        tau=args.tau,
    )
    selections = [estimate.Selection(lg, tuple(r.windows)) for lg, r in zip(logs, args.logs)]
    vehicle = estimate.Vehicle(params, settings)
    problem = estimate.Problem(params, selections, settings, vehicle)
    result = estimate.solve(problem)
    if args.output_error:
        from quadgen.sims.identification.output_error import SHOOTING_INTERVAL, refine

        interval = SHOOTING_INTERVAL if args.shooting_interval is None else args.shooting_interval
        result = refine(problem, result, interval)
    elif args.shooting_interval is not None:  # given, even at its default, without output error
        raise QuadgenError("--shooting-interval is a length of output error's intervals: give --output-error too")
    log_info = [
        {
            "name": lg.name,
            "sha256": lg.sha256,
            "format": lg.format,
            "rate_hz": lg.rate,
            "windows": [list(w) for w in r.windows],
            "holdout": [list(w) for w in r.holdout],
            "notes": list(lg.notes),
        }
        for lg, r in zip(logs, args.logs)
    ]
    preset = preset_of(args.params)
    base_path = preset_path(preset) if preset is not None else Path(args.params) if args.params else preset_path()
    base_name = f"preset:{preset}" if preset is not None else (str(args.params) if args.params else "preset:paper")
    provenance = [
        f"Log {i['name']} ({i['format']}), sha256 {i['sha256']}: windows "
        + (", ".join(f"{a:g}-{b:g} s" for a, b in i["windows"]) or "all of it")
        for i in log_info
    ]
    if normalized:
        factor = result.estimates.get("thrust_model_factor")
        f_text = f"{factor.value:.6g} (identified)" if factor else f"{params['thrust_model_factor']:g}"
        provenance.append(
            f"Normalised commands u: Omega = Omega_full sqrt(f u^2 + (1 - f) u), Omega_full = {full_speed:g} rad/s, "
            f"f = {f_text}; b = k_T / Omega_full^2."
        )
    text = identified_file(result, base_path.read_text(), base_name, provenance)
    holdout = None
    if any(r.holdout for r in args.logs):
        import tomllib

        from quadgen.model.parameters import parse_parameters

        identified = parse_parameters(tomllib.loads(text), "the identified file")
        held = [estimate.Selection(lg, tuple(r.holdout)) for lg, r in zip(logs, args.logs) if r.holdout]
        holdout = estimate.replay_comparison(params, identified, held, settings)
    data = report.as_dict(result, log_info, holdout)
    summary = report.text(result, log_info, holdout)
    if args.out is not None:
        from quadgen.codegen.output_paths import write_text_atomically

        out = Path(args.out)
        written = [
            write_text_atomically(out / "identified.toml", text),
            write_text_atomically(out / "identification.json", json.dumps(data, indent=2) + "\n"),
            write_text_atomically(out / "identification.txt", summary),
        ]
        from quadgen.model.extras import available

        if not args.no_figures:
            if available("matplotlib"):
                written += [Path(p) for p in report.plot(result, out)]
            else:
                print("quadgen: warning: no figures: they need matplotlib, from the studies extra", file=sys.stderr)
    print(json.dumps(data, indent=2) if args.json else summary, end="" if not args.json else "\n")
    if args.out is not None:
        for path in written:
            print(f"wrote {path}", file=sys.stderr)
    return 0


def _synthesize(args, params) -> int:
    from quadgen.codegen.output_paths import write_text_atomically
    from quadgen.sims.identification.synthetic import (
        Excitation,
        MotionCapture,
        csv_text,
        default_full_speed,
        synthesize,
    )

    if args.logs:
        raise QuadgenError("identify --synthesize writes a log; it does not read --log")
    full = args.full_speed if args.full_speed is not None else default_full_speed(params)
    speed = getattr(args, "speed", 0.0)
    excitation = Excitation(speed_amplitude=(speed, speed, speed / 4)) if speed > 0 else Excitation()
    mocap = MotionCapture() if speed > 0 or params.aero else None
    log = synthesize(
        params,
        duration=args.duration,
        rate=args.rate,
        seed=args.seed,
        full_speed=full,
        excitation=excitation,
        motion_capture=mocap,
    )
    path = write_text_atomically(args.synthesize, csv_text(log))
    moving = ""
    if mocap is not None:
        airspeed = np.linalg.norm(log.velocity, axis=1)
        moving = (
            f", motion capture (attitude, position, velocity; speed {np.sqrt(np.mean(airspeed**2)):.2g} m/s rms, "
            f"{airspeed.max():.2g} m/s at most)"
        )
    print(
        f"wrote {path}: {args.duration:g} s at {args.rate:g} Hz of {params.source}{moving}, normalised commands "
        f"(Omega_full = {full:g} rad/s, the file's Omega_max at V_nom unless --full-speed; identify with "
        f"--command normalized{'' if args.full_speed is None else f' --full-speed {full:g}'})"
    )
    return 0
