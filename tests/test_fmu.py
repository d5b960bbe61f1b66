"""`quadgen export fmu`: the FMI 2.0 FMU of the generated C, checked with FMPy.

References: the closed form of the paper's 19.8 N study (helpers.z16_of_the_paper), the
generated C itself through CModel (bit for bit in Co-Simulation), CasADi's Jacobian evaluated
at random points (the declared dependencies), and FMPy's own checker of modelDescription.xml.
"""

import ctypes
import math
import subprocess
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Model,
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    fmi2Real,
)
from fmpy.validation import validate_fmu

from helpers import first_fast, z16_of_the_paper
from quadgen.codegen.c_runtime import c_compiler
from quadgen.codegen.compiled import compile_model
from quadgen.codegen.fmu import (
    FMI2_HEADERS,
    ModelDescription,
    ScalarVariable,
    UnitDefinition,
    Unknown,
    base_units,
    export_fmu,
    fmi2_header_folder,
    per_second,
    render_model_description,
)
from quadgen.codegen.functions import build_functions, euler_function
from quadgen.codegen.trim import solve_hover
from quadgen.model import build_model, load_parameters
from quadgen.model.errors import QuadgenError
from quadgen.model.presets import preset_path
from quadgen.model.signals import SignalKind
from quadgen.sims.cli import main

FMI2_ERROR = 3
EULER_OUTPUTS = ("phi", "theta", "psi")  # outputs of the quaternion form's FMU, not states
RTOL = 1e-10  # CVode relative tolerance of the Model Exchange run


@pytest.fixture(scope="module")
def paper_fmu(tmp_path_factory):
    path = tmp_path_factory.mktemp("fmu") / "quadrotor.fmu"
    export_fmu(load_parameters(), path)
    return path


@pytest.fixture(scope="module")
def voltage_fmu(tmp_path_factory):
    """Voltage inputs with the inductance: the header defines P_MAX_STABLE_DT (0.3 ms scale)."""
    params = load_parameters().replace(inputs="voltage", inductance=True)
    path = tmp_path_factory.mktemp("fmu") / "voltage.fmu"
    return params, export_fmu(params, path)


def rotor_speed_for(params, thrust: float) -> float:
    """Equal rotor speed [rad/s] that gives the total thrust [N]: 4 b Omega^2 = thrust."""
    return math.sqrt(thrust / (4 * params.b))


def unzip(path: Path, tmp_path: Path) -> tuple[Path, object]:
    folder = tmp_path / "unzipped"
    fmpy.extract(str(path), str(folder))
    return folder, fmpy.read_model_description(str(path))


def vrs(md) -> dict:
    return {v.name: v.valueReference for v in md.modelVariables}


# --- the archive ------------------------------------------------------------------------------------
def test_fmu_file_is_readable_by_others_like_every_output(paper_fmu):
    """0644, as the build's files and the figures (the staging file of mkstemp is 0600)."""
    assert paper_fmu.stat().st_mode & 0o777 == 0o644


@pytest.mark.slow
def test_validate_fmu_reports_no_problems(paper_fmu, voltage_fmu, tmp_path):
    no_hover = tmp_path / "heavy.fmu"
    r = export_fmu(load_parameters().replace(m=2.0, inputs="voltage"), no_hover)
    assert r.no_trim is not None
    for path in (paper_fmu, voltage_fmu[1].path, no_hover):
        assert validate_fmu(str(path)) == [], path
    for kind in ("me", "cs"):
        one = export_fmu(load_parameters(), tmp_path / f"{kind}.fmu", kind=kind).path
        assert validate_fmu(str(one)) == []
        md = fmpy.read_model_description(str(one))
        assert (md.modelExchange is not None, md.coSimulation is not None) == (kind == "me", kind == "cs")


@pytest.mark.slow
def test_fmu_holds_the_c_of_quadgen_build(paper_fmu):
    """One pipeline (codegen/pipeline.py): the FMU's C of the default preset is generated/'s, the
    folder quadgen build writes for it (test_c_code checks that generated/ is current)."""
    generated = Path(__file__).resolve().parents[1] / "generated"
    with zipfile.ZipFile(paper_fmu) as z:
        for name in ("quadrotor.c", "quadrotor.h"):
            assert z.read(f"sources/{name}") == (generated / name).read_bytes(), name


@pytest.mark.slow
def test_archive_layout_and_bytes_repeat(paper_fmu, tmp_path):
    again = export_fmu(load_parameters(), tmp_path / "again.fmu").path
    assert again.read_bytes() == paper_fmu.read_bytes()
    with zipfile.ZipFile(paper_fmu) as z:
        names = z.namelist()
        assert names == sorted(names)
        assert {
            "modelDescription.xml",
            "binaries/linux64/quadrotor.so",
            "sources/quadrotor.c",
            "sources/quadrotor.h",
            "sources/fmi2_wrapper.c",
        } <= set(names)
        # The plant only: the wrapper calls no batch function, so the host batches stay out.
        assert not [n for n in names if "batch" in n]
        for h in FMI2_HEADERS:  # FMI's own headers, as FMPy ships them
            assert z.read(f"sources/{h}") == (fmi2_header_folder() / h).read_bytes()
        assert all(i.date_time == (1980, 1, 1, 0, 0, 0) for i in z.infolist())
    other = export_fmu(load_parameters().replace(m=0.7), tmp_path / "other.fmu")
    assert other.guid != fmpy.read_model_description(str(paper_fmu)).guid


@pytest.mark.slow
def test_sources_compile_elsewhere(paper_fmu, tmp_path):
    """sources/ alone is enough: the binary rebuilt from it with plain flags runs the same model."""
    build = tmp_path / "build"
    with zipfile.ZipFile(paper_fmu) as src:
        names = [n for n in src.namelist() if n.startswith("sources/")]
        src.extractall(build, members=names)
        kept = {i.filename: src.read(i) for i in src.infolist() if not i.filename.startswith("binaries/")}
    sources = sorted(str(p) for p in (build / "sources").glob("*.c"))
    subprocess.run(
        [
            c_compiler(),
            "-O2",
            "-fPIC",
            "-shared",
            f"-I{build / 'sources'}",
            *sources,
            "-o",
            str(build / "quadrotor.so"),
            "-lm",
        ],
        check=True,
    )
    copy = tmp_path / "copy.fmu"
    with zipfile.ZipFile(copy, "w") as dst:
        for name, data in kept.items():
            dst.writestr(name, data)
        dst.writestr("binaries/linux64/quadrotor.so", (build / "quadrotor.so").read_bytes())
    params = load_parameters()
    u = np.full(4, rotor_speed_for(params, 19.8))
    res = fmpy.simulate_fmu(
        str(copy),
        fmi_type="CoSimulation",
        stop_time=0.5,
        step_size=1e-3,
        output_interval=1e-3,
        start_values={f"Omega_{i}": u[0] for i in range(1, 5)},
        output=["z"],
    )
    x0 = np.zeros(12)
    ref = compile_model(params).simulate(x0, np.tile(u, (500, 1)), 1e-3)
    # other flags may reorder or contract (FMA) the arithmetic on other targets: rounding only
    assert abs(res["z"][-1] - ref[-1, 4]) <= 1e-12 * max(1.0, abs(ref[-1, 4]))


# --- modelDescription.xml --------------------------------------------------------------------------
def test_base_units():
    assert base_units("N*m/A") == {"kg": 1, "m": 2, "s": -2, "A": -1}
    assert base_units("V*s/rad") == {"kg": 1, "m": 2, "s": -2, "A": -1, "rad": -1}
    assert base_units("kg*m^2") == {"kg": 1, "m": 2}
    assert base_units("rad/s^2") == {"rad": 1, "s": -2}
    # the aerodynamic coefficients' units, which the hand-written grammar of 0.3 refused
    assert base_units("N/(m/s)^2") == {"kg": 1, "m": -1}
    assert base_units("N*m/((m/s)*(rad/s))") == {"kg": 1, "m": 1, "rad": -1}
    assert base_units("1") == {} and base_units("1/s") == {"s": -1}
    with pytest.raises(QuadgenError, match="not an SI unit"):
        base_units("km")


@pytest.mark.slow
def test_fmu_of_the_aero_preset_validates_and_flies_its_c(tmp_path):
    """An FMU of a file with [aero] (export fmu refused every such file): FMPy validates it, and
    its co-simulation in a 3 m/s headwind follows the build's C."""
    params = load_parameters("aero")
    result = export_fmu(params, tmp_path / "aero.fmu")
    assert validate_fmu(str(result.path)) == []
    md = fmpy.read_model_description(str(result.path))
    assert {"k_flap", "w_x"} <= {v.name for v in md.modelVariables}
    c = compile_model(params)
    model = build_model(params)
    trim = solve_hover(build_functions(model))
    res = fmpy.simulate_fmu(
        str(result.path),
        fmi_type="CoSimulation",
        stop_time=0.2,
        step_size=1e-3,
        output_interval=1e-3,
        start_values={"w_x": -3.0},
        output=["x_dot", "z"],
    )
    p = np.array([q.value for q in model.parameters])
    p[[q.name for q in model.parameters].index("w_x")] = -3.0
    ref = c.simulate_p(trim.x, np.tile(trim.u, (200, 1)), 1e-3, p)
    assert abs(res["x_dot"][-1] - ref[-1, 1]) <= 1e-12 * max(1.0, abs(ref[-1, 1]))


def test_model_description(paper_fmu):
    params = load_parameters()
    model = build_model(params)
    fns = build_functions(model)
    md = fmpy.read_model_description(str(paper_fmu))
    by_name = {v.name: v for v in md.modelVariables}
    units = {u.name: u.baseUnit for u in md.unitDefinitions}
    assert units["m/s^2"].kg == 0 and units["m/s^2"].m == 1 and units["m/s^2"].s == -2
    assert units["N*s^2"].kg == 1 and units["N*s^2"].m == 1 and units["N*s^2"].s == 0
    # states start at the hover trim, inputs at its rotor speeds (the C's P_trim_x/_u)
    trim_u = np.sqrt(params["m"] * params["g"] / (4 * params.b))  # hover by hand: 4 b Omega^2 = m g
    for s in model.states:
        assert by_name[s.name].causality == "output" and by_name[s.name].unit == s.unit
        assert float(by_name[s.name].start) == 0.0
    for s in model.inputs:
        assert by_name[s.name].causality == "input"
        assert float(by_name[s.name].start) == pytest.approx(trim_u, rel=1e-12)
    for q in model.parameters:
        v = by_name[q.name]
        assert (v.causality, v.variability, v.unit) == ("parameter", "tunable", q.unit)
        assert float(v.start) == q.value and "tunable" in v.description
    assert by_name["der(z_dot)"].derivative is by_name["z_dot"]
    # the declared dependencies cover every nonzero of the Jacobian at random points, and no more
    index = {v: i for i, v in enumerate(md.modelVariables)}
    rng = np.random.default_rng(12)
    nz_a, nz_b = np.zeros((12, 12), bool), np.zeros((12, 4), bool)
    for _ in range(20):
        x = rng.uniform(-1, 1, 12)
        u = rng.uniform(100, 600, 4)
        A, B = (np.array(m) for m in fns.jacobian(x, u))
        nz_a |= A != 0
        nz_b |= B != 0
    sp_a, sp_b = (np.array(fns.jacobian.sparsity_out(k)) != 0 for k in (0, 1))
    for i, unknown in enumerate(md.derivatives):
        deps = {index[d] for d in unknown.dependencies}
        structural = {j for j in range(12) if sp_a[i, j]} | {24 + k for k in range(4) if sp_b[i, k]}
        numeric = {j for j in range(12) if nz_a[i, j]} | {24 + k for k in range(4) if nz_b[i, k]}
        # CasADi's structure; a superset of the numeric nonzeros (Ix = Iy zeroes the (Ix - Iy) term)
        assert deps == structural and numeric <= deps, unknown.variable.name
    thrust = next(o for o in md.outputs if o.variable.name == "T")
    assert sorted(d.name for d in thrust.dependencies) == [f"Omega_{i}" for i in range(1, 5)]
    assert md.defaultExperiment.stopTime == "16.0"


# The configurations whose modelDescription.xml is checked against the model by ElementTree
# alone (neither FMPy nor the template): the default preset (the fast lane's), the quaternion form
# (q's unit "1", the outputs phi, theta, psi), the aero preset (its coefficients and wind), a
# vehicle without hover trim and the tilted hexacopter's body wrench; each kind of FMU.
STRUCTURE_CASES = [
    ({}, "both"),
    ({"rotation": "quaternion"}, "both"),
    ({"preset": "aero"}, "me"),
    ({"m": 2.0, "inputs": "voltage"}, "cs"),
    ({"preset": "tilted-hexa", "rotation": "quaternion", "inputs": "body_wrench"}, "both"),
]


def _xml_of(path: Path) -> ET.Element:
    with zipfile.ZipFile(path) as z:
        return ET.fromstring(z.read("modelDescription.xml"))


def _attributes(element: ET.Element, *names: str) -> tuple:
    return tuple(element.get(n) for n in names)


def _case_id(case) -> str:
    options, kind = case
    return "-".join([options.get("preset", "paper"), *(f"{k}={v}" for k, v in options.items() if k != "preset"), kind])


@pytest.mark.parametrize("options, kind", first_fast(STRUCTURE_CASES, ids=_case_id))
def test_model_description_matches_the_model(options, kind, paper_fmu, tmp_path):
    """modelDescription.xml, parsed by ElementTree, against the model: every state, derivative,
    input, the thrust, every parameter (and phi, theta, psi in the quaternion form) once, in that
    order, with consecutive value references from 0; der(x) names x's index; every unit used has
    a <Unit> with base_units' exponents and every <Unit> is used; starts are repr(float) text
    (parameters at their values); the ModelStructure lists the outputs, derivatives and initial
    unknowns with dependencies on knowns only; the interfaces are those of ``kind``."""
    options = dict(options)
    preset = options.pop("preset", None)
    params = load_parameters(preset).replace(**options)
    if preset is None and not options and kind == "both":
        path = paper_fmu  # the module's FMU of the default preset
    else:
        path = export_fmu(params, tmp_path / "m.fmu", kind=kind).path
    root = _xml_of(path)
    model = build_model(params)
    quaternion = bool(model.state_indices(SignalKind.ATTITUDE_QUATERNION))
    euler = list(EULER_OUTPUTS) if quaternion else []
    states = [s.name for s in model.states]
    groups = [
        (states, ("output", "continuous", "exact"), [s.unit for s in model.states]),
        (
            [f"der({n})" for n in states],
            ("local", "continuous", "calculated"),
            [per_second(s.unit) for s in model.states],
        ),
        ([s.name for s in model.inputs], ("input", "continuous", None), [s.unit for s in model.inputs]),
        (["T"], ("output", "continuous", "calculated"), ["N"]),
        ([q.name for q in model.parameters], ("parameter", "tunable", "exact"), [q.unit for q in model.parameters]),
        (euler, ("output", "continuous", "calculated"), ["rad"] * len(euler)),
    ]
    variables = root.find("ModelVariables").findall("ScalarVariable")
    names = [v.get("name") for v in variables]
    assert names == [n for group, _, _ in groups for n in group] and len(set(names)) == len(names)
    assert [int(v.get("valueReference")) for v in variables] == list(range(len(variables)))
    index = {n: k + 1 for k, n in enumerate(names)}  # ScalarVariable indices are 1-based
    reals = {v.get("name"): v.find("Real") for v in variables}
    k = 0
    for group, attributes, units in groups:
        for name, unit in zip(group, units):
            v = variables[k]
            assert _attributes(v, "causality", "variability", "initial") == attributes, name
            assert reals[name].get("unit") == unit, name
            k += 1
    # der(x) points at x; nothing else is a derivative
    for name in names:
        derivative = reals[name].get("derivative")
        if name.startswith("der("):
            assert names[int(derivative) - 1] == name[4:-1]
        else:
            assert derivative is None, name
    # starts: the states, inputs and parameters have one, as repr(float) text; the rest are calculated
    with_start = {*states, *(s.name for s in model.inputs), *(q.name for q in model.parameters)}
    for name in names:
        start = reals[name].get("start")
        assert (start is not None) == (name in with_start), name
        if start is not None:
            assert repr(float(start)) == start, name
    for q in model.parameters:
        assert reals[q.name].get("start") == repr(float(q.value)), q.name
    if "no hover trim" in variables[0].get("description"):  # at rest, level (q = (1, 0, 0, 0))
        level = model.with_attitude(np.zeros(model.nx), 0.0, 0.0, 0.0)
        assert [float(reals[n].get("start")) for n in states] == list(level)
    # units: those used, each defined once with its SI base-unit exponents
    definitions = root.find("UnitDefinitions").findall("Unit")
    defined = {u.get("name"): {b: int(e) for b, e in u.find("BaseUnit").attrib.items()} for u in definitions}
    assert len(defined) == len(definitions)
    assert set(defined) == {r.get("unit") for r in reals.values()}
    assert all(defined[name] == base_units(name) for name in defined)
    # ModelStructure: outputs, derivatives and initial unknowns, each depending on knowns only
    knowns = [index[n] for n in (*states, *(s.name for s in model.inputs))]
    parameters = [index[q.name] for q in model.parameters]
    structure = root.find("ModelStructure")

    def unknowns(group: str) -> list[tuple[int, list[int]]]:
        elements = structure.find(group).findall("Unknown")
        assert all(u.get("dependencies") is not None for u in elements)  # absent would mean: on all
        return [(int(u.get("index")), [int(d) for d in u.get("dependencies").split()]) for u in elements]

    outputs, derivatives, initial = (unknowns(g) for g in ("Outputs", "Derivatives", "InitialUnknowns"))
    assert [i for i, _ in outputs] == [index[n] for n in (*states, "T", *euler)]
    assert [i for i, _ in derivatives] == [index[f"der({n})"] for n in states]
    assert [i for i, _ in initial] == [index[n] for n in (*(f"der({n})" for n in states), "T", *euler)]
    assert all(set(deps) <= set(knowns) for _, deps in outputs + derivatives)
    assert all(set(deps) <= set(knowns + parameters) for _, deps in initial)
    assert all(deps == [i] for i, deps in outputs[: len(states)])  # a state output is the state
    # the interfaces of the kind, each compiling the model's C and the wrapper
    prefix = params.codegen["prefix"]
    interfaces = {e: root.find(e) for e in ("ModelExchange", "CoSimulation")}
    assert {e for e, found in interfaces.items() if found is not None} == {
        "me": {"ModelExchange"},
        "cs": {"CoSimulation"},
        "both": {"ModelExchange", "CoSimulation"},
    }[kind]
    for element in filter(lambda e: e is not None, interfaces.values()):
        assert element.get("modelIdentifier") == prefix
        assert element.get("providesDirectionalDerivative") == "true"
        assert [f.get("name") for f in element.find("SourceFiles")] == [f"{prefix}.c", "fmi2_wrapper.c"]
    experiment = root.find("DefaultExperiment")
    assert _attributes(experiment, "startTime", "stopTime", "stepSize") == ("0.0", "16.0", "0.001")


ODD = "a<b & \"c\" > 'd' &amp;"  # markup, both quotes and an entity's text: each must come back as written


def test_model_description_escapes_what_it_quotes(tmp_path):
    """Names and descriptions holding <, &, ", ', > and "&amp;" read back as written: the file's
    name in the FMU's description, through export_fmu (FMPy's checker reads it too), and a
    variable's name, description and unit through the template alone."""
    file = tmp_path / f"{ODD}.toml"
    file.write_text(preset_path().read_text())
    path = export_fmu(load_parameters(file), tmp_path / "odd.fmu").path
    assert _xml_of(path).get("description").startswith(f"Quadrotor plant model of Idrissi & Annaz from {ODD}.toml, ")
    assert validate_fmu(str(path)) == []
    variable = ScalarVariable(ODD, 0, f"{ODD} [{ODD}]", "output", "continuous", "exact", ODD, "0.1")
    description = ModelDescription(
        model_name="m",
        guid="{g}",
        description=ODD,
        generation_tool=ODD,
        interfaces=(),
        units=(UnitDefinition(ODD, ()),),
        log_categories=(("c", ODD),),
        default_experiment=(),
        variables=(variable,),
        outputs=(Unknown(1, (1,)),),
        derivatives=(),
        initial_unknowns=(),
    )
    root = ET.fromstring(render_model_description(description))
    v = root.find("ModelVariables/ScalarVariable")
    assert (v.get("name"), v.get("description"), v.find("Real").get("unit")) == (ODD, f"{ODD} [{ODD}]", ODD)
    assert root.get("description") == ODD and root.get("generationTool") == ODD
    assert root.find("UnitDefinitions/Unit").get("name") == ODD
    assert root.find("LogCategories/Category").get("description") == ODD


# --- Model Exchange: the paper's 19.8 N study with CVode ----------------------------------------
@pytest.mark.slow
def test_model_exchange_reproduces_the_19_8N_closed_form(paper_fmu):
    """z(16 s) of 19.8 N for 2 s then 0, by CVode (rtol = 1e-10, FMPy's atol = rtol x nominal 1).

    Tolerance: CVode keeps each step's local error below rtol |y| + atol; over the run that
    accumulates to a small multiple of rtol times the largest |z| (209.8 m at the apex).  10 x
    rtol x 209.8 m = 2.1e-7 m; measured 3.7e-8 m.
    """
    params = load_parameters()
    w = rotor_speed_for(params, 19.8)
    names = [f"Omega_{i}" for i in range(1, 5)]
    signal = np.array(
        [(0.0, *[w] * 4), (2.0, *[w] * 4), (2.0, *[0.0] * 4), (16.0, *[0.0] * 4)],
        dtype=[("time", float)] + [(n, float) for n in names],
    )
    res = fmpy.simulate_fmu(
        str(paper_fmu),
        fmi_type="ModelExchange",
        solver="CVode",
        relative_tolerance=RTOL,
        stop_time=16.0,
        output_interval=0.01,
        input=signal,
        output=["z", "T"],
        start_values=dict.fromkeys(names, 0.0),
    )
    assert res["time"][-1] == 16.0
    z16 = z16_of_the_paper(params)
    assert abs(res["z"][-1] - z16) <= 10 * RTOL * np.max(np.abs(res["z"]))
    assert res["T"][0] == pytest.approx(19.8, rel=1e-15) and res["T"][-1] == 0.0


# --- Co-Simulation: bit for bit against the generated C ------------------------------------------
def _slave(path: Path, tmp_path: Path, callbacks=None):
    folder, md = unzip(path, tmp_path)
    fmu = FMU2Slave(
        guid=md.guid, unzipDirectory=str(folder), modelIdentifier=md.coSimulation.modelIdentifier, instanceName="q"
    )
    fmu.instantiate(callbacks=callbacks)
    return fmu, md


def _run_cs(fmu, md, u_rows: np.ndarray, h: float, x_start=None) -> np.ndarray:
    n_states = sum(1 for var in md.modelVariables if var.derivative is not None)
    state_vrs = list(range(n_states))  # value references 0 .. nx - 1 are the states (codegen/fmu.py)
    input_vrs = [var.valueReference for var in md.modelVariables if var.causality == "input"]
    fmu.setupExperiment(startTime=0.0)
    if x_start is not None:
        fmu.setReal(state_vrs, list(x_start))
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    rows = [fmu.getReal(state_vrs)]
    t = 0.0
    for k, u in enumerate(u_rows):
        fmu.setReal(input_vrs, list(u))
        fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)
        t = (k + 1) * h
        rows.append(fmu.getReal(state_vrs))
    return np.array(rows)


def _burn(params, n_burn: int, n_total: int, thrust=19.8) -> np.ndarray:
    u = np.zeros((n_total, 4))
    u[:n_burn] = rotor_speed_for(params, thrust)
    return u


def test_co_simulation_equals_the_c_bit_for_bit(paper_fmu, tmp_path):
    """1 ms steps of the 19.8 N study (16 000 steps) equal CModel.simulate exactly."""
    params = load_parameters()
    u = _burn(params, 2000, 16000)
    fmu, md = _slave(paper_fmu, tmp_path)
    got = _run_cs(fmu, md, u, 1e-3)
    fmu.terminate()
    fmu.freeInstance()
    want = compile_model(params).simulate(np.zeros(12), u, 1e-3)
    assert np.array_equal(got, want)
    assert abs(got[-1, 4] - z16_of_the_paper(params)) < 1e-6  # RK4 on a quadratic: exact to rounding


@pytest.mark.slow
def test_quaternion_form_fmu_validates_and_co_simulates_as_its_c(tmp_path):
    """The quaternion form: q's entries are pure numbers (unit "1", base units all 0; their
    derivatives 1/s), FMPy's checker finds no problem, and 1 ms Co-Simulation steps of a roll
    manoeuvre from the hover trim equal CModel.simulate bit for bit (P_step renormalises q)."""
    params = load_parameters().replace(rotation="quaternion")
    path = export_fmu(params, tmp_path / "quaternion.fmu").path
    assert validate_fmu(str(path)) == []
    md = fmpy.read_model_description(str(path))
    units = {u.name: u.baseUnit for u in md.unitDefinitions}
    assert "1" in units and all(getattr(units["1"], b) == 0 for b in ("kg", "m", "s", "A", "rad"))
    assert units["1/s"].s == -1
    c = compile_model(params)
    hover = rotor_speed_for(params, params["m"] * params["g"])
    u = np.full((2000, 4), hover)
    u[:100, 1] *= 1.01  # a roll moment for 0.1 s (rotor 2 at -y_B faster, rotor 4 as at hover)
    fmu, md = _slave(path, tmp_path)
    got = _run_cs(fmu, md, u, 1e-3)
    fmu.terminate()
    fmu.freeInstance()
    want = c.simulate(got[0], u, 1e-3)  # from the FMU's start, the hover trim
    np.testing.assert_array_equal(got[0], solve_hover(build_functions(build_model(params))).x)
    assert np.array_equal(got, want)
    q = got[:, 6:10]
    assert np.max(np.abs(np.linalg.norm(q, axis=1) - 1)) < 4 * np.finfo(float).eps
    assert np.max(np.abs(q[:, 1])) > 1e-3  # it rolled
    # The outputs phi, theta, psi are P_euler of q: CasADi's euler of the same state, bit for bit
    # (the C is emitted from that function), depending on q alone.
    v = vrs(md)
    fmu, md = _slave(path, tmp_path)
    _run_cs(fmu, md, u[:100], 1e-3)
    x_end = np.array(fmu.getReal([v[s.name] for s in build_model(params).states]))
    eta = np.array(fmu.getReal([v[n] for n in EULER_OUTPUTS]))
    fmu.terminate()
    fmu.freeInstance()
    np.testing.assert_array_equal(eta, np.array(euler_function(build_model(params))(x_end)).ravel())
    assert abs(eta[0]) > 1e-3  # rolled (rotor 2 at -y_B faster: tau_x < 0, phi < 0)
    outputs = {u.variable.name: [d.name for d in u.dependencies] for u in md.outputs}
    assert all(outputs[n] == ["qw", "qx", "qy", "qz"] for n in EULER_OUTPUTS)


@pytest.mark.slow
def test_quaternion_fmu_without_a_hover_trim_starts_level(tmp_path):
    """A vehicle too heavy to hover has no trim to start from: the FMU then starts at rest,
    level, at the origin, which in the quaternion form is q = (1, 0, 0, 0) (not q = 0, a
    degenerate attitude that never turns), in modelDescription.xml and in the C."""
    params = load_parameters().replace(rotation="quaternion", m=2.0, inputs="voltage")
    result = export_fmu(params, tmp_path / "heavy.fmu")
    assert result.no_trim is not None and validate_fmu(str(result.path)) == []
    md = fmpy.read_model_description(str(result.path))
    starts = {v.name: float(v.start) for v in md.modelVariables if v.causality == "output" and v.start is not None}
    assert starts["qw"] == 1.0 and all(starts[n] == 0.0 for n in starts if n != "qw")
    fmu, md = _slave(result.path, tmp_path)
    got = _run_cs(fmu, md, np.zeros((1, 4)), 1e-3)
    fmu.terminate()
    fmu.freeInstance()
    assert got[0][6] == 1.0 and np.count_nonzero(got[0]) == 1


def test_co_simulation_with_simulate_fmu(paper_fmu):
    params = load_parameters()
    w = rotor_speed_for(params, 19.8)
    res = fmpy.simulate_fmu(
        str(paper_fmu),
        fmi_type="CoSimulation",
        stop_time=1.0,
        step_size=1e-3,
        output_interval=1e-3,
        start_values={f"Omega_{i}": w for i in range(1, 5)},
        output=["z", "z_dot"],
    )
    want = compile_model(params).simulate(np.zeros(12), np.full((1000, 4), w), 1e-3)
    # FMPy passes h = t_(k+1) - t_k from its time grid, which differs from 1e-3 by up to an ulp of t
    # (0.0010000000000000009 at 0.999 s): equal to rounding here, bit for bit in the test above.
    assert np.allclose(res["z"], want[:, 4], rtol=1e-12, atol=0)
    assert np.allclose(res["z_dot"], want[:, 5], rtol=1e-12, atol=0)


def test_co_simulation_substeps_inside_the_stable_step(voltage_fmu, tmp_path):
    """A communication step of 2.5 max_dt is 3 equal RK4 calls of h / 3 (not 2 + a remainder)."""
    params, result = voltage_fmu
    max_dt = result.substep_limit
    assert max_dt is not None and 1e-5 < max_dt < 1e-2
    h = 2.5 * max_dt
    cmodel = compile_model(params)
    fmu, md = _slave(result.path, tmp_path)
    v = vrs(md)
    u0 = np.array([float(var.start) for var in md.modelVariables if var.causality == "input"])
    u = np.tile(u0 + np.array([0.5, 0.0, -0.5, 0.0]), (20, 1))  # off the trim: the motors move
    x0 = np.array([float(var.start) for var in md.modelVariables if var.causality == "output" and var.name != "T"])
    got = _run_cs(fmu, md, u, h)
    fmu.freeInstance()
    x = x0.copy()
    want = [x0]
    for row in u:
        for _ in range(3):
            x = cmodel.step(x, row, h / 3)
        want.append(x)
    assert np.array_equal(got, np.array(want))
    assert "i_1" in v  # the inductance currents are states of this FMU


@pytest.mark.slow
def test_another_mass_from_a_parameter_file(paper_fmu, tmp_path, capsys):
    """Parameters are built into the C: another mass is another FMU, equal to that model's C."""
    text = preset_path().read_text()
    assert "m = 0.53" in text
    file = tmp_path / "heavier.toml"
    file.write_text(text.replace("m = 0.53", "m = 0.7", 1))
    out = tmp_path / "heavier.fmu"
    assert main(["export", "fmu", "--params", str(file), "--out", str(out)]) == 0
    # the parameters are declared variability="tunable", and the summary says so
    assert f"{len(build_model(load_parameters(file)).parameters)} tunable parameters" in capsys.readouterr().out
    params = load_parameters(file)
    assert params["m"] == 0.7
    u = _burn(params, 2000, 4000)
    fmu, md = _slave(out, tmp_path / "h")
    got = _run_cs(fmu, md, u, 1e-3)
    fmu.freeInstance()
    assert np.array_equal(got, compile_model(params).simulate(np.zeros(12), u, 1e-3))
    assert abs(got[-1, 4] - z_at(params, 4.0)) < 1e-6
    fmu, md = _slave(paper_fmu, tmp_path / "p")
    assert not np.array_equal(got, _run_cs(fmu, md, u, 1e-3))
    fmu.freeInstance()


def z_at(params, t):
    from helpers import z_after_burn

    return z_after_burn(params["m"], params["g"], 19.8, 2.0, t)


# --- the FMI boundary: bad arguments, NULL pointers, wrong states ---------------------------------
class Recorder:
    """Callbacks whose logger keeps the messages (FMPy's own allocator)."""

    def __init__(self):
        self.messages = []
        libc = ctypes.CDLL(None)
        libc.calloc.restype = ctypes.c_void_p
        libc.calloc.argtypes = [ctypes.c_size_t, ctypes.c_size_t]
        libc.free.argtypes = [ctypes.c_void_p]
        self.callbacks = fmi2CallbackFunctions()
        self.callbacks.logger = fmi2CallbackLoggerTYPE(self._log)
        self.callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(libc.calloc)
        self.callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(libc.free)

    def _log(self, env, name, status, category, message, *args):
        self.messages.append((status, message.decode()))

    def last(self) -> str:
        return self.messages[-1][1]


def _fails(call, *args) -> int:
    try:
        status = call(*args)
    except FMICallException as exc:
        return exc.status
    return status


def test_bad_arguments_are_errors_not_crashes(paper_fmu, tmp_path):
    rec = Recorder()
    fmu, md = _slave(paper_fmu, tmp_path, rec.callbacks)
    v = vrs(md)
    c = fmu.component
    # wrong state: stepping before initialization, Model Exchange calls in Co-Simulation
    assert _fails(fmu.fmi2DoStep, c, 0.0, 1e-3, 0) == FMI2_ERROR and "not allowed in state" in rec.last()
    raw = fmu.dll.fmi2GetDerivatives  # a Model Exchange function in Co-Simulation
    raw.argtypes, raw.restype = [ctypes.c_void_p, ctypes.POINTER(fmi2Real), ctypes.c_size_t], ctypes.c_int
    assert raw(c, (fmi2Real * 12)(), 12) == FMI2_ERROR and "not available in Co-Simulation" in rec.last()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    # NULL arrays with nvr > 0, unknown value references, calculated variables
    assert _fails(fmu.fmi2GetReal, c, None, 3, None) == FMI2_ERROR and "NULL" in rec.last()
    assert _fails(fmu.fmi2SetReal, c, None, 1, None) == FMI2_ERROR
    assert _fails(fmu.getReal, [10_000]) == FMI2_ERROR and "unknown value reference" in rec.last()
    assert _fails(fmu.setReal, [v["der(z)"]], [1.0]) == FMI2_ERROR
    assert _fails(fmu.setReal, [v["T"]], [1.0]) == FMI2_ERROR
    assert _fails(fmu.setReal, [v["z"]], [1.0]) == FMI2_ERROR  # a state after initialization
    assert _fails(fmu.getInteger, [0]) == FMI2_ERROR and fmu.getInteger([]) == []
    assert _fails(fmu.fmi2GetRealStatus, c, 2, None) == FMI2_ERROR
    assert _fails(fmu.fmi2CancelStep, c) == FMI2_ERROR
    # bad step sizes; a NaN input fails the step and keeps the state
    for h in (0.0, -1e-3, float("nan"), float("inf")):
        assert _fails(fmu.fmi2DoStep, c, 0.0, h, 0) == FMI2_ERROR and "communicationStepSize" in rec.last()
    z_dot = fmu.getReal([v["z_dot"]])
    fmu.setReal([v["Omega_1"]], [float("nan")])
    assert _fails(fmu.fmi2DoStep, c, 0.0, 1e-3, 0) == FMI2_ERROR and "NaN" in rec.last()
    assert fmu.getReal([v["z_dot"]]) == z_dot
    assert _fails(fmu.fmi2DoStep, c, 0.0, 1e-3, 0) == FMI2_ERROR  # step failed: no more steps
    assert all(status == FMI2_ERROR for status, _ in rec.messages)
    fmu.terminate()
    fmu.freeInstance()


def test_tunable_parameters_are_checked(paper_fmu, tmp_path):
    """A parameter is set per instance; a non-finite value is refused at once, an unphysical set
    (Iz beyond Ix + Iy) when initialization ends, each with one logged line."""
    rec = Recorder()
    fmu, md = _slave(paper_fmu, tmp_path, rec.callbacks)
    v = vrs(md)
    fmu.setReal([v["m"]], [0.7])
    assert fmu.getReal([v["m"], v["g"]]) == [0.7, 9.81]
    assert _fails(fmu.setReal, [v["Ix"]], [float("nan")]) == FMI2_ERROR and "not finite" in rec.last()
    fmu.setReal([v["Iz"]], [1.0])
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    assert _fails(fmu.exitInitializationMode) == FMI2_ERROR and "triangle inequality" in rec.last()
    fmu.freeInstance()


def test_a_parameter_set_in_the_fmu_equals_the_regenerated_model(paper_fmu, tmp_path):
    """m = 0.7 set as a start value of the paper's FMU gives, in Co-Simulation, the C regenerated
    from a file with m = 0.7 bit for bit (P_step_p evaluates the operations the built-in step
    folds, in the same order), and in Model Exchange the closed form of that vehicle."""
    params = load_parameters().replace(m=0.7)
    u = _burn(params, 2000, 4000)
    fmu, md = _slave(paper_fmu, tmp_path)
    fmu.setReal([vrs(md)["m"]], [0.7])
    got = _run_cs(fmu, md, u, 1e-3)
    fmu.freeInstance()
    assert np.array_equal(got, compile_model(params).simulate(np.zeros(12), u, 1e-3))
    w = rotor_speed_for(params, 19.8)
    names = [f"Omega_{i}" for i in range(1, 5)]
    signal = np.array(
        [(0.0, *[w] * 4), (2.0, *[w] * 4), (2.0, *[0.0] * 4), (4.0, *[0.0] * 4)],
        dtype=[("time", float)] + [(n, float) for n in names],
    )
    res = fmpy.simulate_fmu(
        str(paper_fmu),
        fmi_type="ModelExchange",
        solver="CVode",
        relative_tolerance=RTOL,
        stop_time=4.0,
        output_interval=0.01,
        input=signal,
        output=["z"],
        start_values={"m": 0.7, **dict.fromkeys(names, 0.0)},
    )
    # The tolerance of the 19.8 N test above: 10 x rtol x the largest |z|.
    assert abs(res["z"][-1] - z_at(params, 4.0)) <= 10 * RTOL * np.max(np.abs(res["z"]))
    assert abs(res["z"][-1] - z_at(load_parameters(), 4.0)) > 1.0  # the 0.53 kg vehicle is elsewhere


def test_instantiate_refuses_a_wrong_guid_and_missing_callbacks(paper_fmu, tmp_path):
    folder, md = unzip(paper_fmu, tmp_path)
    rec = Recorder()
    fmu = FMU2Slave(guid="{not-this-one}", unzipDirectory=str(folder), modelIdentifier="quadrotor", instanceName="q")
    with pytest.raises(Exception, match="Failed to instantiate"):
        fmu.instantiate(callbacks=rec.callbacks)
    assert "does not match" in rec.last()
    raw = fmu.fmi2Instantiate(b"q", 1, md.guid.encode(), b"", None, 0, 0)
    assert raw is None  # NULL callbacks: NULL, no crash
    fmu.freeLibrary()


def test_model_exchange_low_level(paper_fmu, tmp_path):
    folder, md = unzip(paper_fmu, tmp_path)
    rec = Recorder()
    fmu = FMU2Model(guid=md.guid, unzipDirectory=str(folder), modelIdentifier="quadrotor", instanceName="q")
    fmu.instantiate(callbacks=rec.callbacks)
    c = fmu.component
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    fmu.newDiscreteStates()
    fmu.enterContinuousTimeMode()
    assert fmu.fmi2GetEventIndicators(c, None, 0) == 0
    assert _fails(fmu.fmi2GetEventIndicators, c, (fmi2Real * 1)(), 1) == FMI2_ERROR
    assert _fails(fmu.fmi2SetContinuousStates, c, None, 12) == FMI2_ERROR
    assert _fails(fmu.fmi2GetDerivatives, c, (fmi2Real * 11)(), 11) == FMI2_ERROR
    raw = fmu.dll.fmi2DoStep  # a Co-Simulation function in Model Exchange
    raw.argtypes, raw.restype = [ctypes.c_void_p, fmi2Real, fmi2Real, ctypes.c_int], ctypes.c_int
    assert raw(c, 0.0, 1e-3, 0) == FMI2_ERROR and "not available in Model Exchange" in rec.last()
    params = load_parameters()
    cmodel = compile_model(params)
    rng = np.random.default_rng(3)
    v = vrs(md)
    for _ in range(5):
        x = rng.uniform(-1, 1, 12)
        u = rng.uniform(100, 600, 4)
        fmu.setReal([v[f"Omega_{i}"] for i in range(1, 5)], list(u))
        fmu.fmi2SetContinuousStates(c, (fmi2Real * 12)(*x), 12)
        d = (fmi2Real * 12)()
        fmu.fmi2GetDerivatives(c, d, 12)
        assert np.array_equal(np.array(d[:]), cmodel.dynamics(x, u))
        assert fmu.getReal([v["der(z_dot)"]])[0] == cmodel.dynamics(x, u)[5]
        assert fmu.getReal([v["T"]])[0] == pytest.approx(params.b * np.sum(u**2), rel=1e-15)
        nominal = (fmi2Real * 12)()
        fmu.fmi2GetNominalsOfContinuousStates(c, nominal, 12)
        assert list(nominal) == [1.0] * 12
    enter, term = ctypes.c_int(1), ctypes.c_int(1)
    fmu.fmi2CompletedIntegratorStep(c, 1, ctypes.byref(enter), ctypes.byref(term))
    assert (enter.value, term.value) == (0, 0)
    assert _fails(fmu.fmi2CompletedIntegratorStep, c, 1, None, None) == FMI2_ERROR
    fmu.terminate()
    fmu.freeInstance()


@pytest.mark.slow
@pytest.mark.parametrize("preset", ["hexa", "omnicopter"])
def test_airframe_fmu_validates_and_co_simulates_as_its_c(preset, tmp_path):
    """N rotors: N inputs, the geometry among the parameters; FMPy's checker finds no problem, and
    Co-Simulation from the hover trim under one rotor's change equals CModel.simulate bit for bit."""
    params = load_parameters(preset)
    path = export_fmu(params, tmp_path / f"{preset}.fmu").path
    assert validate_fmu(str(path)) == []
    md = fmpy.read_model_description(str(path))
    inputs = [v.name for v in md.modelVariables if v.causality == "input"]
    assert inputs == [f"Omega_{i}" for i in range(1, params.n_rotors + 1)]
    c = compile_model(params)
    model = build_model(params)
    trim = solve_hover(build_functions(model))
    u = np.tile(trim.u, (500, 1))
    u[:50, int(np.argmax(trim.u))] *= 1.01  # a rotor that turns (the omnicopter hovers on four)
    fmu, md = _slave(path, tmp_path)
    got = _run_cs(fmu, md, u, 1e-3)
    fmu.terminate()
    fmu.freeInstance()
    np.testing.assert_array_equal(got[0], trim.x)
    assert np.array_equal(got, c.simulate(got[0], u, 1e-3))
    assert np.max(np.abs(got[-1] - trim.x)) > 1e-6  # the change moved it


@pytest.mark.parametrize("preset", ["paper", pytest.param("aero", marks=pytest.mark.slow)])  # fast lane: paper
def test_directional_derivatives_equal_central_differences(preset, tmp_path):
    """providesDirectionalDerivative: fmi2GetDirectionalDerivative of every derivative and output
    (the states, the thrust T, and in the quaternion form phi, theta, psi) along a random
    direction of the states, inputs and parameters equals central differences of fmi2GetReal, to
    the difference's truncation and rounding (h = 1e-6 on values of order 1: about 1e-7 relative).
    The InitialUnknowns' dependencies name the parameters the derivatives depend on."""
    params = load_parameters(preset)
    path = tmp_path / f"{preset}.fmu"
    export_fmu(params, path)
    folder, md = unzip(path, tmp_path)
    assert md.modelExchange.providesDirectionalDerivative and md.coSimulation.providesDirectionalDerivative
    by_name = {v.name: v.valueReference for v in md.modelVariables}
    model = build_model(params)
    states = [by_name[s.name] for s in model.states]
    inputs = [by_name[s.name] for s in model.inputs]
    parameters = [by_name[q.name] for q in model.parameters]
    index_of = {v.valueReference: k + 1 for k, v in enumerate(md.modelVariables)}
    derivative_of_z = next(u for u in md.initialUnknowns if u.variable.name == "der(z_dot)")
    depends = {d.name for d in derivative_of_z.dependencies}
    assert {"m", "g"} <= depends  # z_ddot = T/m - g at init, with the parameters known
    assert index_of[by_name["m"]] > index_of[inputs[-1]]
    unknowns = [by_name[f"der({s.name})"] for s in model.states] + states + [by_name["T"]]
    unknowns += [by_name[a] for a in ("phi", "theta", "psi") if a in by_name]
    fmu = FMU2Model(guid=md.guid, unzipDirectory=str(folder), modelIdentifier="quadrotor", instanceName="d")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    fmu.newDiscreteStates()
    fmu.enterContinuousTimeMode()
    rng = np.random.default_rng(5)
    nx, nu = len(states), len(inputs)
    x0 = np.array(fmu.getReal(states)) + 0.05 * rng.normal(size=nx)
    u0 = np.array(fmu.getReal(inputs)) * (1 + 0.05 * rng.normal(size=nu))
    p0 = np.array(fmu.getReal(parameters))
    # states and inputs along N(0, 1), each parameter along a tenth of its own size (or 0.1)
    direction = np.concatenate(
        [rng.normal(size=nx + nu), 0.1 * np.maximum(np.abs(p0), 1e-3) * rng.normal(size=len(p0))]
    )

    def values(t: float) -> np.ndarray:
        point = np.concatenate([x0, u0, p0]) + t * direction
        fmu.fmi2SetContinuousStates(fmu.component, (fmi2Real * nx)(*point[:nx]), nx)
        fmu.setReal(inputs + parameters, list(point[nx:]))
        return np.array(fmu.getReal(unknowns))

    h = 1e-6
    want = (values(h) - values(-h)) / (2 * h)
    values(0.0)
    got = np.array(fmu.getDirectionalDerivative(unknowns, states + inputs + parameters, list(direction)))
    fmu.terminate()
    fmu.freeInstance()
    scale = np.maximum(1.0, np.abs(want))
    assert np.all(np.abs(got - want) <= 1e-6 * scale), dict(zip(unknowns, got - want))


@pytest.mark.slow
def test_the_thrust_output_includes_the_translational_lift(tmp_path):
    """The FMU's T at the aero preset's hover in a 4 m/s wind is the sum of the trim's rotor
    thrusts, b Omega_i^2 plus the translational lift k_h |v_a in the disc|^2 (it left the lift out)."""
    from quadgen.codegen.trim import solve_hover
    from quadgen.model.presets import preset_path

    text = preset_path("aero").read_text().replace("wind = [0.0, 0.0, 0.0]", "wind = [4.0, 0.0, 0.0]", 1)
    file = tmp_path / "wind.toml"
    file.write_text(text)
    params = load_parameters(file)
    trim = solve_hover(build_functions(build_model(params)))
    lift = [r.thrust - params.b * r.speed**2 for r in trim.rotors]
    assert min(lift) > 1e-3  # the wind gives the rotors a lift worth testing
    path = tmp_path / "wind.fmu"
    export_fmu(params, path)
    fmu, md = _slave(path, tmp_path)
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    thrust = fmu.getReal([next(v.valueReference for v in md.modelVariables if v.name == "T")])[0]
    fmu.terminate()
    fmu.freeInstance()
    assert thrust == pytest.approx(sum(r.thrust for r in trim.rotors), rel=1e-12)
