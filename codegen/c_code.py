"""The embeddable C code: per prefix P the plant, one header ``P.h`` and one source ``P.c`` (the
model, step, Jacobian, state error and the ``_p`` forms: all an embedded target compiles), and
the batches for hosts, ``P_batch.h`` and ``P_batch.c`` (``P_simulate_batch``,
``P_simulate_feedback``, OpenMP where compiled with ``-fopenmp``), which call the public
functions of ``P.c`` only, and the structure-of-arrays batches ``P_simd.h`` and ``P_simd.c``
(``P_simulate_batch_soa``, ``P_step_batch_soa``: an AVX2 kernel across vehicles, emitted from the
same graphs as the ``_p`` forms, with the scalar ``P_step_p`` as fallback), in their own
translation unit, compiled with their own flags (:data:`quadgen.codegen.c_runtime.SIMD_FLAGS`).

The arithmetic comes from CasADi's SX graphs with the model parameters as symbols
(:func:`parametric_functions`): the input stage (mixer), the state stage (rigid body and motors)
and the Jacobian by algorithmic differentiation.  :mod:`quadgen.codegen.c_emitter` turns each
into named single-assignment statements; each parameter is read through an access string, here
the ``static const P_<name>`` that binds it to its value.  The C text itself comes from the
Jinja2 templates in ``codegen/templates`` (``header.h.j2``, ``source.c.j2``; ``batch.h.j2``,
``batch.c.j2``; ``simd.h.j2``, ``simd.c.j2``).
"""

from __future__ import annotations

import dataclasses
import os
import re
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from pathlib import Path

import casadi as ca
import jinja2
import numpy as np

from quadgen.codegen.c_emitter import Body, CArray, CParameters, Statement, c_literal, count_text, emit_body
from quadgen.codegen.c_runtime import ERROR_CODES, cache_dir
from quadgen.codegen.functions import (
    FRACTION_MAXIMUM,
    PARAMETER_RULES,
    ModelFunctions,
    euler_function,
    normalize_quaternion,
    parameter_rule,
)
from quadgen.codegen.linearize import LinearModel, error_states, rk4_max_stable_dt, state_error_function
from quadgen.codegen.options import codegen_options
from quadgen.codegen.trim import TrimResult, steady_speed
from quadgen.model.airframe import effectiveness_rank
from quadgen.model.errors import QuadgenError
from quadgen.model.extras import installed_version
from quadgen.model.parameters import NUMERIC_PARAMETERS, SPEC_BY_KEY
from quadgen.model.signals import SignalKind


@dataclass(frozen=True)
class CSources:
    """The generated files, by name: the plant ``P.h``, ``P.c`` (header, source), the host
    batches ``P_batch.h``, ``P_batch.c`` (batch_header, batch_source) and the SoA batches
    ``P_simd.h``, ``P_simd.c`` (simd_header, simd_source)."""

    header_name: str
    header: str
    source_name: str
    source: str
    batch_header_name: str
    batch_header: str
    batch_source_name: str
    batch_source: str
    simd_header_name: str
    simd_header: str
    simd_source_name: str
    simd_source: str

    @property
    def plant(self) -> dict[str, str]:
        """``P.h`` and ``P.c`` by name: all an embedded target compiles (and the FMU packs)."""
        return {self.header_name: self.header, self.source_name: self.source}

    @property
    def files(self) -> dict[str, str]:
        """Every generated C file by name: the plant, then the batches, then the SoA batches."""
        return {
            **self.plant,
            self.batch_header_name: self.batch_header,
            self.batch_source_name: self.batch_source,
            self.simd_header_name: self.simd_header,
            self.simd_source_name: self.simd_source,
        }

    def write(self, folder) -> Path:
        """Write every file into ``folder``; returns the path of ``P.c`` there."""
        folder = Path(folder)
        for name, text in self.files.items():
            (folder / name).write_text(text)
        return folder / self.source_name


def macro_name(name: str) -> str:
    """The C macro form of a signal or parameter name: ``Omega_1`` -> ``OMEGA_1`` (the header's
    ``P_STATE_*``, ``P_INPUT_*``; the FMU's wrapper uses the same)."""
    return "".join(c if c.isalnum() else "_" for c in name).upper()


def _array(values, real: str, per_line: int = 4, indent: str = "    ") -> str:
    items = [c_literal(float(v), real) for v in np.ravel(values)]
    rows = [", ".join(items[i : i + per_line]) for i in range(0, len(items), per_line)]
    return ",\n".join(indent + r for r in rows)


@dataclass(frozen=True)
class ParametricFunctions:
    """The SX functions the C is emitted from, with the parameter vector p as their last input.

    ``p`` is in ``model.parameters`` order; at ``p_default`` (the parameter file's values) each
    computes what the ModelFunctions of the same name compute with the numbers built in, to
    rounding (CasADi folds constants there, and divides by a symbol here).
    """

    input_stage: ca.Function  # (u, p) -> v
    state_stage: ca.Function  # (x, v, p) -> xdot
    jacobian: ca.Function  # (x, u, p) -> (A, B), sparse
    p_default: np.ndarray


def parametric_functions(functions: ModelFunctions) -> ParametricFunctions:
    """The stages and the Jacobian with p symbolic (``input_stage_p``, ``state_stage_p``,
    ``jacobian_p`` of codegen/functions.py), which the C evaluates at the file's values."""
    return ParametricFunctions(
        functions.input_stage_p, functions.state_stage_p, functions.jacobian_p, functions.default_parameters
    )


def c_parameter_names(names) -> dict[str, str]:
    """The C name of each model parameter (the ``P_params`` field, the tail of ``P_PARAM_*`` and of
    the ``static const P_p_*``), by its Python name (model.json's ``model_parameters``).

    C names must not differ only in case (MISRA C:2012 rules 5.x; the voltage mode with
    inductance has both the inductance ``L`` and the arm length ``l``).  The rule: a parameter
    keeps its name, unless another parameter of the model has the same name but for case.  Then,
    of the names equal but for case, the one with the fewest upper-case letters (then: the first
    in model order) keeps it, and each other one gets its section of the parameter file as a
    suffix, ``L`` -> ``L_motor`` (a number, ``_2``, ``_3``, ..., for a derived parameter, which has
    no section), repeated until no two C names are equal but for case.
    """
    names = list(names)
    groups: dict[str, list[str]] = {}
    for name in names:
        groups.setdefault(name.lower(), []).append(name)
    c_names = {name: name for name in names}
    taken = {name.lower() for name in names}
    for group in groups.values():
        if len(group) < 2:
            continue
        keeper = min(group, key=lambda n: (sum(c.isupper() for c in n), names.index(n)))
        for k, name in enumerate((n for n in group if n != keeper), start=2):
            suffix = SPEC_BY_KEY[name].section if name in SPEC_BY_KEY else str(k)
            c_name = f"{name}_{suffix}"
            while c_name.lower() in taken:
                c_name += "_"
            taken.add(c_name.lower())
            c_names[name] = c_name
    return c_names


def parameter_constant(prefix: str, c_name: str) -> str:
    """The C name of the ``static const`` that holds a parameter, by its C name (``quadrotor_p_m``;
    ``quadrotor_m`` would differ only in case from a macro such as ``QUADROTOR_D`` for ``d``)."""
    return f"{prefix.lower()}_p_{c_name}"


def parameter_field(c_name: str) -> str:
    """How a ``_p`` function reads a parameter, by its C name: the field of the ``P_params`` struct."""
    return f"p->{c_name}"


def parameter_checks(model, real: str = "double") -> tuple[list[dict], list[tuple[str, str, str]]]:
    """The rules of :func:`quadgen.codegen.functions.check_parameter_vector` for the C checker.

    Returns (one dict per parameter: name, C name, rule "positive", "non-negative", "fraction" or
    "finite", the C comparison with 0 and, for a fraction, the literal 1 of the C type ``real``), and the
    triangle-inequality triples (big, a, b: a + b < big is refused) when Ix, Iy, Iz are all
    parameters of f.  The rule of each parameter comes from the same function the Python
    checker uses, so the two cannot drift apart.
    """
    rules = []
    c_names = c_parameter_names(q.name for q in model.parameters)
    for q in model.parameters:
        rule = parameter_rule(model, q.name)
        op, text = PARAMETER_RULES[rule]
        upper = c_literal(FRACTION_MAXIMUM, real) if rule == "fraction" else None
        rules.append(dict(name=q.name, c_name=c_names[q.name], rule=rule, op=op, text=text, upper=upper))
    names = [q.name for q in model.parameters]
    inertia = [n for n in ("Ix", "Iy", "Iz") if n in names]
    triangle = []
    if len(inertia) == 3 and not inertia_products(model):
        for big in inertia:
            a, b = (k for k in inertia if k != big)
            c_names = c_parameter_names(names)
            triangle.append((c_names[big], c_names[a], c_names[b]))
    return rules, triangle


def inertia_products(model, zero: str = "0") -> dict[str, str]:
    """The C text of each inertia tensor entry (``p->Ixz``, or ``zero`` where a product is not a
    parameter of f) when some product of inertia is, else {}: the general tensor check of
    P_params_check (model/parameters.py ``check_inertia_tensor``), in the same arithmetic."""
    names = {q.name for q in model.parameters}
    if not names & {"Ixy", "Ixz", "Iyz"}:
        return {}
    c_names = c_parameter_names(q.name for q in model.parameters)
    return {n: (parameter_field(c_names[n]) if n in names else zero) for n in ("Ix", "Iy", "Iz", "Ixy", "Ixz", "Iyz")}


def _parameter_source(params, name: str) -> str:
    if name in SPEC_BY_KEY:
        spec = SPEC_BY_KEY[name]
        return f"{spec.section}.{spec.key} ({params.origin(name)})"
    own = re.fullmatch(r"rotor(\d+)_(b|d|J_rot)", name)
    if own:
        return f"rotor[{own.group(1)}]'s own {own.group(2)} (its [[rotor]] table)"
    geometry = re.fullmatch(r"(rotor|axis)(\d+)_([xyz])", name)
    if geometry:
        kind, index, axis = geometry.groups()
        return f"rotor[{index}].{'position' if kind == 'rotor' else 'axis'} {axis} (the file's [[rotor]] table)"
    if name.startswith("alloc"):
        return "derived, the minimum-norm allocation of the file's rotors (docs/conventions.md)"
    formula = next((q.formula for q in params.derived() if q.name == name), "")
    return f"derived, {name} = {formula}"


def macro_value(text: str) -> str:
    """A macro's replacement text as C reads it in any context: a negative number or an
    expression in parentheses (``(-0.225)``), a plain non-negative number or name as it is."""
    text = str(text)
    return text if re.fullmatch(r"[\w.]+(?:[eE][-+]\d+f?)?", text) else f"({text})"


def _template_cache() -> jinja2.BytecodeCache | None:
    """Jinja2's cache of compiled templates, in quadgen's cache folder (``QUADGEN_CACHE``, else
    ``~/.cache/quadgen``; the compiled C libraries' too): compiling the C templates costs a new
    process most of a second, loading them a few milliseconds.  Entries are keyed by the
    template's source, so an edited template is compiled afresh.  None (compile every time) where
    the folder cannot be made."""
    folder = cache_dir() / "templates"
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    if not os.access(folder, os.W_OK | os.X_OK):  # a read-only folder: Jinja2 would fail to write
        return None
    return jinja2.FileSystemBytecodeCache(str(folder))


@lru_cache(maxsize=4)
def templates(subfolder: str = "", trim: bool = True) -> jinja2.Environment:
    """The Jinja2 templates of ``codegen/templates/<subfolder>``: strict (an undefined name is an
    error); ``trim`` drops the newline after a block tag and the spaces before one (the C
    templates; the FMU's are written without).  Templates named ``*.xml.j2`` (the FMU's
    ``modelDescription.xml``) autoescape every value for XML (``&``, ``<``, ``>``, ``"``, ``'``);
    the C templates do not (C, not markup)."""
    folder = resources.files("quadgen.codegen").joinpath("templates", *([subfolder] if subfolder else []))
    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(folder)),
        bytecode_cache=_template_cache(),
        undefined=jinja2.StrictUndefined,
        trim_blocks=trim,
        lstrip_blocks=trim,
        keep_trailing_newline=True,
        autoescape=jinja2.select_autoescape(enabled_extensions=("xml.j2",), default_for_string=False, default=False),
    )
    env.filters["macro_value"] = macro_value
    return env


def _layout(group: str, signals) -> list[dict]:
    return [
        dict(group=group, macro=macro_name(s.name), name=s.name, unit=s.unit, description=s.description)
        for s in signals
    ]


def generate_c(
    functions: ModelFunctions, trim: TrimResult | None, lin: LinearModel | None, no_trim: str | None = None
) -> CSources:
    """Render ``P.h`` and ``P.c`` for the model, with trim point and A, B as constants, and
    ``P_batch.h``, ``P_batch.c``, the batches on top of them.

    ``trim`` and ``lin`` are None for a vehicle that cannot hover; ``no_trim`` says why, and the
    header says so in place of the ``P_trim_*`` constants.
    """
    if (trim is None) != (lin is None) or (trim is None) == (no_trim is None):
        raise ValueError("generate_c needs trim and lin, or neither and the reason (no_trim)")
    model = functions.model
    params = model.params
    options = codegen_options(params)
    P, M = options.prefix.lower(), options.prefix.upper()
    real = options.real
    nx, nu = model.nx, model.nu
    fp = parametric_functions(functions)
    nv = fp.input_stage.nnz_out(0)
    stage_signals = model.stage if model.stage else model.inputs
    states = [f"{M}_STATE_{macro_name(s.name)}" for s in model.states]
    inputs = [f"{M}_INPUT_{macro_name(s.name)}" for s in model.inputs]
    stage = [f"{M}_V_{macro_name(s.name)}" for s in stage_signals]
    c_names = c_parameter_names(q.name for q in model.parameters)
    p_arg = CParameters(
        tuple(parameter_constant(P, c_names[q.name]) for q in model.parameters),
        tuple(q.name for q in model.parameters),
    )
    x_arg = CArray("x", states.__getitem__)
    u_arg = CArray("u", inputs.__getitem__)
    v_in = CArray("v", stage.__getitem__)

    def per_second(k: int) -> str:
        s = model.states[k]
        unit = s.unit[:-2] + "/s^2" if s.unit.endswith("/s") else s.unit + "/s"
        return f"d({s.name})/dt [{unit}]"

    input_body_outputs = [
        CArray(
            "v",
            stage.__getitem__,
            "v: " + ", ".join(s.name for s in stage_signals),
            lambda k: f"{stage_signals[k].name} [{stage_signals[k].unit}]",
        )
    ]
    state_body_outputs = [CArray("xdot", states.__getitem__, "xdot: the time derivative of each state", per_second)]
    input_body = emit_body(fp.input_stage, [u_arg, p_arg], input_body_outputs, real)
    state_body = emit_body(fp.state_stage, [x_arg, v_in, p_arg], state_body_outputs, real)

    def jacobian_output(name: str, k: int, cols: list[str], n_cols: str, wrt: str) -> CArray:
        rows_, cols_ = fp.jacobian.sparsity_out(k).get_triplet()
        what = f"{name} = d xdot / d {wrt}, row-major: zeroed, then its {len(rows_)} structural nonzeros"
        return CArray(name, lambda j: f"({states[rows_[j]]} * {n_cols}) + {cols[cols_[j]]}", what)

    jac_outputs = [jacobian_output("A", 0, states, f"{M}_NX", "x"), jacobian_output("B", 1, inputs, f"{M}_NU", "u")]
    jac_body = emit_body(fp.jacobian, [x_arg, u_arg, p_arg], jac_outputs, real)
    # The _p forms: the same graphs, each parameter read from the caller's P_params struct.
    p_field = CParameters(
        tuple(parameter_field(c_names[q.name]) for q in model.parameters), tuple(q.name for q in model.parameters), "p"
    )
    input_body_p = emit_body(fp.input_stage, [u_arg, p_field], input_body_outputs, real)
    state_body_p = emit_body(fp.state_stage, [x_arg, v_in, p_field], state_body_outputs, real)
    jac_body_p = emit_body(fp.jacobian, [x_arg, u_arg, p_field], jac_outputs, real)
    # By C name (c_parameter_names: QUADROTOR_PARAM_L_motor, the inductance, beside QUADROTOR_PARAM_l).
    params_macros = [f"{M}_PARAM_{c_names[q.name]}" for q in model.parameters]
    jp_rows, jp_cols = functions.jacobian_params.sparsity_out(0).get_triplet()
    jp_output = CArray(
        "dxdot_dp",
        lambda j: f"({states[jp_rows[j]]} * {M}_NP) + {params_macros[jp_cols[j]]}",
        f"dxdot_dp = d xdot / d p, row-major ({M}_NX x {M}_NP): zeroed, then its {len(jp_rows)} structural nonzeros",
    )
    jp_body = emit_body(functions.jacobian_params, [x_arg, u_arg, p_field], [jp_output], real)
    context = _common_context(model, params, P, M, real, nx, nu)
    context.update(_quaternion_bodies(functions, states, real))
    context["state_error"] = _state_error_body(model, states, M, real)
    context.update(
        input_stage_p=input_body_p,
        state_stage_p=state_body_p,
        jacobian_p=jac_body_p,
        jacobian_params=jp_body,
        nv=nv,
        stage=_layout("V", stage_signals),
        have_trim=trim is not None,
        parameters=[
            dict(
                c_name=parameter_constant(P, c_names[q.name]),
                literal=c_literal(q.value, real),
                name=q.name,
                unit=q.unit or "-",
                description=q.description,
                source=_parameter_source(params, q.name),
            )
            for q in model.parameters
        ],
        stage_what=(
            "the inputs themselves (voltage mode: the rotor speeds are states)"
            if not model.stage
            else "the mixer (paper eq. 7) and residual rotor speed (eq. 8)"
            if model.mode.has_input_stage
            else "the commanded rotor speeds Omega_full sqrt(f u^2 + (1 - f) u) (PX4's thrust model)"
        ),
        state_what="rigid body (eqs. 9-14)" + (" and motors" if model.mode.motor_in_model else ""),
        input_stage=input_body,
        state_stage=state_body,
        jacobian=jac_body,
        zero=c_literal(0.0, real),
        effectiveness=_array(params.effectiveness(), real, per_line=params.n_rotors),
        substeps=options.substeps,
        substeps_literal=c_literal(options.substeps, real),
        two=c_literal(2.0, real),
        six=c_literal(6.0, real),
    )
    if trim is not None:
        context.update(
            trim_x=_array(trim.x, real, per_line=nx),
            trim_u=_array(trim.u, real),
            trim_A=_array(lin.A, real, per_line=lin.A.shape[0]),
            trim_B=_array(lin.B, real, per_line=nu),
        )
    operations = public_operations(
        nx,
        options.substeps,
        input_body,
        state_body,
        jac_body,
        context["state_error"],
        jp_body,
        context.get("normalize_quaternion"),
        context.get("euler"),
    )
    header = _header(model, params, P, M, trim, lin, no_trim, operations)
    source = templates().get_template("source.c.j2").render(context)
    batch_header = templates().get_template("batch.h.j2").render(context)
    batch_source = templates().get_template("batch.c.j2").render(context)
    context.update(_soa_bodies(functions, fp, states, inputs, stage, c_names, M, real))
    context["ctype"] = "double" if real == "double" else "float"
    simd_header = templates().get_template("simd.h.j2").render(context)
    simd_source = templates().get_template("simd.c.j2").render(context)
    return CSources(
        f"{P}.h",
        header,
        f"{P}.c",
        source,
        f"{P}_batch.h",
        batch_header,
        f"{P}_batch.c",
        batch_source,
        f"{P}_simd.h",
        simd_header,
        f"{P}_simd.c",
        simd_source,
    )


# The functions of glibc's vector math library (libmvec, glibc 2.36) with a 4-lane AVX2 double
# variant (_ZGVdN4v_<name>, _ZGVdN4vv_<name>): a body's call of one of them is vectorised in
# P_simd.c.  sqrt, fabs, fmin, fmax, copysign, floor and ceil are instructions, not calls.
LIBMVEC_DOUBLE = frozenset(
    {"sin", "cos", "tan", "exp", "log", "pow", "asin", "acos", "atan", "atan2", "sinh", "cosh", "tanh", "hypot"}
)
# The libm functions of one argument among them (the template declares a(real) -> real).
_LIBMVEC_UNARY = LIBMVEC_DOUBLE - {"pow", "atan2", "hypot"}


def _soa_bodies(functions: ModelFunctions, fp: ParametricFunctions, states, inputs, stage, c_names, M, real) -> dict:
    """The bodies of P_simd.c's vector kernel: the input and state stages of the ``_p`` forms
    (the same SX graphs as P.c's, so the kernel follows every change of the model) and the
    quaternion's renormalisation, with every array read and written as row k, column j of an
    SoA block (``x[QUADROTOR_STATE_PHI][j]``), the parameters from the block's rows
    ``pp[QUADROTOR_PARAM_m][j]``.  The kernel is emitted for double builds only
    (``simd_kernel``); ``vector_math`` names the libmvec functions the bodies call."""
    model = functions.model
    lane = "j"
    p_soa = CParameters(
        tuple(f"pp[{M}_PARAM_{c_names[q.name]}][{lane}]" for q in model.parameters),
        tuple(q.name for q in model.parameters),
        "pp",
    )
    v_rows = [f"{M}_SIMD_V_{s[len(M) + 3 :]}" for s in stage]
    soa_input = emit_body(
        fp.input_stage,
        [CArray("u", inputs.__getitem__, lane=lane), p_soa],
        [CArray("v", v_rows.__getitem__, "v, per vehicle", lane=lane)],
        real,
        name_prefix="i",
    )
    soa_state = emit_body(
        fp.state_stage,
        [CArray("x", states.__getitem__, lane=lane), CArray("v", v_rows.__getitem__, lane=lane), p_soa],
        [CArray("xdot", states.__getitem__, "xdot, per vehicle", lane=lane)],
        real,
        name_prefix="s",
    )
    soa_input, soa_state = _reciprocal_divisions(soa_input, "i", real), _reciprocal_divisions(soa_state, "s", real)
    context = dict(
        soa_input=soa_input,
        soa_state=soa_state,
        soa_input_read=_constants_read(soa_input),
        soa_state_read=_constants_read(soa_state),
        simd_kernel=real == "double",
    )
    quaternion = list(model.state_indices(SignalKind.ATTITUDE_QUATERNION))
    calls = {name.removesuffix(" call") for body in (soa_input, soa_state) for name, _ in body.operations}
    if quaternion:
        norm_fn = _normalize_function(model, quaternion)
        soa_normalize = emit_body(
            norm_fn,
            [CArray("x", lambda k: states[quaternion[k]], lane=lane)],
            [CArray("q", lambda k: states[quaternion[k]], lane=lane)],
            real,
            name_prefix="n",
        )
        context["soa_normalize"] = soa_normalize
        calls |= {name.removesuffix(" call") for name, _ in soa_normalize.operations}
    two_argument = calls & (LIBMVEC_DOUBLE - _LIBMVEC_UNARY)
    if two_argument:
        raise QuadgenError(
            f"P_simd.c: the model calls {sorted(two_argument)}, whose two-argument vector variants "
            "the template does not declare yet"
        )
    context["vector_math"] = sorted(calls & _LIBMVEC_UNARY)
    return context


def _quaternion_bodies(functions: ModelFunctions, states: list[str], real: str) -> dict:
    """The quaternion form's renormalisation and P_euler bodies, emitted from the same SX as
    ``step`` (:func:`quadgen.codegen.functions.normalize_quaternion`) and ``euler_function``,
    so that the C's P_step stays bit-identical to CasADi's; empty in the Euler forms."""
    model = functions.model
    quaternion = list(model.state_indices(SignalKind.ATTITUDE_QUATERNION))
    if not quaternion:
        return dict(quaternion=[])
    norm_fn = _normalize_function(model, quaternion)
    q_arg = CArray("x", lambda k: states[quaternion[k]])
    norm_body = emit_body(
        norm_fn,
        [q_arg],
        [CArray("q", lambda k: states[quaternion[k]], "q / |q|: the quaternion entries of the state, renormalised")],
        real,
    )
    euler_body = emit_body(
        euler_function(model),
        [CArray("x", states.__getitem__)],
        [
            CArray(
                "eta",
                str,
                "eta = (phi, theta, psi) [rad], ZYX angles read off R(q)",
                lambda k: ("phi", "theta", "psi")[k] + " [rad]",
            )
        ],
        real,
    )
    return dict(quaternion=[states[i] for i in quaternion], normalize_quaternion=norm_body, euler=euler_body)


def _reciprocal_divisions(body: Body, name_prefix: str, real: str) -> Body:
    """``body`` with every division of a value by a parameter or a parameter-only constant,
    ``t / p->m``, made a product with that divisor's reciprocal, ``t * c``, ``c = 1 / m`` a new
    constant: the SIMD kernel computes its constants once per block, and a vector division costs
    several multiplications.  Rounded twice (the reciprocal, the product) instead of once: within
    an ulp of the quotient, inside the SIMD path's tolerance (it is not bit-identical anyway)."""
    invariant = {c.name for c in body.constants}
    constants = list(body.constants)
    reciprocal: dict[str, str] = {}
    temporaries = []
    divisions = 0
    for t in body.temporaries:
        quotient = re.fullmatch(r"(\S+) / (\S+)", t.expr)
        divisor = quotient.group(2) if quotient else None
        if divisor is not None and (divisor in invariant or divisor.startswith("pp[")):
            if divisor not in reciprocal:
                reciprocal[divisor] = f"{name_prefix}c{len(constants) + 1}"
                what = divisor if divisor in invariant else re.sub(r"pp\[\w+_PARAM_(\w+)\]\[j\]", r"\1", divisor)
                constants.append(Statement(reciprocal[divisor], f"{c_literal(1.0, real)} / {divisor}", f"1/({what})"))
            t = Statement(t.name, f"{quotient.group(1)} * {reciprocal[divisor]}", t.comment)
            divisions += 1
        temporaries.append(t)
    counts = dict(body.operations)
    if divisions:
        counts["division"] -= divisions
        counts["multiplication"] = counts.get("multiplication", 0) + divisions
    parameter_counts = dict(body.parameter_operations)
    if reciprocal:
        parameter_counts["division"] = parameter_counts.get("division", 0) + len(reciprocal)
    return dataclasses.replace(
        body,
        constants=tuple(constants),
        temporaries=tuple(temporaries),
        operations=tuple(sorted((k, v) for k, v in counts.items() if v)),
        parameter_operations=tuple(sorted(parameter_counts.items())),
    )


def _constants_read(body: Body) -> list[tuple[int, object]]:
    """(row, statement) of each constant of ``body`` that its temporaries or stores read: the
    rows of the SoA kernel's constant table a stage loads (the others only feed other constants,
    which the table holds already)."""
    text = " ".join([s.expr for s in body.temporaries] + [s.expr for b in body.outputs for s in b.stores])
    read = set(re.findall(r"\b[a-z]*c\d+\b", text))
    return [(k, c) for k, c in enumerate(body.constants) if c.name in read]


def _normalize_function(model, quaternion: list[int]) -> ca.Function:
    """q -> q / |q| on the quaternion entries (state indices ``quaternion``), from the SX of
    ``step`` (:func:`quadgen.codegen.functions.normalize_quaternion`)."""
    x = ca.SX.sym("x", model.nx)
    q_in = ca.SX.sym("q", 4)
    full = ca.vertcat(*[q_in[quaternion.index(i)] if i in quaternion else x[i] for i in range(model.nx)])
    normed = normalize_quaternion(full, quaternion)
    return ca.Function("normalize_quaternion", [q_in], [ca.vertcat(*[normed[i] for i in quaternion])])


def _input_limits_text(model) -> str:
    """The inputs' box limits for the header's comment ("u_1 .. u_4 in [0, 1]"), or "" where the
    mode has none (the wrench modes: their limits are the rotors' polytope)."""
    limits = model.mode.actuator_limits(model.params)
    if limits is None:
        return ""
    names = [s.name for s in model.inputs]
    unit = model.inputs[0].unit
    lows, highs = set(limits.u_min), set(limits.u_max)
    span = f"{names[0]} .. {names[-1]}" if len(names) > 1 else names[0]
    unit_text = "" if unit in ("", "1") else f" {unit}"
    if len(lows) == 1 and len(highs) == 1:
        return f"{span} in [{lows.pop():.6g}, {highs.pop():.6g}]{unit_text}"
    return f"{span} each in [u_min, u_max]{unit_text}, model.json's actuator_limits"


def _state_error_body(model, states: list[str], M: str, real: str):
    """P_state_error's body, emitted from :func:`quadgen.codegen.linearize.state_error_function`
    (the function the Python studies and Monte Carlo's CasADi rollout call)."""
    errors = error_states(model)
    quaternion_form = len(errors) != model.nx
    element = [f"{M}_ERR_STATE_{macro_name(name)}" if quaternion_form else states[i] for name, _, i in errors]
    return emit_body(
        state_error_function(model),
        [CArray("x", states.__getitem__), CArray("x_ref", states.__getitem__)],
        [
            CArray(
                "e",
                element.__getitem__,
                "e = x (-) x_ref: the error state",
                lambda k: f"{errors[k][0]} [{errors[k][1]}]",
            )
        ],
        real,
    )


def _common_context(model, params, P, M, real, nx, nu) -> dict:
    errors = error_states(model)
    c_names = c_parameter_names(q.name for q in model.parameters)
    model_parameters = [
        dict(
            name=q.name,
            c_name=c_names[q.name],
            renamed=c_names[q.name] != q.name,
            source=_parameter_source(params, q.name),
            macro=macro_name(q.name),
            unit=q.unit or "-",
            description=q.description,
            literal=c_literal(q.value, real),
            value=repr(q.value),
        )
        for q in model.parameters
    ]
    return dict(
        P=P,
        M=M,
        rt=f"{P}_real",
        params=params,
        o=params.options,
        nx=nx,
        nu=nu,
        ne=len(errors),
        quaternion_form=len(errors) != nx,
        error_states=[dict(macro=macro_name(n), name=n, unit=u, index=k) for k, (n, u, _) in enumerate(errors)],
        np_=len(model.parameters),
        model_parameters=model_parameters,
        param_rules=parameter_checks(model, real)[0],
        triangle=parameter_checks(model, real)[1],
        tensor=inertia_products(model, c_literal(0.0, real)),
    )


def _fastest_mode(lin: LinearModel) -> complex:
    """The eigenvalue of A whose RK4 limit is lin.max_stable_dt (eigenvalues near 0 are 0 already)."""
    limits = [rk4_max_stable_dt(np.array([lam]), 0.0) for lam in lin.eigenvalues]
    return complex(lin.eigenvalues[int(np.argmin(limits))])


def _step_limit(params, lin) -> dict | None:
    """P_MAX_STABLE_DT: per call of P_step, P_SUBSTEPS x linearize's per-sub-step limit (None: no limit)."""
    if lin is None or not np.isfinite(lin.max_stable_dt):
        return None
    lam = _fastest_mode(lin)
    shown = f"{lam.real:.6g}" + (f" {'+-'[lam.imag < 0]} {abs(lam.imag):.6g}i" if lam.imag else "")
    options = codegen_options(params)
    return dict(
        per_substep=repr(lin.max_stable_dt),
        mode=shown,
        per_call=c_literal(options.substeps * lin.max_stable_dt, options.real),
    )


def _rotor_rows(params) -> list[dict]:
    real = codegen_options(params).real
    rows = []
    for r, own in zip(params.geometry, params.rotor_coefficients):
        (x, y, z), (ax, ay, az) = r.position, r.axis
        rows.append(
            dict(
                index=r.index,
                x=repr(x),
                y=repr(y),
                z=repr(z),
                axis=f"({ax!r}, {ay!r}, {az!r})",
                spin=f"{r.spin:+d}",
                sense="counter-clockwise" if r.spin > 0 else "clockwise",
                x_c=c_literal(x, real),
                y_c=c_literal(y, real),
                z_c=c_literal(z, real),
                ax_c=c_literal(ax, real),
                ay_c=c_literal(ay, real),
                az_c=c_literal(az, real),
                b_c=c_literal(own.b, real),
                d_c=c_literal(own.d, real),
                j_c=c_literal(own.J_rot, real),
                omega_max_c=c_literal(steady_speed(params, params["V_nom"], r.index), real),
            )
        )
    return rows


def _total(*terms: tuple[dict | tuple, int]) -> dict[str, int]:
    total: dict[str, int] = {}
    for counts, times in terms:
        for name, n in dict(counts).items():
            total[name] = total.get(name, 0) + times * n
    return {k: v for k, v in total.items() if v}


def public_operations(
    nx: int,
    substeps: int,
    input_stage: Body,
    state_stage: Body,
    jacobian: Body,
    state_error: Body,
    jacobian_params: Body,
    normalize: Body | None = None,
    euler: Body | None = None,
) -> dict[str, str]:
    """The operation count of each public function of the header, from its bodies' counts
    (:attr:`Body.operations`, the built-in forms, whose parameter-only operations the compiler
    folds): dynamics is the input stage and the state stage; step the input stage once and per
    sub-step four state stages, RK4's own sums (per state, 3 for the stage points and 4 for the
    update: 7 additions and 6 multiplications) and the quaternion's renormalisation, with the
    divisions of h / 2, h / 6 (and dt / P_SUBSTEPS); jacobian_params, a ``_p`` form, adds its
    parameter-only operations."""
    rk4 = {"addition": 7 * nx * substeps, "multiplication": 6 * nx * substeps, "division": 2 + (substeps > 1)}
    step = [(input_stage.operations, 1), (state_stage.operations, 4 * substeps), (rk4, 1)]
    if normalize is not None:
        step.append((normalize.operations, substeps))
    counts = dict(
        dynamics=_total((input_stage.operations, 1), (state_stage.operations, 1)),
        step=_total(*step),
        jacobian=_total((jacobian.operations, 1)),
        state_error=_total((state_error.operations, 1)),
        jacobian_params=_total((jacobian_params.operations, 1), (jacobian_params.parameter_operations, 1)),
    )
    if euler is not None:
        counts["euler"] = _total((euler.operations, 1))
    return {name: count_text(c) or "none" for name, c in counts.items()}


def _header(model, params, P, M, trim, lin, no_trim, operations: dict[str, str]) -> str:
    real = codegen_options(params).real
    context = _common_context(model, params, P, M, real, model.nx, model.nu)
    context["operations"] = operations
    w = min(steady_speed(params, params["V_nom"], r.index) for r in params.geometry)
    context.update(
        n_file_parameters=sum(spec.key in params.values for spec in NUMERIC_PARAMETERS),
        generator_version=installed_version(),
        ctype="double" if real == "double" else "float",
        states=_layout("STATE", model.states),
        inputs=_layout("INPUT", model.inputs),
        error_codes=ERROR_CODES,
        omega_max_rpm=f"{w * 60 / (2 * np.pi):.6g}",
        v_nom=c_literal(params["V_nom"], real),
        omega_max=c_literal(w, real),
        rotors=_rotor_rows(params),
        uniform_rotors=params.has_uniform_rotors,
        b_c=c_literal(params.b, real),
        d_c=c_literal(params.d, real),
        effectiveness_rank=effectiveness_rank(params.effectiveness()),
        drive=model.mode.rotor_drive,
        input_limits=_input_limits_text(model),
        have_trim=trim is not None,
        step_limit=_step_limit(params, lin),
        no_trim=no_trim,
    )
    return templates().get_template("header.h.j2").render(context)
