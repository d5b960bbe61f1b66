"""An FMI 2.0 FMU (Model Exchange and Co-Simulation) built from the generated C.

The archive holds ``modelDescription.xml`` (its content computed here, a :class:`ModelDescription`,
laid out by the template ``codegen/templates/fmu/modelDescription.xml.j2``),
``binaries/linux64/P.so`` compiled here with the strict warning flags of
:mod:`quadgen.codegen.c_runtime`, and ``sources/``: the generated
``P.h``/``P.c``, the FMI wrapper (``codegen/templates/fmu/fmi2_wrapper.c.j2``) and FMI's standard
headers, copied from the installed FMPy package, so that other platforms can compile it.

Model Exchange exposes f = ``P_dynamics_p``; Co-Simulation steps with ``P_step_p`` (RK4) in
ceil(h / ``P_MAX_STABLE_DT``) equal sub-steps per communication step h where the header defines
that limit, else one.  Every model parameter (``model.parameters``, the fields of ``P_params``)
is a ``variability="tunable"`` parameter: each instance holds its own ``P_params``, starting at
``P_params_default``; the set is checked by ``P_params_check`` when initialization ends and by
every evaluation.  The sub-step limit is the header's, at the default parameters.

The same parameters give the same bytes: sorted zip entries with a fixed timestamp, a GUID from
the sha256 of the sources, no timestamps in the XML.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import os
import subprocess
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import sympy as sp

from quadgen.codegen.c_code import c_parameter_names, macro_name, templates
from quadgen.codegen.c_emitter import c_literal
from quadgen.codegen.c_runtime import LIBRARY_FLAGS, WARNING_FLAGS, c_compiler
from quadgen.codegen.functions import ModelFunctions
from quadgen.codegen.options import codegen_options
from quadgen.codegen.pipeline import generate
from quadgen.model.errors import QuadgenError
from quadgen.model.extras import installed_version, require
from quadgen.model.parameters import Parameters
from quadgen.model.quadrotor import translational_lift_along_z
from quadgen.model.signals import SignalKind

FMI_VERSIONS = ("2",)
KINDS = ("me", "cs", "both")
FMI2_HEADERS = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")
WRAPPER = "fmi2_wrapper.c"
PLATFORM = "linux64"
ZIP_DATE = (1980, 1, 1, 0, 0, 0)  # the earliest zip timestamp: fixed, so the bytes repeat
DEFAULT_STOP_TIME = 16.0  # [s] the length of the paper's section IV studies
DEFAULT_STEP = 1e-3  # [s] communication step of the default experiment

# FMI's BaseUnit attributes (kg, m, s, A, K, mol, cd, rad), by the name of pint's root unit.
_FMI_BASE = {
    "gram": "kg",
    "meter": "m",
    "second": "s",
    "ampere": "A",
    "kelvin": "K",
    "mole": "mol",
    "candela": "cd",
    "radian": "rad",
}


def base_units(unit: str) -> dict[str, int]:
    """SI base-unit exponents of ``unit`` ("N*m/A", "kg*m^2", "N/(m/s)^2"), e.g. {"kg": 1, "m": 2}:
    the dimensionality pint gives its root units (the radian kept, as FMI has it).

    Raises QuadgenError naming a unit pint does not read, or one that is not SI (a factor other
    than 1 on its base units).
    """
    from quadgen.model.parameters import unit_registry

    if unit in ("", "1"):
        return {}
    try:
        factor, root = unit_registry().get_root_units(unit)
    except Exception:
        raise QuadgenError(f"FMU export: unit '{unit}' is not a unit pint reads") from None
    exps = {_FMI_BASE[name]: int(power) for name, power in dict(root._units).items() if name in _FMI_BASE}
    others = [name for name in dict(root._units) if name not in _FMI_BASE]
    # pint's root of the kilogram is the gram: an SI unit has the factor 1000^(its kg power)
    if others or not math.isclose(factor, 1000.0 ** exps.get("kg", 0), rel_tol=1e-12):
        raise QuadgenError(f"FMU export: unit '{unit}' is not an SI unit of FMI's base units")
    return {b: exps[b] for b in _FMI_BASE.values() if exps.get(b)}  # in FMI's attribute order


def per_second(unit: str) -> str:
    """The unit of a time derivative: "m" -> "m/s", "m/s" -> "m/s^2"."""
    if "/" not in unit:
        return f"{unit}/s"
    if unit.endswith("/s"):
        return f"{unit}^2"
    raise QuadgenError(f"FMU export: no name for the time derivative of unit '{unit}'")


@dataclass(frozen=True)
class FmuResult:
    """The written FMU: path, GUID, model identifier and sizes."""

    path: Path
    guid: str
    model_identifier: str
    n_states: int
    n_inputs: int
    n_parameters: int
    substep_limit: float | None  # P_MAX_STABLE_DT [s], None where the header does not define it
    no_trim: str | None  # why the vehicle has no hover trim (inputs and states then start at 0)


def fmi2_header_folder() -> Path:
    """The folder of FMI 2.0's standard headers inside the installed FMPy package."""
    fmpy = require("fmpy", "export fmu")  # FMPy ships FMI 2.0's standard headers
    folder = Path(fmpy.__file__).parent / "c-code"
    missing = [h for h in FMI2_HEADERS if not (folder / h).is_file()]
    if missing:
        raise QuadgenError(f"FMU export: {folder} lacks " + ", ".join(missing) + " (FMPy >= 0.3.20 ships them)")
    return folder


def _c_name(symbol_text: str) -> sp.Symbol:
    return sp.Symbol(symbol_text)


def thrust_expression(functions: ModelFunctions) -> sp.Expr:
    """Total rotor thrust along z_B, T [N]: the mixer's T where the inputs pass a mixer (force_z
    for tilted rotors), else sum_i b_i Omega_i^2 a_i,z (sum_i b_i Omega_i^2 for rotors along z_B);
    plus the translational lift where the model has it (as the trim's rotor thrusts do)."""
    model = functions.model
    lift = translational_lift_along_z(model)
    if model.mode.has_input_stage:  # not a motor command's stage, which is its commanded speeds
        names = [s.name for s in model.stage]
        return model.stage_exprs[names.index("T" if "T" in names else "force_z")] + lift
    row = model.airframe.mixer[0, :] if model.airframe.axial else model.airframe.wrench_matrix[2, :]
    return sp.Add(*[row[i] * w**2 for i, w in enumerate(model.rotor_speeds)]) + lift


def _c_substitutions(model, M: str) -> dict:
    """SymPy symbols of x, u and p -> their C names in the wrapper (x[P_STATE_*], u[P_INPUT_*], FMU_P_*)."""
    subs = {}
    for i, s in enumerate(model.states):
        subs[model.x[i]] = _c_name(f"x[{M}_STATE_{macro_name(s.name)}]")
    for i, s in enumerate(model.inputs):
        subs[model.u[i]] = _c_name(f"u[{M}_INPUT_{macro_name(s.name)}]")
    c_names = c_parameter_names(q.name for q in model.parameters)
    for q in model.parameters:
        subs[q.symbol] = _c_name(f"FMU_P_{c_names[q.name]}")
    return subs


def _thrust_c(functions: ModelFunctions, expr: sp.Expr, M: str, param_index: dict[str, int]) -> tuple[str, str, list]:
    model = functions.model
    subs = _c_substitutions(model, M)
    used = sorted((q for q in model.parameters if q.symbol in expr.free_symbols), key=lambda q: q.name)
    text = sp.ccode(expr.xreplace(subs), standard="c99")
    c_names = c_parameter_names(q.name for q in model.parameters)
    return (
        text,
        str(expr),
        [dict(name=q.name, c_name=c_names[q.name], unit=q.unit, index=param_index[q.name]) for q in used],
    )


def _output_gradients(functions: ModelFunctions, thrust: sp.Expr, M: str) -> tuple[list[dict], list[dict]]:
    """The non-zero partial derivatives of the FMU's computed outputs, for
    fmi2GetDirectionalDerivative: of the thrust T by each state and input, and (quaternion form)
    of phi, theta, psi by q; each ``dict(kind, index, c)`` with ``kind`` "x", "u" or "p" and its index,
    ``c`` the C expression (SymPy's derivative, in the wrapper's names)."""
    from quadgen.model.frames import quaternion_to_euler

    model = functions.model
    subs = _c_substitutions(model, M)
    rows = []
    for kind, symbols in (("x", model.x), ("u", model.u), ("p", [q.symbol for q in model.parameters])):
        for j, symbol in enumerate(symbols):
            derivative = sp.diff(thrust, symbol)
            if derivative != 0:
                rows.append(dict(kind=kind, index=j, c=sp.ccode(derivative.xreplace(subs), standard="c99")))
    euler = []
    quaternion = model.state_indices(SignalKind.ATTITUDE_QUATERNION)
    if quaternion:
        q = [model.x[i] for i in quaternion]
        for k, angle in enumerate(quaternion_to_euler(q)):
            for i, qi in zip(quaternion, q):
                derivative = sp.diff(angle, qi)
                if derivative != 0:
                    euler.append(dict(row=k, index=i, c=sp.ccode(derivative.xreplace(subs), standard="c99")))
    return rows, euler


def _dependencies(row: np.ndarray, offset: int) -> list[int]:
    return [offset + j for j in np.flatnonzero(row)]


def _structure(functions: ModelFunctions) -> tuple[np.ndarray, np.ndarray]:
    """Structural nonzeros of A = d xdot/d x and B = d xdot/d u (CasADi's Jacobian sparsity)."""
    jac = functions.jacobian
    return (np.array(jac.sparsity_out(0)) != 0, np.array(jac.sparsity_out(1)) != 0)


# --- modelDescription.xml (FMI 2.0, chapter 2.2 "FMU Description Schema") --------------------------
# The data is computed here, in the dataclasses below; the template
# codegen/templates/fmu/modelDescription.xml.j2 lays it out, XML-escaping every value.
MODEL_DESCRIPTION_TEMPLATE = "modelDescription.xml.j2"
# The categories fmi2SetDebugLogging accepts (the wrapper logs its errors as logStatusError).
LOG_CATEGORIES = (("logStatusError", "errors at the FMI boundary"), ("logAll", "every message"))
# The capability flags of both interfaces, after modelIdentifier (ModelExchange has these alone).
_CAPABILITIES = (
    ("canNotUseMemoryManagementFunctions", "false"),
    ("canGetAndSetFMUstate", "false"),
    ("canSerializeFMUstate", "false"),
    ("providesDirectionalDerivative", "true"),
)
_CO_SIMULATION_CAPABILITIES = (
    ("canHandleVariableCommunicationStepSize", "true"),
    ("canInterpolateInputs", "false"),
    ("maxOutputDerivativeOrder", "0"),
    ("canRunAsynchronuously", "false"),  # the spec's spelling
    *_CAPABILITIES,
)


@dataclass(frozen=True)
class ScalarVariable:
    """A ``<ScalarVariable>`` of ``<ModelVariables>`` with its ``<Real>`` element (the spec's
    "Definition of Model Variables"); None leaves an attribute out."""

    name: str
    value_reference: int  # its position in ModelVariables from 0; its index there is this + 1
    description: str
    causality: str  # "output", "local" (a derivative), "input" or "parameter"
    variability: str  # "continuous" or "tunable"
    initial: str | None  # "exact" or "calculated"; None for the inputs, which the spec gives none
    unit: str  # a <Unit> of UnitDefinitions
    start: str | None = None  # repr(float): the shortest text that reads back as the same double
    derivative: int | None = None  # der(x): the index of the state x


@dataclass(frozen=True)
class Unknown:
    """An ``<Unknown>`` of ``<ModelStructure>`` (the spec's "Definition of the Model Structure"):
    a variable's index and the indices of the knowns it depends on.  An empty ``dependencies``
    is written as such (it depends on none); a missing attribute would mean on all."""

    index: int
    dependencies: tuple[int, ...]


@dataclass(frozen=True)
class UnitDefinition:
    """A ``<Unit>`` of ``<UnitDefinitions>`` (the spec's "Definition of Units"): its name and its
    ``<BaseUnit>`` exponents, in FMI's attribute order, the zero ones left out (:func:`base_units`)."""

    name: str
    base: tuple[tuple[str, int], ...]


@dataclass(frozen=True)
class Interface:
    """``<ModelExchange>`` or ``<CoSimulation>``: the element's name, its attributes in order
    (modelIdentifier and the capability flags) and its ``<SourceFiles>``."""

    element: str
    attributes: tuple[tuple[str, str], ...]
    source_files: tuple[str, ...]


@dataclass(frozen=True)
class ModelDescription:
    """Everything ``modelDescription.xml`` holds, in the order of its elements; the GUID is
    empty until :func:`export_fmu` derives it from the sources (this text among them)."""

    model_name: str
    guid: str
    description: str
    generation_tool: str
    interfaces: tuple[Interface, ...]
    units: tuple[UnitDefinition, ...]
    log_categories: tuple[tuple[str, str], ...]
    default_experiment: tuple[tuple[str, str], ...]  # startTime, stopTime, stepSize [s] as text
    variables: tuple[ScalarVariable, ...]
    outputs: tuple[Unknown, ...]
    derivatives: tuple[Unknown, ...]
    initial_unknowns: tuple[Unknown, ...]
    variable_naming_convention: str = "flat"
    number_of_event_indicators: int = 0


def _model_description(functions, trim, no_trim, kind, identifier, thrust_symbols, source) -> ModelDescription:
    """The content of ``modelDescription.xml`` for the model of ``functions``, GUID empty.

    ModelVariables, in value-reference order: the states (outputs, starting at the hover trim,
    or at rest and level without one), their derivatives ``der(x)``, the inputs (at the trim's),
    the total thrust T, every model parameter (tunable, at its value) and, in the quaternion form,
    the Euler angles phi, theta, psi of q.  ModelStructure's dependencies are CasADi's Jacobian
    sparsity, and ``thrust_symbols`` (the free symbols of :func:`thrust_expression`) the thrust's.
    """
    model = functions.model
    nx, nu = model.nx, model.nu
    A, B = _structure(functions)
    # Without a trim: level at rest at the origin (q = (1, 0, 0, 0) in the quaternion form).
    x0 = model.with_attitude(np.zeros(nx), 0.0, 0.0, 0.0) if trim is None else np.asarray(trim.x, dtype=float)
    u0 = np.zeros(nu) if trim is None else np.asarray(trim.u, dtype=float)
    idx_state = lambda i: 1 + i  # noqa: E731 - ScalarVariable indices are 1-based, vr + 1
    idx_der = lambda i: 1 + nx + i  # noqa: E731
    idx_input = lambda k: 1 + 2 * nx + k  # noqa: E731
    variables: list[ScalarVariable] = []
    units: dict[str, dict[str, int]] = {}

    def add(name, description, causality, variability, initial, unit, start=None, derivative=None) -> int:
        """Append the next variable (value reference = their count); its index."""
        units.setdefault(unit, base_units(unit))
        text = None if start is None else repr(float(start))
        variables.append(
            ScalarVariable(name, len(variables), description, causality, variability, initial, unit, text, derivative)
        )
        return len(variables)

    tunable = "a runtime parameter of the generated C (P_params), tunable"
    start_note = (
        "at the hover trim (P_trim_x/_u)" if trim is not None else f"0: the vehicle has no hover trim ({no_trim})"
    )
    for s, v in zip(model.states, x0):
        add(s.name, f"{s.description} [{s.unit}]; starts {start_note}", "output", "continuous", "exact", s.unit, v)
    for i, s in enumerate(model.states):
        u = per_second(s.unit)
        description = f"time derivative of {s.name} [{u}], P_dynamics"
        add(f"der({s.name})", description, "local", "continuous", "calculated", u, derivative=idx_state(i))
    for s, v in zip(model.inputs, u0):
        add(s.name, f"{s.description} [{s.unit}]; start {start_note}", "input", "continuous", None, s.unit, v)
    description = "total rotor thrust along z_B [N], translational lift included"
    idx_thrust = add("T", description, "output", "continuous", "calculated", "N")
    idx_param = idx_thrust + 1  # the first parameter's
    for q in model.parameters:
        add(q.name, f"{q.description} [{q.unit}]; {tunable}", "parameter", "tunable", "exact", q.unit, q.value)
    euler_indices = []
    if _has_quaternion(model):  # the ZYX angles of q, for people to read (docs/conventions.md "The quaternion form")
        for name, what in zip(("phi", "theta", "psi"), ("roll", "pitch", "yaw")):
            description = f"ZYX {what} angle of the attitude quaternion [rad], P_euler"
            euler_indices.append(add(name, description, "output", "continuous", "calculated", "rad"))

    def unknown(index: int, deps) -> Unknown:
        return Unknown(int(index), tuple(int(d) for d in deps))

    thrust_deps = [idx_state(i) for i in range(nx) if model.x[i] in thrust_symbols]
    thrust_deps += [idx_input(k) for k in range(nu) if model.u[k] in thrust_symbols]
    q_deps = [idx_state(i) for i in model.state_indices(SignalKind.ATTITUDE_QUATERNION)]
    der_deps = [_dependencies(A[i], 1) + _dependencies(B[i], idx_input(0)) for i in range(nx)]
    euler = [unknown(index, q_deps) for index in euler_indices]
    outputs = [unknown(idx_state(i), [idx_state(i)]) for i in range(nx)] + [unknown(idx_thrust, thrust_deps), *euler]
    derivatives = [unknown(idx_der(i), der_deps[i]) for i in range(nx)]
    # At initialization the parameters (initial="exact") are knowns too: the derivatives depend on
    # those with a structural non-zero in d xdot/dp, the thrust on those in its expression.
    P = np.array(functions.jacobian_params.sparsity_out(0)) != 0
    thrust_params = [idx_param + k for k, q in enumerate(model.parameters) if q.symbol in thrust_symbols]
    initial = [unknown(idx_der(i), der_deps[i] + _dependencies(P[i], idx_param)) for i in range(nx)]
    initial += [unknown(idx_thrust, thrust_deps + thrust_params), *euler]

    files = (f"{identifier}.c", WRAPPER)
    interfaces = []
    if kind in ("me", "both"):
        interfaces.append(Interface("ModelExchange", (("modelIdentifier", identifier), *_CAPABILITIES), files))
    if kind in ("cs", "both"):
        attributes = (("modelIdentifier", identifier), *_CO_SIMULATION_CAPABILITIES)
        interfaces.append(Interface("CoSimulation", attributes, files))
    return ModelDescription(
        model_name=identifier,
        guid="",
        description=(
            f"Quadrotor plant model of Idrissi & Annaz from {source}, "
            f"{model.params.options.text()}; model parameters tunable (P_params)"
        ),
        generation_tool=f"quadgen {installed_version()}",
        interfaces=tuple(interfaces),
        units=tuple(UnitDefinition(name, tuple(units[name].items())) for name in sorted(units)),
        log_categories=LOG_CATEGORIES,
        default_experiment=(
            ("startTime", "0.0"),
            ("stopTime", repr(DEFAULT_STOP_TIME)),
            ("stepSize", repr(DEFAULT_STEP)),
        ),
        variables=tuple(variables),
        outputs=tuple(outputs),
        derivatives=tuple(derivatives),
        initial_unknowns=tuple(initial),
    )


def render_model_description(description: ModelDescription) -> str:
    """The text of ``modelDescription.xml``: ``description`` through the template (autoescaped)."""
    return templates("fmu", trim=False).get_template(MODEL_DESCRIPTION_TEMPLATE).render(md=description)


def _has_quaternion(model) -> bool:
    """The quaternion form: the FMU adds the outputs phi, theta, psi (P_euler of q)."""
    return bool(model.state_indices(SignalKind.ATTITUDE_QUATERNION))


def _level_start(model) -> str:
    """The C initialiser of the level state at rest (``model.with_attitude(0, 0, 0, 0)``), or ""
    where that is all zeros (the Euler forms)."""
    level = model.with_attitude(np.zeros(model.nx), 0.0, 0.0, 0.0)
    return (
        "" if not np.any(level) else ", ".join(c_literal(float(v), codegen_options(model.params).real) for v in level)
    )


def _guid(*texts: str) -> str:
    digest = hashlib.sha256()
    for t in texts:
        digest.update(t.encode())
        digest.update(b"\0")
    h = digest.hexdigest()
    return "{" + f"{h[:8]}-{h[8:12]}-{h[12:16]}-{h[16:20]}-{h[20:32]}" + "}"


def _compile(folder: Path, identifier: str) -> bytes:
    """Compile the C and the wrapper in ``folder`` into ``identifier.so``; its bytes."""
    cc = c_compiler()
    # LIBRARY_FLAGS as they are (-O3), not the host optimisation ($QUADGEN_HOST_OPT): the binary
    # ships in the FMU, whose bytes a parameter file fixes
    cmd = [cc, *WARNING_FLAGS, *LIBRARY_FLAGS, "-I.", f"{identifier}.c", WRAPPER, "-o", f"{identifier}.so", "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=folder)
    if proc.returncode != 0:
        first = (proc.stderr.strip().splitlines() or ["(no output)"])[0]
        raise QuadgenError(f"FMU export: compiling the FMU with {cc} failed: {first}")
    return (folder / f"{identifier}.so").read_bytes()


def _zip(path: Path, entries: dict[str, bytes]) -> None:
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as z:
        for name in sorted(entries):
            info = zipfile.ZipInfo(name, date_time=ZIP_DATE)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            z.writestr(info, entries[name])


def export_fmu(params: Parameters, out: Path, fmi: str = "2", kind: str = "both") -> FmuResult:
    """Write the FMU of ``params`` to ``out`` (a ``.fmu`` file, replaced atomically).

    Parameters
    ----------
    params : Parameters
        The vehicle; its C is that of ``quadgen build`` (hover trim at the origin, yaw 0).
    out : Path
        The ``.fmu`` to write; its folder is created if missing.
    fmi : str
        FMI version; only "2" (FMI 2.0) is implemented.
    kind : str
        "me" (Model Exchange), "cs" (Co-Simulation) or "both".
    """
    if fmi not in FMI_VERSIONS:
        raise QuadgenError(f"FMI version {fmi}: not supported; use " + " or ".join(FMI_VERSIONS))
    if kind not in KINDS:
        raise QuadgenError(f"FMU kind {kind}: not supported; use " + ", ".join(KINDS))
    headers = fmi2_header_folder()
    generated = generate(params)  # the pipeline of quadgen build: its C, trim and A, B
    functions, trim, no_trim, sources = generated.functions, generated.hover, generated.no_hover, generated.sources
    model = functions.model
    identifier = codegen_options(params).prefix
    P, M = identifier.lower(), identifier.upper()
    pindex = {q.name: k for k, q in enumerate(model.parameters)}
    c_names = c_parameter_names(pindex)  # the P_params fields (the C names of the parameters)
    thrust_expr = thrust_expression(functions)  # derived once: the C, its gradient, its dependencies
    thrust_c, thrust_text, thrust_params = _thrust_c(functions, thrust_expr, M, pindex)
    thrust_gradient, euler_gradient = _output_gradients(functions, thrust_expr, M)
    limit = None
    lin = generated.lin
    if lin is not None and math.isfinite(lin.max_stable_dt):
        limit = codegen_options(params).substeps * lin.max_stable_dt
    context = dict(
        wrapper_name=WRAPPER,
        P=P,
        M=M,
        nx=model.nx,
        nu=model.nu,
        source=params.provenance,
        parameters=[
            dict(
                name=q.name,
                c_name=c_names[q.name],
                unit=q.unit,
                description=q.description,
                literal=c_literal(float(q.value), "double"),
            )
            for q in model.parameters
        ],
        thrust_parameters=thrust_params,
        thrust_c=thrust_c,
        thrust_text=thrust_text,
        thrust_gradient=thrust_gradient,
        euler_gradient=euler_gradient,
        start_arrays=trim is None,
        no_trim=no_trim,
        euler_outputs=_has_quaternion(model),
        # The level state at rest as a C initialiser where it is not all zeros (the quaternion form).
        x_start_values=_level_start(model),
        x_start="fmu_x_start" if trim is None else f"{P}_trim_x",
        u_start="fmu_u_start" if trim is None else f"{P}_trim_u",
    )
    wrapper_template = templates("fmu", trim=False).get_template(f"{WRAPPER}.j2")
    md = _model_description(functions, trim, no_trim, kind, identifier, thrust_expr.free_symbols, params.provenance)
    unsigned = (
        sources.header,
        sources.source,
        wrapper_template.render(guid="", **context),
        render_model_description(md),
    )
    guid = _guid(*unsigned)
    wrapper = wrapper_template.render(guid=guid, **context)
    description = render_model_description(dataclasses.replace(md, guid=guid))

    out = Path(out)
    entries: dict[str, bytes] = {"modelDescription.xml": description.encode()}
    with tempfile.TemporaryDirectory(prefix="quadgen-fmu-") as tmp:
        folder = Path(tmp)
        # The plant only (P.h, P.c): the wrapper calls no batch function, so P_batch.c stays out.
        files = {**sources.plant, WRAPPER: wrapper}
        for h in FMI2_HEADERS:
            files[h] = (headers / h).read_text()
        for name, text in files.items():
            (folder / name).write_text(text)
            entries[f"sources/{name}"] = text.encode()
        entries[f"binaries/{PLATFORM}/{identifier}.so"] = _compile(folder, identifier)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        fd, staging = tempfile.mkstemp(prefix=f".{out.name}.", dir=out.parent)
        os.close(fd)
        try:
            _zip(Path(staging), entries)
            os.chmod(staging, 0o644)  # mkstemp makes it 0600; the FMU is an output like the others
            os.replace(staging, out)
        except BaseException:
            Path(staging).unlink(missing_ok=True)
            raise
    except OSError as exc:
        raise QuadgenError(f"FMU file {out}: {exc.strerror or exc}") from None
    return FmuResult(out, guid, identifier, model.nx, model.nu, len(model.parameters), limit, no_trim)
