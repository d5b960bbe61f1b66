"""The ``quadgen`` command line: one entry point, one subcommand per job.

Bad input (a parameter file, an option) gives one line on stderr and exit status 2.  Every
path a command writes is declared with :func:`_output_option` and checked before any work
(:mod:`quadgen.codegen.output_paths`).  Heavy modules (SymPy, CasADi, pint, matplotlib) are
imported inside the commands, so ``--help`` and ``--version`` answer at once.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import warnings
from dataclasses import dataclass

from quadgen.model.errors import QuadgenError, QuadgenWarning
from quadgen.model.extras import installed_version
from quadgen.model.presets import preset_names
from quadgen.sims.studies import DEFAULT_OUT, STUDIES
from quadgen.sims.study_configs import ANGLE, DISTANCE, ROTOR, SPEED, Bounded, add_options

EXIT_USAGE = 2
EXIT_INTERRUPTED = 130  # 128 + SIGINT, as a shell reports Ctrl-C
EXIT_BROKEN_PIPE = 141  # 128 + SIGPIPE: the reader of stdout went away
LINEAR_MODEL_SUFFIXES = (".npz", ".mat")


@dataclass(frozen=True)
class OutputOption:
    """A command-line option naming a path the command writes.

    kind: "build-folder" (replaced as a whole by ``quadgen build``), "folder" (files are added
    to it) or "file" (with the writer's ``suffixes``).
    """

    flag: str
    dest: str
    kind: str
    suffixes: tuple[str, ...] = ()


def _output_option(p: argparse.ArgumentParser, flag: str, kind: str, suffixes: tuple[str, ...] = (), **kw) -> None:
    """Add ``flag`` to ``p`` and record it, so that :func:`check_outputs` sees it."""
    action = p.add_argument(flag, **kw)
    outputs = (*(p.get_default("outputs") or ()), OutputOption(flag, action.dest, kind, suffixes))
    p.set_defaults(outputs=outputs)


def check_outputs(args) -> None:
    """Check every output path of the parsed command before it runs (one line, exit 2)."""
    from quadgen.codegen import output_paths

    for out in getattr(args, "outputs", ()):
        value = getattr(args, out.dest, None)
        if value is None:
            continue
        if out.kind == "build-folder":
            output_paths.check_build_folder(value, out.flag)
        elif out.kind == "folder":
            output_paths.check_output_folder(value, out.flag)
        else:
            output_paths.check_output_file(value, out.suffixes, out.flag)


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (no usage block) and exit status 2."""

    def error(self, message):
        where = "" if self.prog == "quadgen" else f"{self.prog.removeprefix('quadgen ')}: "
        raise QuadgenError(f"{where}{message}")


def _add_params(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--params",
        metavar="FILE",
        help="parameter file (TOML), or a preset name (aero, preset:aero); default: the paper's preset",
    )


def _load(args):
    """The ``--params`` set, with its ``[codegen]`` table checked too (every command refuses a bad
    file, whether or not it emits C)."""
    from quadgen.codegen.options import load_checked

    return load_checked(args.params)


# --- subcommands -------------------------------------------------------------------------------
def _cmd_show(args) -> int:
    from quadgen.model.display import equations_text, latex_document, parameter_table
    from quadgen.model.quadrotor import build_model

    params = _load(args)
    if args.latex:  # one document, the parameter table inside it: `quadgen show --latex > model.tex`
        print(latex_document(build_model(params), args.full, appendix=parameter_table(params)))
        return 0
    print(equations_text(build_model(params), full=args.full))
    print()
    print(parameter_table(params))
    return 0


def _cmd_params(args) -> int:
    from quadgen.model.presets import preset_names, preset_path

    if args.preset not in preset_names():
        raise QuadgenError(f"params: --preset {args.preset}: no such preset; valid: {', '.join(preset_names())}")
    path = preset_path(args.preset)
    sys.stdout.write(path.read_text())
    return 0


def _cmd_check_paper(args) -> int:
    from quadgen.model.conformance import comparison_scope, conformance_report

    params = _load(args)
    findings = conformance_report(params)
    if args.json:
        print(json.dumps([f.as_dict() for f in findings], indent=2))
        return 0
    for note in comparison_scope(params):
        print(f"note: {note}")
    width = max(len(f.equation) for f in findings)
    for f in findings:
        print(f"({f.equation}){' ' * (width - len(f.equation))}  {f.verdict:<7}  {f.detail}")
    n = sum(f.verdict == "differs" for f in findings)
    print(f"\n{len(findings)} items compared: {len(findings) - n} agree, {n} differ.")
    return 0


def _functions(params):
    from quadgen.codegen.functions import build_functions
    from quadgen.model.quadrotor import build_model

    return build_functions(build_model(params))


def _add_point(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--position",
        type=DISTANCE,
        nargs=3,
        metavar=("X", "Y", "Z"),
        default=(0.0, 0.0, 0.0),
        help="hover position [m] (default: the origin)",
    )
    p.add_argument(
        "--yaw",
        type=Bounded(-360.0, 360.0, "deg"),
        default=0.0,
        metavar="DEG",
        help="hover yaw angle [deg] (default 0)",
    )
    p.add_argument(
        "--velocity",
        type=SPEED,
        nargs=3,
        metavar=("VX", "VY", "VZ"),
        default=(0.0, 0.0, 0.0),
        help="steady flight at this inertial velocity [m/s] (default 0: hover); the attitude and "
        "rotor speeds balance the aerodynamic forces of the parameter file",
    )
    p.add_argument(
        "--roll",
        type=ANGLE,
        metavar="DEG",
        help="hold this roll angle [deg] (fully actuated airframes; default: solved for)",
    )
    p.add_argument(
        "--pitch",
        type=ANGLE,
        metavar="DEG",
        help="hold this pitch angle [deg] (fully actuated airframes; default: solved for)",
    )
    p.add_argument(
        "--failed-rotor",
        type=ROTOR,
        action="append",
        default=[],
        metavar="K",
        help="rotor K stops: its input is held at 0, so it gives no thrust and no moment (but [aero] k_h's lumped lift, which does not depend on Omega) (repeatable)",
    )


def _hover(args, functions):
    """The hover trim at ``--position`` and ``--yaw`` (degrees on the command line)."""
    from quadgen.codegen.trim import solve_hover

    attitude = None
    if args.roll is not None or args.pitch is not None:
        attitude = (math.radians(args.roll or 0.0), math.radians(args.pitch or 0.0))
    return solve_hover(
        functions,
        tuple(args.position),
        math.radians(args.yaw),
        velocity=tuple(args.velocity),
        attitude=attitude,
        failed_rotors=tuple(args.failed_rotor),
    )


def _trim_text(params, trim, position, yaw_deg) -> str:
    title = "Hover trim" if trim.is_hover else "Flight trim"
    lines = [
        f"{title} ({params.source}): {params.options.text()}",
        "  at position ("
        + ", ".join(f"{v:g}" for v in position)
        + f") m, yaw {yaw_deg:g} deg"
        + ("" if trim.is_hover else ", velocity (" + ", ".join(f"{v:g}" for v in trim.velocity) + ") m/s"),
        f"  residual {trim.residual:.3g} after {trim.iterations} Newton iteration(s)",
        "  inputs: " + ", ".join(f"{n} = {v:.6g}" for n, v in zip(trim.input_names, trim.u)),
    ]
    a = trim.allocation
    if a is not None:
        lines.append(
            f"  effectiveness rank {a.rank} of 6 ({'fully actuated' if a.fully_actuated else 'not fully actuated'})"
            + (f"; failed rotor(s) {', '.join(map(str, a.failed_rotors))}" if a.failed_rotors else "")
            + (f"; {a.objective} of the solutions" if a.objective != "none" else "")
            + ("; roll and pitch held" if a.attitude_given else "")
        )
    head = f"  {'rotor':<6}{'speed rad/s':>12}{'rpm':>10}{'thrust N':>11}{'drag N*m':>12}{'V':>9}{'i A':>9}{'P W':>9}"
    lines.append(head)
    for r in trim.rotors:
        lines.append(
            f"  {r.index:<6}{r.speed:>12.6g}{r.speed_rpm:>10.6g}{r.thrust:>11.6g}{r.drag_torque:>12.4g}"
            f"{r.voltage:>9.4g}{r.current:>9.4g}{r.electrical_power:>9.4g}"
        )
    if not trim.mode.motor_in_model:
        lines.append("  (V, i, P: the motor's steady state at that speed)")
    quaternion = [(n, v) for n, v in zip(trim.state_names, trim.x) if n in ("qw", "qx", "qy", "qz")]
    if quaternion:  # the quaternion form's attitude state
        lines.append("  attitude quaternion: " + ", ".join(f"{n} = {v + 0.0:.9g}" for n, v in quaternion))
    # Always the Euler angles: a hover in wind is tilted, and the quaternion alone hides it.
    # + 0.0: -0.0 prints as 0 (the trim writes its rounding 0, codegen/trim._rounding_as_zero)
    phi, theta, psi = (math.degrees(a) + 0.0 for a in trim.euler_angles)
    lines.append(
        f"  attitude: roll {phi:.6g} deg, pitch {theta:.6g} deg, yaw {psi:.6g} deg; "
        f"electrical power {trim.electrical_power:.6g} W"
    )
    if not params.aero and not trim.is_hover:
        lines.append("  (no aerodynamic effects in this parameter file: the hover solution at every velocity)")
    lines.append(
        f"  max thrust at V_nom = {params['V_nom']:g} V with the moments balanced: {trim.max_thrust:.6g} N "
        f"(rotor speed {trim.max_speed:.6g} rad/s); thrust-to-weight {trim.thrust_to_weight:.4g}"
    )
    if trim.moment_authority is not None:
        lines.append("  " + _authority_text(params, trim))
    return "\n".join(lines)


def _authority_text(params, trim) -> str:
    """The trim's moment authority (docs/conventions.md "Trim with N rotors"): each axis's range,
    and the axes without margin one way ("no margin") or both ("no authority")."""
    from quadgen.model.airframe import is_axial

    authority = trim.authority_dict()
    ranges = ", ".join(
        f"{axis} none" if math.isnan(lo) or math.isnan(hi) else f"{axis} {lo + 0.0:.4g} to {hi + 0.0:.4g}"
        for axis, (lo, hi) in authority.items()
    )
    text = f"moment authority about this trim, each axis with the thrust and the other two moments held: {ranges} N m"
    none = [axis for axis, (lo, hi) in authority.items() if lo == 0.0 and hi == 0.0]
    one_way = [axis for axis, (lo, hi) in authority.items() if (lo >= 0.0 or hi <= 0.0) and axis not in none]
    if none:
        text += f"\n  no authority about {', '.join(none)}: the rotors cannot move that moment at all here"
    if one_way:
        text += (
            f"\n  no margin about {', '.join(one_way)}: the trim is on the edge of what the rotors can do, "
            "and they can turn the vehicle one way only there"
            + (" (not controllable about this trim)" if is_axial(params.geometry) else "")
        )
    return text


def _cmd_trim(args) -> int:
    params = _load(args)
    trim = _hover(args, _functions(params))
    if args.json:
        print(json.dumps({"position_m": list(args.position), "yaw_deg": args.yaw, **trim.as_dict()}, indent=2))
    else:
        print(_trim_text(params, trim, args.position, args.yaw))
    return 0


def _matrix_text(name, M, rows, cols) -> str:
    width = max(11, *(len(c) + 1 for c in cols))  # 11: "-1.234e-30" and a space
    lines = [f"{name} ({M.shape[0]}x{M.shape[1]}):", " " * 11 + "".join(f"{c:>{width}}" for c in cols)]
    for r, row in zip(rows, M):
        lines.append(f"  {r:<9}" + "".join(f"{v + 0.0:>{width}.4g}" for v in row))  # + 0.0: no "-0"
    return "\n".join(lines)


def _cmd_linearize(args) -> int:
    from pathlib import Path

    from quadgen.codegen.linearize import linearize

    params = _load(args)
    functions = _functions(params)
    lin = linearize(functions, _hover(args, functions), args.dt)
    if args.dt is not None and args.dt > lin.max_stable_dt:
        warnings.warn(
            f"--dt {args.dt:g} s exceeds the largest stable RK4 step {lin.max_stable_dt:.4g} s of the fastest mode: "
            "Ad, Bd are exact (expm), but the generated C's P_step (RK4) would diverge at this step",
            QuadgenWarning,
            stacklevel=2,
        )
    if args.save:
        Path(args.save).parent.mkdir(parents=True, exist_ok=True)
        lin.save(Path(args.save))
    if args.json:
        print(json.dumps(lin.as_dict(), indent=2))
        return 0
    print(_matrix_text("A = df/dx", lin.A, lin.state_names, lin.state_names))
    print(_matrix_text("B = df/du", lin.B, lin.state_names, lin.input_names))
    if lin.dt is not None:
        print(f"Zero-order hold, dt = {lin.dt:g} s")
        print(_matrix_text("Ad", lin.Ad, lin.state_names, lin.state_names))
        print(_matrix_text("Bd", lin.Bd, lin.state_names, lin.input_names))
    print(
        "eigenvalues of A: "
        + ", ".join(f"{e.real:.6g}{e.imag:+.6g}j" if e.imag else f"{e.real:.6g}" for e in lin.eigenvalues)
    )
    print(f"controllability rank: {lin.controllability_rank} of {len(lin.state_names)}")
    print(
        "largest stable RK4 step: "
        + (
            "unbounded (no stable or oscillatory mode)"
            if lin.max_stable_dt == float("inf")
            else f"{lin.max_stable_dt:.6g} s"
        )
    )
    if args.save:
        print(f"saved {args.save}")
    return 0


def _cmd_build(args) -> int:
    from pathlib import Path

    from quadgen.codegen.build import build, summary

    result = build(_load(args), Path(args.out))
    print(json.dumps(result.as_dict(), indent=2) if args.json else summary(result))
    return 0


def _cmd_export(args) -> int:
    from pathlib import Path

    from quadgen.codegen.fmu import export_fmu

    r = export_fmu(_load(args), Path(args.out), fmi=args.fmi, kind=args.kind)
    kinds = {"me": "Model Exchange", "cs": "Co-Simulation", "both": "Model Exchange and Co-Simulation"}[args.kind]
    steps = (
        "one RK4 call per communication step"
        if r.substep_limit is None
        else f"RK4 sub-steps of at most {r.substep_limit:.6g} s per communication step"
    )
    print(
        f"wrote {r.path}: FMI 2.0 {kinds}, {r.n_states} states, {r.n_inputs} inputs, {r.n_parameters} tunable "
        f"parameters; Co-Simulation: {steps}; GUID {r.guid}"
    )
    if r.no_trim is not None:
        print(f"no hover trim ({r.no_trim}): states and inputs start at 0")
    return 0


def _write_or_print(text: str, out) -> None:
    if out is None:
        sys.stdout.write(text)
        return
    from quadgen.codegen.output_paths import write_text_atomically

    print(f"wrote {write_text_atomically(out, text)}")


def _cmd_export_px4(args) -> int:
    from quadgen.model.px4 import px4_lines

    params = _load(args)
    full_speed = args.full_speed if args.full_speed is not None else params["full_speed"]
    _write_or_print(px4_lines(params, full_speed), args.out)
    return 0


def _cmd_export_rotorpy(args) -> int:
    from quadgen.model.rotorpy import quad_params_module

    _write_or_print(quad_params_module(_load(args)), args.out)
    return 0


def _cmd_import_px4(args) -> int:
    from pathlib import Path

    from quadgen.codegen.options import load_checked
    from quadgen.model.parameters import _read_parameter_file, parse_parameters, preset_of, preset_path
    from quadgen.model.px4 import parameter_file, read_px4, read_thrust_model_factor

    if str(args.file).lower().endswith(".ulg"):  # a flight log: the parameters it was flown with
        from quadgen.sims.identification.ulog import parameter_lines

        text = parameter_lines(args.file)
    else:
        text = _read_parameter_file(args.file, args.file).decode("utf-8", errors="replace")
    rotors = read_px4(text, args.file)
    preset = preset_of(args.base)
    base_path = preset_path(preset) if preset is not None else Path(args.base)
    base_name = f"preset:{preset}" if preset is not None else str(args.base)
    load_checked(args.base)  # a bad base file is refused as any parameter file is
    factor = read_thrust_model_factor(text, args.file)
    result = parameter_file(rotors, args.file, base_path.read_text(), base_name, args.full_speed, factor)
    import tomllib

    parse_parameters(tomllib.loads(result), args.out or "the imported file")  # it loads, or the import fails here
    _write_or_print(result, args.out)
    return 0


def _cmd_identify(args) -> int:
    from quadgen.sims.identification.command import run

    return run(args)


class _LogAction(argparse.Action):
    """``--log FILE``: a new log; the ``--window`` and ``--holdout`` after it belong to it."""

    def __call__(self, parser, namespace, values, option_string=None):
        from quadgen.sims.identification.command import LogRequest

        logs = list(getattr(namespace, self.dest) or [])
        logs.append(LogRequest(values))
        setattr(namespace, self.dest, logs)


class _SpanAction(argparse.Action):
    """``--window T0:T1`` / ``--holdout T0:T1``: a span of the last ``--log`` before it."""

    def __call__(self, parser, namespace, values, option_string=None):
        from quadgen.sims.identification.command import parse_span

        logs = getattr(namespace, "logs", None)
        if not logs:
            raise QuadgenError(
                f"identify: {option_string} {values} comes before any --log; it belongs to the --log before it"
            )
        getattr(logs[-1], self.dest).append(parse_span(values))


def _cmd_bench(args) -> int:
    from quadgen.sims.benchmark import run_benchmark
    from quadgen.sims.progress import for_command_line

    report = run_benchmark(
        _load(args),
        steps=args.steps,
        repeats=args.repeats,
        progress=for_command_line(args.json),  # quiet under --json; lines, and a bar on a terminal
    )
    print(json.dumps(report.as_dict(), indent=2) if args.json else report.table())
    return 0


def _cmd_simulate(args) -> int:
    from pathlib import Path

    from quadgen.sims.studies import dump, run_study

    params = _load(args)
    out = Path(args.out)
    names = list(STUDIES) if args.study == "all" else [args.study]
    figures_out = None if args.no_figures else out
    collected = {}
    for name in names:
        refusal = STUDIES[name].refusal(params)
        if refusal is not None and args.study == "all":  # all runs the studies that apply, and says which not
            print(f"{name}: not run: {refusal}", file=sys.stderr)
            collected[name] = {"not_run": refusal}
            continue
        collected[name] = run_study(name, params, args, figures_out, args.json)
    if args.json:
        print(dump(collected[names[0]] if len(names) == 1 else collected))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="quadgen", description=__doc__.splitlines()[0].replace("``", ""))
    parser.add_argument("--version", action="version", version=f"quadgen {installed_version()}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("params", help="print a preset (default: the paper's Tables I-III) to start a file from")
    p.add_argument(
        "--preset",
        default="paper",
        metavar="NAME",
        help="the preset to print: " + ", ".join(preset_names()) + " (default paper)",
    )
    p.set_defaults(run=_cmd_params)

    p = sub.add_parser("show", help="print the derived equations, parameters and derived values")
    _add_params(p)
    p.add_argument(
        "--latex",
        action="store_true",
        help="print the equations and the parameters as one LaTeX document (amsmath; pdflatex compiles it as it is)",
    )
    p.add_argument(
        "--full",
        action="store_true",
        help="print every equation expanded (by default, equations wider than 160 columns are shown with their "
        "common subexpressions named a0, a1, ...)",
    )
    p.set_defaults(run=_cmd_show)

    p = sub.add_parser("check-paper", help="compare the paper's printed equations with the derivation")
    _add_params(p)
    p.add_argument("--json", action="store_true", help="print a JSON list of {equation, verdict, detail}")
    p.set_defaults(run=_cmd_check_paper)

    p = sub.add_parser(
        "trim",
        help="hover or steady-flight trim: attitude, rotor speeds, thrust, motor voltage and current, power, limits",
    )
    _add_params(p)
    _add_point(p)
    p.add_argument("--json", action="store_true", help="print the trim point and report as JSON")
    p.set_defaults(run=_cmd_trim)

    p = sub.add_parser(
        "linearize", help="A and B at hover or in steady flight (--velocity), optional ZOH discretisation"
    )
    _add_params(p)
    _add_point(p)
    p.add_argument(
        "--dt", type=Bounded(0.0, 1000.0, "s", low_open=True), help="sample time [s] for the zero-order-hold Ad, Bd"
    )
    p.add_argument("--json", action="store_true", help="print the linear model as JSON")
    _output_option(
        p,
        "--save",
        "file",
        LINEAR_MODEL_SUFFIXES,
        metavar="PATH",
        help="write the linear model to PATH: .npz (NumPy) or .mat (MATLAB); missing folders are created",
    )
    p.set_defaults(run=_cmd_linearize)

    p = sub.add_parser("build", help="regenerate the CasADi functions, the C code and model.json")
    _add_params(p)
    _output_option(
        p,
        "--out",
        "build-folder",
        metavar="DIR",
        default="generated",
        help="output folder (default: ./generated): absent, empty, or an earlier build, which is "
        "replaced as a whole; any other folder is refused",
    )
    p.add_argument("--json", action="store_true", help="print what was built as JSON (the summary's facts)")
    p.set_defaults(run=_cmd_build)

    p = sub.add_parser("simulate", help="simulation studies with figures: " + ", ".join([*STUDIES, "all"]))
    studies = p.add_subparsers(dest="study", required=True, parser_class=_Parser)
    for name, text in [*((e.name, e.help) for e in STUDIES.values()), ("all", "every study above")]:
        q = studies.add_parser(name, help=text)
        _add_params(q)
        _output_option(
            q,
            "--out",
            "folder",
            metavar="DIR",
            default=DEFAULT_OUT,
            help=f"figure folder (default ./{DEFAULT_OUT}; created if missing)",
        )
        q.add_argument("--json", action="store_true", help="print the results as JSON")
        q.add_argument(
            "--no-figures",
            action="store_true",
            help="run and report without drawing or writing any figure (faster; --out is not written)",
        )
        q.add_argument(
            "--format",
            choices=("png", "svg", "pdf"),
            default="png",
            help="the figures' format (default png); every array of the result is written too, as NAME.npz",
        )
        q.add_argument(
            "--yes-long",
            action="store_true",
            help="run even where the options ask for many minutes of work (refused otherwise, naming the limit)",
        )
        seen: dict = {}
        for entry in STUDIES.values():
            if name in (entry.name, "all"):
                add_options(q, entry.config, seen)
        q.set_defaults(run=_cmd_simulate)

    p = sub.add_parser(
        "export", help="export the model for other tools: fmu (FMI 2.0, from the generated C), px4, rotorpy"
    )
    targets = p.add_subparsers(dest="target", required=True, parser_class=_Parser)
    q = targets.add_parser("fmu", help="an FMI 2.0 FMU: Model Exchange (P_dynamics) and Co-Simulation (RK4 P_step)")
    _add_params(q)
    _output_option(
        q,
        "--out",
        "file",
        (".fmu",),
        metavar="FILE.fmu",
        default="quadrotor.fmu",
        help="the FMU to write (default ./quadrotor.fmu); its folder is created if missing",
    )
    q.add_argument("--fmi", choices=("2",), default="2", help="FMI version (only 2: FMI 2.0)")
    q.add_argument(
        "--kind",
        choices=("me", "cs", "both"),
        default="both",
        help="Model Exchange, Co-Simulation or both (default both)",
    )
    q.set_defaults(run=_cmd_export)
    q = targets.add_parser("px4", help="PX4's CA_ROTOR_COUNT and CA_ROTOR* lines (FRD) of the parameter file's rotors")
    _add_params(q)
    q.add_argument(
        "--full-speed",
        type=Bounded(0.0, 1e5, "rad/s", low_open=True),
        metavar="RAD_S",
        help="rotor speed at full command [rad/s], for CA_ROTOR*_CT = b Omega^2 (default: the file's [motor] "
        "full_speed, by default Omega_max at V_nom)",
    )
    _output_option(q, "--out", "file", (".params", ".txt", ""), metavar="FILE", help="write to FILE (default: print)")
    q.set_defaults(run=_cmd_export_px4)
    q = targets.add_parser(
        "rotorpy", help="a RotorPy 3.0 quad_params module (rotors along z_B; flapping sign converted)"
    )
    _add_params(q)
    _output_option(q, "--out", "file", (".py",), metavar="FILE.py", help="write to FILE.py (default: print)")
    q.set_defaults(run=_cmd_export_rotorpy)

    p = sub.add_parser("import", help="import another tool's vehicle description: px4 (rotor geometry)")
    sources = p.add_subparsers(dest="source", required=True, parser_class=_Parser)
    q = sources.add_parser(
        "px4", help="a quadgen parameter file from a PX4 airframe or parameter file's CA_ROTOR* lines"
    )
    q.add_argument(
        "file", metavar="FILE", help="PX4 airframe file (param set-default lines), parameter dump, or a ULog (.ulg)"
    )
    q.add_argument(
        "--base",
        metavar="PARAMS",
        help="parameter file or preset for what PX4 does not describe: mass, inertia, propeller, motor "
        "(default: the paper's preset)",
    )
    q.add_argument(
        "--full-speed",
        type=Bounded(0.0, 1e5, "rad/s", low_open=True),
        metavar="RAD_S",
        help="rotor speed at full command [rad/s]: b = CT / Omega^2 and d = |KM| b from PX4's CT and KM, and "
        "[motor] full_speed (default: the base file's propeller)",
    )
    _output_option(q, "--out", "file", (".toml",), metavar="FILE.toml", help="write to FILE.toml (default: print)")
    q.set_defaults(run=_cmd_import_px4)

    p = sub.add_parser(
        "identify",
        help="fit the vehicle's coefficients (b, d, inertia, tau, drag) to flight logs; writes the identified parameter file",
    )
    _add_params(p)
    p.add_argument(
        "--log", dest="logs", action=_LogAction, metavar="LOG", help="a flight log (repeat for several logs)"
    )
    p.add_argument(
        "--window",
        dest="windows",
        action=_SpanAction,
        metavar="T0:T1",
        help="fit the samples of the --log before it from T0 to T1 [s, the log's clock] (repeat; default: all)",
    )
    p.add_argument(
        "--holdout",
        dest="holdout",
        action=_SpanAction,
        metavar="T0:T1",
        help="replay T0 to T1 [s] of the --log before it with the base and the identified file, and compare (not fitted)",
    )
    p.add_argument(
        "--format", choices=("csv", "ulog", "crazyflie"), help="the logs' format (default: by suffix, .csv or .ulg)"
    )
    p.add_argument(
        "--command",
        choices=("speed", "normalized"),
        help="what a csv log's u columns are: rotor speeds [rad/s] or normalised commands in [0, 1]",
    )
    p.add_argument(
        "--estimate",
        metavar="NAMES",
        help="comma-separated: b, d, Ix, Iy, Iz, tau, or b_i, d_i for rotor i's own, thrust_model_factor (the thrust "
        "curve f u^2 + (1 - f) u of normalised commands), and where the file has [aero] "
        "terms and the log velocity and attitude c_Dx, c_Dy, c_Dz, k_d, k_z, k_flap, k_h (default b,d,Ix,Iy,tau; "
        "a flight log fixes only d / Iz, not both)",
    )
    p.add_argument(
        "--full-speed",
        type=Bounded(0.0, 1e5, "rad/s", low_open=True),
        metavar="RAD_S",
        help="rotor speed at a normalised command of 1 [rad/s] (default: the file's [motor] full_speed, by default "
        "Omega_max at V_nom)",
    )
    p.add_argument(
        "--inertia-ratio",
        type=Bounded(0.1, 10.0, low_open=True),
        metavar="R",
        help="Iz = R (Ix + Iy) / 2, which lets d be estimated with Ix and Iy",
    )
    p.add_argument(
        "--accel-bias",
        action="store_true",
        help="fit a constant accelerometer offset on each axis (needs thrust changes)",
    )
    p.add_argument(
        "--tau",
        type=Bounded(1e-4, 10.0, "s", low_open=True),
        metavar="S",
        help="a fixed rotor-speed lag [s] (without tau in --estimate)",
    )
    p.add_argument(
        "--filter-window",
        type=Bounded(0.002, 1.0, "s"),
        default=0.04,
        metavar="S",
        help="the Savitzky-Golay window [s] of the differentiated gyro (default 0.04)",
    )
    p.add_argument(
        "--output-error",
        action="store_true",
        help="refine the equation error's estimates by output error: the model's simulated body rates and "
        "rotor speeds against the gyro itself, multiple shooting by constrained Gauss-Newton (Bock 1983)",
    )
    p.add_argument(
        "--shooting-interval",
        type=Bounded(0.01, 10.0, "s"),
        metavar="S",
        help="--output-error: the length [s] of a shooting interval (default 0.2)",
    )
    _output_option(
        p, "--out", "folder", metavar="DIR", help="write identified.toml, identification.json and .txt, figures"
    )
    p.add_argument(
        "--no-figures",
        action="store_true",
        help="with --out: write the files without the figures (saves a few seconds on long logs)",
    )
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    _output_option(
        p,
        "--synthesize",
        "file",
        (".csv",),
        metavar="FILE.csv",
        help="instead: write a synthetic csv log of the --params vehicle (multisine excitation, sensor noise, gaps)",
    )
    p.add_argument(
        "--duration", type=Bounded(1.0, 3600.0, "s"), default=30.0, help="--synthesize: length [s] (default 30)"
    )
    p.add_argument(
        "--rate", type=Bounded(50.0, 10000.0, "Hz"), default=1000.0, help="--synthesize: rate [Hz] (default 1000)"
    )
    p.add_argument(
        "--seed", type=Bounded(0, 2**31 - 1, integer=True), default=0, help="--synthesize: noise seed (default 0)"
    )
    p.add_argument(
        "--speed",
        type=Bounded(0.0, 50.0, "m/s"),
        default=0.0,
        metavar="M_S",
        help="--synthesize: fly about, tracking a velocity set-point multisine of this peak [m/s] on x and y (a "
        "quarter on z), for the [aero] coefficients (default 0: near hover); the log has motion-capture attitude, "
        "position and velocity columns with it or when the file has [aero] terms",
    )
    p.set_defaults(run=_cmd_identify, logs=[])

    p = sub.add_parser("bench", help="benchmark the generated step against baselines (a table, not a test)")
    _add_params(p)
    p.add_argument(
        "--steps", type=Bounded(1, 10**8, integer=True), default=1_000_000, help="C loop length (default 1e6)"
    )
    p.add_argument(
        "--repeats", type=Bounded(1, 100, integer=True), default=5, help="best of this many C loops (default 5)"
    )
    p.add_argument("--json", action="store_true", help="print the rows and targets as JSON")
    p.set_defaults(run=_cmd_bench)
    _show_ranges(parser)
    return parser


def _show_ranges(parser: argparse.ArgumentParser) -> None:
    """Append each numeric option's range (its Bounded parser's text) to its --help, in every
    subcommand, where the help does not state it already."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                _show_ranges(sub)
        elif isinstance(action.type, Bounded) and action.help and action.type.text not in action.help:
            action.help = f"{action.help}; {action.type.text}"


def _print_warning(message, category, filename, lineno, file=None, line=None):
    label = "warning" if issubclass(category, QuadgenWarning) else category.__name__
    print(f"quadgen: {label}: {message}", file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; returns the exit status (0 ok, 2 bad input or infeasible request)."""
    with warnings.catch_warnings():  # restores showwarning and the filters when the command ends
        warnings.showwarning = _print_warning
        return _run(argv)


def _run(argv) -> int:
    try:
        args = build_parser().parse_args(argv)
        check_outputs(args)
        return args.run(args)
    except QuadgenError as exc:
        print(f"quadgen: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        # Every writer stages its output and removes the staging on any exception, so nothing is
        # left behind; one line, and the shell's status for SIGINT.
        print("quadgen: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        # The reader of the output went away (quadgen show | head): stop quietly, as a Unix tool
        # does, with the shell's status for SIGPIPE; what is still buffered for stdout goes to
        # /dev/null, so that Python's flush at exit does not report the pipe a second time.
        try:
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        except (OSError, ValueError):  # stdout is not a file (a test's capture)
            pass
        return EXIT_BROKEN_PIPE


if __name__ == "__main__":
    sys.exit(main())
