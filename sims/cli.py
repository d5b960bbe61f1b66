"""The ``quadgen`` command line: one entry point, one subcommand per job.

Bad input (a parameter file, an option) gives one line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings

from quadgen.model.errors import QuadgenError, QuadgenWarning

EXIT_USAGE = 2


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (no usage block) and exit status 2."""

    def error(self, message):  # noqa: D401 - argparse API
        where = "" if self.prog == "quadgen" else f"{self.prog.removeprefix('quadgen ')}: "
        raise QuadgenError(f"{where}{message}")


def _add_params(p: argparse.ArgumentParser) -> None:
    p.add_argument("--params", metavar="FILE", help="parameter file (TOML); default: the paper's preset")


def _load(args):
    from quadgen.model.parameters import load_parameters

    return load_parameters(args.params)


# --- subcommands -------------------------------------------------------------------------------
def _cmd_show(args) -> int:
    from quadgen.model.display import equations_text, parameter_table
    from quadgen.model.quadrotor import build_model

    params = _load(args)
    print(equations_text(build_model(params), latex=args.latex))
    print()
    print(parameter_table(params))
    return 0


def _cmd_check_paper(args) -> int:
    from quadgen.model.conformance import conformance_report

    findings = conformance_report(_load(args))
    if args.json:
        print(json.dumps([f.as_dict() for f in findings], indent=2))
        return 0
    width = max(len(f.equation) for f in findings)
    for f in findings:
        print(f"({f.equation}){' ' * (width - len(f.equation))}  {f.verdict:<7}  {f.detail}")
    n = sum(f.verdict == "differs" for f in findings)
    print(f"\n{len(findings)} items compared: {len(findings) - n} agree, {n} differ.")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="quadgen", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("show", help="print the derived equations, parameters and derived values")
    _add_params(p)
    p.add_argument("--latex", action="store_true", help="print the equations as LaTeX")
    p.set_defaults(run=_cmd_show)

    p = sub.add_parser("check-paper", help="compare the paper's printed equations with the derivation")
    _add_params(p)
    p.add_argument("--json", action="store_true", help="print a JSON list of {equation, verdict, detail}")
    p.set_defaults(run=_cmd_check_paper)

    for register in _EXTRA_COMMANDS:
        register(sub, _add_params)
    return parser


_EXTRA_COMMANDS: list = []


def _print_warning(message, category, filename, lineno, file=None, line=None):
    label = "warning" if issubclass(category, QuadgenWarning) else category.__name__
    print(f"quadgen: {label}: {message}", file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; returns the exit status (0 ok, 2 bad input or infeasible request)."""
    previous = warnings.showwarning
    warnings.showwarning = _print_warning
    try:
        args = build_parser().parse_args(argv)
        return args.run(args)
    except QuadgenError as exc:
        print(f"quadgen: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    finally:
        warnings.showwarning = previous


if __name__ == "__main__":
    sys.exit(main())
