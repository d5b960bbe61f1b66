"""The paper-conformance report: each printed equation and value against the derivation.

Differences are found by comparing, never looked up: each expression is expanded and its
terms grouped by their variable part (states, inputs, rotor speeds, trigonometric factors);
the parameter coefficients of each group are then compared.  A coefficient ratio of -1 is
reported as a sign, any other constant ratio as a factor, a missing group as a missing term.
Printed numbers are compared with the derived value within their printed precision.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import sympy as sp

from quadgen.model import paper_equations as paper
from quadgen.model.errors import QuadgenError
from quadgen.model.frames import body_to_inertial
from quadgen.model.kinematics import ThrustPulse, VerticalMotion
from quadgen.model.parameters import SPEC_BY_KEY, Parameters, load_parameters, toml_literal
from quadgen.model.quadrotor import QuadrotorModel, build_model
from quadgen.model.rotors import residual_rotor_speed, rotor_layout

# A printed figure read off a plot ("about 209 m") agrees within one unit of its last digit.
READING_TOLERANCE_DIGITS = 1.0
# How near a numeric reinterpretation of a printed value must come to be named as its origin.
EXPLANATION_TOLERANCE = 0.01
# Two values of a key are the same vehicle when they differ by unit-conversion rounding only:
# pint converts with a few float multiplications, each within 1 ulp (2.2e-16) of exact.
SAME_VALUE_RTOL = 1e-12

#: The keys that each numeric row of the report depends on.  The printed numbers are for the
#: paper's own vehicle (Tables I-III, the shipped preset); a file that differs from it on these
#: keys is not compared with them, the paper's vehicle is, and the detail says so.
#: (18) and (19) both need CT and CP: the search for a printed value's origin tries either.
NUMERIC_ROW_KEYS = {"18": ("CT", "CP", "rho", "D"), "19": ("CT", "CP", "rho", "D"), "IV": ("m", "g")}


@dataclass(frozen=True)
class Finding:
    """One row of the report: the equation number, ``agrees`` or ``differs``, and how."""

    equation: str
    verdict: str
    detail: str

    def as_dict(self) -> dict:
        return {"equation": self.equation, "verdict": self.verdict, "detail": self.detail}


# --- symbolic comparison ------------------------------------------------------------------------
def _group_by_variables(expr: sp.Expr, variables: set) -> dict:
    groups: dict = {}
    for term in sp.Add.make_args(sp.expand(expr)):
        var_part, par_part = [], []
        for factor in sp.Mul.make_args(term):
            (var_part if factor.free_symbols & variables else par_part).append(factor)
        key = sp.Mul(*var_part)
        groups[key] = groups.get(key, 0) + sp.Mul(*par_part)
    return {k: v for k, v in groups.items() if sp.cancel(v) != 0}


def compare_expressions(derived: sp.Expr, printed: sp.Expr, variables: set) -> list[str]:
    """Differences between two expressions, term group by term group; empty when equal."""
    if sp.expand(derived - printed) == 0 or sp.trigsimp(sp.expand(derived - printed)) == 0:
        return []
    whole = sp.cancel(printed / derived) if derived != 0 else sp.nan
    if whole.is_number and whole.is_finite and whole != 1:
        kind = "opposite sign" if whole == -1 else f"factor {sp.sstr(whole)}"
        return [f"{kind} of the whole expression: paper {sp.sstr(printed)}, derivation {sp.sstr(derived)}"]
    got = _group_by_variables(derived, variables)
    shown = _group_by_variables(printed, variables)
    differences = []
    for key in sorted(set(got) | set(shown), key=sp.default_sort_key):
        term = sp.sstr(key)
        if key not in shown:
            differences.append(f"the paper lacks the term {sp.sstr(got[key] * key)}")
        elif key not in got:
            differences.append(f"the paper has a term {sp.sstr(shown[key] * key)} that the derivation lacks")
        else:
            ratio = sp.cancel(shown[key] / got[key])
            if ratio == 1:
                continue
            where = f"in the term of {term}: paper {sp.sstr(sp.factor(shown[key]))}, derivation {sp.sstr(sp.factor(got[key]))}"
            if ratio == -1:
                differences.append(f"opposite sign {where}")
            elif ratio.is_number:
                differences.append(f"factor {sp.sstr(ratio)} {where}")
            else:
                differences.append(f"different coefficient {where}")
    return differences


def _finding(equation: str, differences: list[str], agree_detail: str) -> Finding:
    if differences:
        return Finding(equation, "differs", "; ".join(differences))
    return Finding(equation, "agrees", agree_detail)


# --- the derived counterparts of each printed equation -------------------------------------------
def _check_model(params: Parameters) -> QuadrotorModel:
    """The paper's formulation in speed mode, in the parameter file's frame, without aerodynamic
    terms (the paper has none; :func:`comparison_scope` says so)."""
    return build_model(params.without_aero(rotation="paper", inputs="speed", inductance=False))


def comparison_scope(params: Parameters) -> list[str]:
    """What the report compares where the file is not the paper's form: the equations are always
    those of the paper form with speed inputs, without aerodynamic terms, in the file's frame."""
    notes = []
    o = params.options
    if (o.rotation, o.inputs) != ("paper", "speed"):
        notes.append(
            f"the paper's equations are compared with quadgen's paper form and speed inputs, in the file's "
            f"frame; this file's model is rotation = {toml_literal(o.rotation)}, inputs = {toml_literal(o.inputs)}"
        )
    if params.aero:
        notes.append("the file's [aero] terms are left out: the paper's model has none")
    return notes


def _rotation_findings() -> list[Finding]:
    derived = body_to_inertial(paper.phi, paper.theta, paper.psi).T
    differences = []
    angles = {paper.phi, paper.theta, paper.psi}
    for i in range(3):
        for j in range(3):
            for diff in compare_expressions(derived[i, j], paper.EQ2_ROTATION[i, j], angles):
                differences.append(f"entry ({i + 1},{j + 1}): {diff}")
    return [_finding("2", differences, "R_0^1 equals R^T, R = Rz(psi) Ry(theta) Rx(phi), entry by entry")]


def _mixer_findings(model: QuadrotorModel) -> list[Finding]:
    speeds = sp.Matrix([model.symbol(f"Omega_{i}") for i in range(1, 5)])
    wrench = model.mixer * speeds.applyfunc(lambda w: w**2)
    l = model.symbol("l")
    derived = {"U1": wrench[0], "U2": wrench[1] / l, "U3": wrench[2] / l, "U4": wrench[3]}
    meaning = {
        "U1": "total thrust",
        "U2": "roll moment / l",
        "U3": "pitch moment / l",
        "U4": "yaw moment, from the drag reaction -s_i d Omega_i^2 of the spin directions",
    }
    findings = []
    for name in ("U1", "U2", "U3", "U4"):
        diffs = compare_expressions(derived[name], paper.EQ7_INPUTS[name], set(speeds))
        if diffs:
            diffs.append(f"the derivation's {name} is the {meaning[name]}")
        findings.append(_finding(f"7.{name}", diffs, f"{name} = {sp.sstr(sp.factor(derived[name]))} ({meaning[name]})"))
    layout = rotor_layout(model.params.options.frame, l)
    omega_r = residual_rotor_speed(layout, list(speeds))
    diffs = compare_expressions(omega_r, paper.EQ8_RESIDUAL_SPEED, set(speeds))
    findings.append(_finding("8", diffs, f"Omega_r = sum s_i Omega_i = {sp.sstr(omega_r)}"))
    return findings


def _acceleration_findings(model: QuadrotorModel) -> list[Finding]:
    l = model.symbol("l")
    to_paper = {
        model.symbol("T"): paper.U1,
        model.symbol("tau_x"): l * paper.U2,
        model.symbol("tau_y"): l * paper.U3,
        model.symbol("tau_z"): paper.U4,
    }
    variables = set(model.x) | {paper.U1, paper.U2, paper.U3, paper.U4, paper.Omega_r}
    variables |= {sp.sin(a) for a in (paper.phi, paper.theta, paper.psi)}
    variables |= {sp.cos(a) for a in (paper.phi, paper.theta, paper.psi)}
    findings = []
    for number, printed in paper.EQ9_14_ACCELERATIONS.items():
        row = model.state_index(paper.EQ9_14_STATE[number])
        derived = model.h[row].xreplace(to_paper)
        diffs = compare_expressions(derived, printed, variables)
        findings.append(_finding(number, diffs, f"{paper.EQ9_14_STATE[number]}' = {sp.sstr(derived)}"))
    return findings


def _values_text(params: Parameters, keys) -> str:
    """``body.m = 2 kg, body.g = 9.81 m/s^2``: values as the file names them, SI units."""
    return ", ".join(
        f"{SPEC_BY_KEY[k].section}.{k} = {params[k]:g}" + (f" {SPEC_BY_KEY[k].unit}" if SPEC_BY_KEY[k].unit else "")
        for k in keys
    )


def _paper_vehicle_for(params: Parameters, row: str, paper_vehicle: Parameters) -> tuple[Parameters, str]:
    """The vehicle to compare the printed numbers of ``row`` with, and a note when it is not ``params``."""
    keys = NUMERIC_ROW_KEYS[row]
    differing = [k for k in keys if not math.isclose(params[k], paper_vehicle[k], rel_tol=SAME_VALUE_RTOL)]
    if not differing:
        return params, ""
    tables = " and ".join(sorted({SPEC_BY_KEY[k].source for k in keys}))
    note = (
        f"with the paper's own vehicle ({paper_vehicle.source}, {tables}: {_values_text(paper_vehicle, keys)}), "
        f"for which the number is printed; {params.source} has {_values_text(params, differing)}"
    )
    return paper_vehicle, note


def _value_finding(
    number: str,
    name: str,
    printed: paper.PrintedValue,
    vehicle: Parameters,
    derived_formula: str,
    unit: str,
    note: str = "",
) -> Finding:
    values = dict(vehicle.values)
    derived_value = getattr(vehicle, name)
    own = float(
        printed.formula.subs(
            {paper.CT: values["CT"], paper.CP: values["CP"], paper.rho: values["rho"], paper.D: values["D"]}
        )
    )
    tol = printed.half_unit_in_last_digit
    rel = printed.value / derived_value - 1
    suffix = f"; {note}" if note else ""
    if abs(rel) <= tol:
        return Finding(number, "agrees", f"{name} = {derived_value:.4g} {unit}, printed {printed.text}{suffix}")
    parts = [
        f"printed {name} = {printed.text}; derivation {name} = {derived_formula} = {derived_value:.4g} {unit} "
        f"per (rad/s)^2, so the printed value is {printed.value / derived_value:.4g} times the derived one"
    ]
    own_rel = printed.value / own - 1
    parts.append(
        f"the paper's own formula {sp.sstr(printed.formula)} gives {own:.4g} "
        f"({'consistent' if abs(own_rel) <= EXPLANATION_TOLERANCE else 'inconsistent'} with the print, {own_rel:+.2%})"
    )
    explanation = _explain_value(printed.value, values)
    if explanation:
        parts.append(f"the printed number matches {explanation}")
    if note:
        parts.append(note)
    return Finding(number, "differs", "; ".join(parts))


def _explain_value(value: float, v: dict) -> str:
    """Search propeller-formula variants for the one nearest a printed value, within 1 %."""
    best = None
    for coef_name in ("CT", "CP"):
        for power in (4, 5):
            for turns, per in (
                (0, "no 2*pi conversion: a per-rev/s coefficient used per rad/s"),
                (2, "per (rad/s)^2 with n = Omega/(2*pi)"),
                (3, "per (rad/s)^2 with n = Omega/(2*pi) and CQ = CP/(2*pi)"),
            ):
                candidate = v[coef_name] * v["rho"] * v["D"] ** power / (2 * math.pi) ** turns
                rel = value / candidate - 1
                text = f"{coef_name}*rho*D^{power}" + (f"/(2*pi)^{turns}" if turns else "")
                if abs(rel) <= EXPLANATION_TOLERANCE and (best is None or abs(rel) < abs(best[0])):
                    best = (rel, f"{text} = {candidate:.4g} ({per}, {rel:+.2%})")
    return best[1] if best else ""


def _figure_findings(model: QuadrotorModel, note: str = "") -> list[Finding]:
    values = {q.symbol: q.value for q in model.parameters}
    level = {model.symbol("phi"): 0, model.symbol("theta"): 0, model.symbol("T"): paper.SECTION4_THRUST}
    row = model.state_index("z_dot")
    accel = float(model.h[row].xreplace(level).xreplace(values))
    m, g = model.params["m"], model.params["g"]
    # The level-attitude acceleration from the model fixes the thrust-to-mass map used below.
    motion = VerticalMotion((ThrustPulse(0.0, paper.SECTION4_BURN, (accel + g) * m),), m=m, g=g)
    t_apex, z_apex = motion.apex(paper.SECTION4_END)
    z_end = float(motion.state([paper.SECTION4_END])[0][0])
    findings = []
    for fig, derived, extra in (
        (paper.SECTION4_APEX, z_apex, f" at t = {t_apex:.4f} s"),
        (paper.SECTION4_Z_END, z_end, ""),
    ):
        digits = fig.text.split(".")[1] if "." in fig.text else ""
        unit_last = 10.0 ** -len(digits)
        tol = READING_TOLERANCE_DIGITS * unit_last if fig.about else 0.5 * unit_last
        label = f"IV.{'apex' if fig is paper.SECTION4_APEX else 'z16'}"
        text = (
            f"{fig.name} for {paper.SECTION4_THRUST} N over {paper.SECTION4_BURN} s: closed form (20)-(23) "
            f"gives {derived:.6g} {fig.unit}{extra}; paper {'about ' if fig.about else ''}{fig.text} {fig.unit}"
        )
        suffix = f"; {note}" if note else ""
        if abs(derived - fig.value) <= tol:
            findings.append(Finding(label, "agrees", text + suffix))
        else:
            findings.append(
                Finding(
                    label,
                    "differs",
                    f"{text}; off by {derived - fig.value:+.4g} {fig.unit}, "
                    f"beyond the printed precision ({tol:g} {fig.unit}){suffix}",
                )
            )
    return findings


def conformance_report(params: Parameters) -> list[Finding]:
    """Compare eqs. (2), (7), (8), (9)-(14), values (18)-(19) and the section IV figures.

    The symbolic rows use the file's vehicle and frame.  The numeric rows, (18), (19) and
    section IV, compare the paper's printed numbers with the paper's own vehicle: the file's
    values where they agree with Tables I-III, else the shipped preset's (see
    :data:`NUMERIC_ROW_KEYS`), and the detail then names both.
    """
    if not params.is_shorthand_frame:
        raise QuadgenError(
            f"{params.source}: check-paper compares the paper's printed equations, which are those of its "
            f'quadrotor (frame = "plus" | "x"); this file has {params.n_rotors} [[rotor]] tables'
        )
    model = _check_model(params)
    findings = _rotation_findings()
    findings += _mixer_findings(model)
    findings += _acceleration_findings(model)
    paper_vehicle = load_parameters()
    b_vehicle, b_note = _paper_vehicle_for(params, "18", paper_vehicle)
    findings.append(_value_finding("18", "b", paper.EQ18_B, b_vehicle, "CT*rho*D^4/(2*pi)^2", "N*s^2", b_note))
    d_vehicle, d_note = _paper_vehicle_for(params, "19", paper_vehicle)
    findings.append(_value_finding("19", "d", paper.EQ19_D, d_vehicle, "CP*rho*D^5/(2*pi)^3", "N*m*s^2", d_note))
    iv_vehicle, iv_note = _paper_vehicle_for(params, "IV", paper_vehicle)
    findings += _figure_findings(model if iv_vehicle is params else _check_model(iv_vehicle), iv_note)
    return findings
