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


def equations_text(model: QuadrotorModel, latex: bool = False) -> str:
    """The input stage v = g(u) and the state equations xdot = h(x, v), one per line."""
    lines = [
        f"Configuration: {model.params.options.text()}",
        "States: " + ", ".join(f"{s.name} [{s.unit}]" for s in model.states),
        "Inputs: " + ", ".join(f"{s.name} [{s.unit}]" for s in model.inputs),
    ]

    def show(lhs: str, rhs: sp.Expr) -> str:
        if latex:
            return f"{lhs} = {sp.latex(rhs)}"
        body = sp.pretty(rhs, use_unicode=False, wrap_line=False)
        pad = " " * (len(lhs) + 3)
        rows = body.split("\n")
        mid = len(rows) // 2
        return "\n".join((f"{lhs} = " if k == mid else pad) + r for k, r in enumerate(rows))

    if model.stage:
        lines.append("Input stage (mixer, eq. 7, and residual speed, eq. 8):")
        for sig, expr in zip(model.stage, model.stage_exprs):
            lines.append(show(f"  {sig.name}", expr))
    lines.append("State equations:")
    for sig, expr in zip(model.states, model.h):
        name = f"d({sig.name})/dt" if not latex else rf"\dot{{{sp.latex(sig.symbol)}}}"
        lines.append(show(f"  {name}", expr))
    return "\n".join(lines)
