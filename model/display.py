"""Readable text of a derived model, for ``quadgen show``: equations, parameters, derived values."""

from __future__ import annotations

import sympy as sp

from quadgen.model.parameters import NUMERIC_PARAMETERS, WIND, WIND_KEYS, Parameters
from quadgen.model.quadrotor import QuadrotorModel


def parameter_table(params: Parameters) -> str:
    """The primary parameters (SI) with unit and source, then the derived quantities.

    A value changed by :meth:`Parameters.replace` shows ``replace()`` as its source.
    """
    where = f"{params.source}, sha256 {params.sha256[:12]}"
    if params.changes:  # the hash is of the file as read, not of the changed set
        where = f"{params.source}; sha256 {params.sha256[:12]} is of {params.file}, before the changes"
    lines = [f"Parameters ({where})", f"  {'key':<24}{'value':>14}  {'unit':<10} {'source':<16} description"]
    for spec in NUMERIC_PARAMETERS:
        if spec.key not in params.values:  # body.l, where [[rotor]] tables place the rotors
            continue
        if spec.key in WIND_KEYS:  # the wind as the file writes it: one array (after the loop)
            continue
        origin = params.origin(spec.key)
        lines.append(
            f"  {spec.section + '.' + spec.key:<24}{params[spec.key]:>14.6g}  {spec.unit or '-':<10} "
            f"{origin:<16} {spec.description}"
        )
    wind = "[" + ", ".join(f"{params[k]:g}" for k in WIND_KEYS) + "]"
    origins = {params.origin(k) for k in WIND_KEYS}
    lines.append(
        f"  {'aero.' + WIND:<24}{wind:>14}  {'m/s':<10} {' / '.join(sorted(origins)):<16} "
        f"wind velocity [wx, wy, wz], inertial (z up); runtime parameters {', '.join(WIND_KEYS)}"
    )
    shorthand = "" if params.rotors else f" (frame = {params.options.frame!r}, l)"
    own = not params.has_uniform_rotors  # then each rotor's b, d, J_rot, its own marked *
    columns = ", b [N s^2], d [N m s^2], J_rot [kg m^2] (* its own)" if own else ""
    lines.append(
        f"Rotors{shorthand}: position [m], axis, spin (+1 counter-clockwise seen from the thrust side){columns}"
    )
    for g, c in zip(params.geometry, params.rotor_coefficients):
        position = ", ".join(f"{v:.6g}" for v in g.position)
        axis = ", ".join(f"{v:.6g}" for v in g.axis)
        line = f"  {g.index:<4}({position})  ({axis})  {g.spin:+d}"
        if own:
            marks = [
                f"{value:.6g}{'*' if g.own(*keys) else ''}"
                for value, keys in ((c.b, ("b", "D", "CT")), (c.d, ("d", "D", "CP")), (c.J_rot, ("J",)))
            ]
            line += "  " + "  ".join(marks)
        lines.append(line)
    lines.append("Derived")
    for q in params.derived():
        lines.append(f"  {q.name:<24}{q.value:>14.6g}  {q.unit:<10} {q.formula}")
    return "\n".join(lines)


# Equations whose pretty form is wider than this are shown with their common subexpressions
# named (``quadgen show``; ``--full`` prints them expanded): the aero preset's ran to 4,600 columns.
WIDE = 160


def equations_text(model: QuadrotorModel, full: bool = False) -> str:
    """The input stage v = g(u) and the state equations xdot = h(x, v), one per line.

    Where an equation is wider than WIDE columns (and not ``full``), the common subexpressions of
    every equation are named a0, a1, ... (SymPy's cse) and listed first, one per line
    (:func:`latex_document` is the same as a LaTeX document).
    """
    lines = [
        f"Configuration: {model.params.options.text()}",
        "States: " + ", ".join(f"{s.name} [{s.unit}]" for s in model.states),
        "Inputs: " + ", ".join(f"{s.name} [{s.unit}]" for s in model.inputs),
    ]
    stage = list(zip(model.stage, model.stage_exprs)) if model.stage else []
    states = list(zip(model.states, model.h))

    shown = _pretty_equations(stage, states)
    if full or not _is_wide(shown):
        if stage:
            lines.append(_stage_title(model))
            lines += shown[: len(stage)]
        lines.append("State equations:")
        lines += shown[len(stage) :]
        return "\n".join(lines)
    named, reduced = sp.cse([e for _, e in stage] + [e for _, e in states], symbols=sp.numbered_symbols("a"))
    lines.append(
        f"Common subexpressions (a0 to a{len(named) - 1}; the equations are wider than {WIDE} columns, "
        "quadgen show --full prints them expanded):"
    )
    lines += [f"  {w} = {sp.sstr(e)}" for w, e in named]
    if stage:
        lines.append(_stage_title(model))
        lines += [f"  {sig.name} = {sp.sstr(e)}" for (sig, _), e in zip(stage, reduced)]
    lines.append("State equations:")
    lines += [f"  d({sig.name})/dt = {sp.sstr(e)}" for (sig, _), e in zip(states, reduced[len(stage) :])]
    return "\n".join(lines)


def _stage_title(model: QuadrotorModel) -> str:
    """The heading of the input stage's equations: the mixer's, or the commanded speeds of motor
    commands (the mode's command stage)."""
    if model.mode.has_input_stage:
        return "Input stage (mixer, eq. 7, and residual speed, eq. 8):"
    return "Input stage (commanded rotor speeds, PX4's thrust model):"


def _pretty(lhs: str, rhs: sp.Expr) -> str:
    """``lhs = rhs`` in SymPy's ASCII pretty form, the = on the middle row of a tall rhs."""
    body = sp.pretty(rhs, use_unicode=False, wrap_line=False)
    pad = " " * (len(lhs) + 3)
    rows = body.split("\n")
    mid = len(rows) // 2
    return "\n".join((f"{lhs} = " if k == mid else pad) + r for k, r in enumerate(rows))


def _pretty_equations(stage, states) -> list[str]:
    return [_pretty(f"  {sig.name}", e) for sig, e in stage] + [_pretty(f"  d({sig.name})/dt", e) for sig, e in states]


def _is_wide(shown: list[str]) -> bool:
    """Whether any pretty-printed equation is wider than WIDE columns: the common subexpressions
    are then named, in the text and in LaTeX alike, unless ``full``."""
    return max(len(row) for block in shown for row in block.split("\n")) > WIDE


_LATEX_SPECIAL = {c: "\\" + c for c in "&%$#_{}"} | {"~": r"\textasciitilde{}", "^": r"\textasciicircum{}"}


def _latex_text(text: str) -> str:
    """Plain text for LaTeX's text mode: its special characters escaped (``speed_command``)."""
    return "".join(_LATEX_SPECIAL.get(c, r"\textbackslash{}" if c == "\\" else c) for c in text)


def latex_document(model: QuadrotorModel, full: bool = False, appendix: str = "") -> str:
    r"""The equations as a LaTeX document, compilable as it is (amsmath and geometry, both in every
    LaTeX installation): one align* per section, every left-hand side in math (the input stage's
    signals, d/dt of the states), a rate state ``phi_dot`` written as its dot, ``\dot{\phi}``.
    Where an equation is wider than WIDE columns (and not ``full``), the common subexpressions are
    named :math:`a_0, a_1, \dots` first, as in the text.  ``appendix`` (``quadgen show``'s
    parameter table) follows verbatim, in a small font."""
    o = model.params.options
    dotted = {
        s.symbol: r"\dot{" + sp.latex(sp.Symbol(s.name.removesuffix("_dot"))) + "}"
        for s in model.states
        if s.name.endswith("_dot")
    }

    def tex(expr) -> str:
        return sp.latex(expr, symbol_names=dotted)

    def align(rows: list[str]) -> list[str]:
        return [r"\begin{align*}", " \\\\\n".join(rows), r"\end{align*}"]

    stage = list(zip(model.stage, model.stage_exprs)) if model.stage else []
    states = list(zip(model.states, model.h))
    out = [
        r"\documentclass{article}",
        r"\usepackage{amsmath}",
        r"\usepackage[margin=1cm,landscape]{geometry}",
        r"\allowdisplaybreaks",
        r"\begin{document}",
        r"\section*{Model: " + _latex_text(o.text(", ")) + "}",
    ]
    if not full and _is_wide(_pretty_equations(stage, states)):
        named, reduced = sp.cse([e for _, e in stage + states], symbols=sp.numbered_symbols("a_"))
        stage, states = (
            [(sig, e) for (sig, _), e in zip(stage, reduced)],
            [(sig, e) for (sig, _), e in zip(states, reduced[len(stage) :])],
        )
        out += [
            r"\subsection*{Common subexpressions}",
            f"The equations are wider than {WIDE} columns, so their common subexpressions are named "
            f"${tex(named[0][0])}$ to ${tex(named[-1][0])}$ "
            r"(\texttt{quadgen show -{}-latex -{}-full} prints them expanded).",
            *align([f"{tex(w)} &= {tex(e)}" for w, e in named]),
        ]
    if stage:
        out += [r"\subsection*{Input stage}", *align([f"{tex(sig.symbol)} &= {tex(e)}" for sig, e in stage])]
    out += [
        r"\subsection*{State equations}",
        *align([rf"\frac{{d}}{{dt}} {tex(sig.symbol)} &= {tex(e)}" for sig, e in states]),
    ]
    if appendix:
        out += [r"\subsection*{Parameters}", r"{\footnotesize", r"\begin{verbatim}", appendix, r"\end{verbatim}", "}"]
    out.append(r"\end{document}")
    return "\n".join(out)
