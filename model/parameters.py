"""Parameter files: the schema, reading TOML with units, validation and derived values.

The schema below is the one source of every parameter's name, SI unit, meaning and origin
(paper Tables I-III).  Symbols, ``quadgen show``, ``model.json`` and the C comments are all
built from it.

A number in a file is either a plain SI number or a string with a unit, which pint parses
and converts to SI (``"13027 rpm"``, ``"0.254 mH"``, ``"2.82 g*cm^2"``).
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import hashlib
import json
import math
import numbers
import stat
import tomllib
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from types import MappingProxyType

import pint

from quadgen.model import airframe, motor
from quadgen.model.airframe import RotorGeometry
from quadgen.model.errors import NO_VALUE, ParameterError, QuadgenWarning, toml_literal
from quadgen.model.input_modes import INPUT_MODES, InputMode, input_mode
from quadgen.model.presets import preset_names
from quadgen.model.rotational_forms import ROTATIONAL_FORMS, RotationalForm, rotational_form


@functools.lru_cache(maxsize=1)
def unit_registry() -> pint.UnitRegistry:
    """pint's registry, made on first use and from pint's parsed-definitions cache where the
    user cache folder is writable (it takes about a second to parse the definitions, 0.2 s from
    the cache); otherwise parsed afresh."""
    try:
        return pint.UnitRegistry(cache_folder=":auto:")
    except (OSError, ValueError):
        return pint.UnitRegistry()


PRESET_NAME = "paper"


@dataclass(frozen=True)
class ParameterSpec:
    """One numeric parameter of the file schema.

    Attributes
    ----------
    section, key : str
        Where it lives in the file (``[section] key = ...``).
    unit : str
        Its SI unit, in pint syntax; ``""`` for a pure number.
    description : str
        What it is.
    source : str
        Where its default value comes from.
    positive : bool
        Whether it must be strictly positive (else merely non-negative).
    default : float | None
        Value used when the key is absent; ``None`` makes the key required, unless
        ``default_formula`` is given.
    default_formula : str
        Where the key may be absent because its value follows from the others: the formula
        (computed by :data:`_COMPUTED_DEFAULTS`).  Empty for the other keys.
    signed : bool
        Whether a negative value is valid (a component of a vector, such as the wind);
        ``positive`` is then False.
    maximum : float | None
        The largest valid value, where there is one (a fraction: 1).
    """

    section: str
    key: str
    unit: str
    description: str
    source: str
    positive: bool = True
    default: float | None = None
    default_formula: str = ""
    signed: bool = False
    maximum: float | None = None


# Aerodynamic effects (docs/conventions.md "Aerodynamic effects"): lumped coefficients, all 0 by default,
# and the wind in inertial axes.  The coefficients are not in the paper; see model/aero.py.
_AERO = "not in the paper"
AERO_PARAMETERS: tuple[ParameterSpec, ...] = (
    ParameterSpec(
        "aero",
        "c_Dx",
        "N/(m/s)^2",
        "parasitic drag coefficient along x_B, D = -|v_a| C_D v_a",
        _AERO,
        positive=False,
        default=0.0,
    ),
    ParameterSpec(
        "aero", "c_Dy", "N/(m/s)^2", "parasitic drag coefficient along y_B", _AERO, positive=False, default=0.0
    ),
    ParameterSpec(
        "aero", "c_Dz", "N/(m/s)^2", "parasitic drag coefficient along z_B", _AERO, positive=False, default=0.0
    ),
    ParameterSpec(
        "aero",
        "k_d",
        "N/((m/s)*(rad/s))",
        "rotor drag (H force) in the rotor plane, H_i = -Omega_i K v_i",
        _AERO,
        positive=False,
        default=0.0,
    ),
    ParameterSpec(
        "aero",
        "k_z",
        "N/((m/s)*(rad/s))",
        "rotor induced-inflow drag along z_B (K = diag(k_d, k_d, k_z))",
        _AERO,
        positive=False,
        default=0.0,
    ),
    ParameterSpec(
        "aero",
        "k_flap",
        "N*m/((m/s)*(rad/s))",
        "blade flapping moment, M_i = +k_flap Omega_i (v_i x z_B): nose up into the airflow",
        _AERO,
        positive=False,
        default=0.0,
    ),
    ParameterSpec(
        "aero",
        "k_h",
        "N/(m/s)^2",
        "translational lift, T_i = b Omega_i^2 + k_h (v_i,x^2 + v_i,y^2)",
        _AERO,
        positive=False,
        default=0.0,
    ),
    ParameterSpec("aero", "w_x", "m/s", "wind velocity, inertial x", _AERO, positive=False, default=0.0, signed=True),
    ParameterSpec("aero", "w_y", "m/s", "wind velocity, inertial y", _AERO, positive=False, default=0.0, signed=True),
    ParameterSpec(
        "aero", "w_z", "m/s", "wind velocity, inertial z (up)", _AERO, positive=False, default=0.0, signed=True
    ),
)
AERO_COEFFICIENTS: tuple[str, ...] = ("c_Dx", "c_Dy", "c_Dz", "k_d", "k_z", "k_flap", "k_h")
WIND_KEYS: tuple[str, ...] = ("w_x", "w_y", "w_z")
# The file's form of the wind: [aero] wind = [wx, wy, wz], read into the three WIND_KEYS (the
# names of the runtime parameters).  The three keys are accepted in a file too, but not both forms.
WIND = "wind"


NUMERIC_PARAMETERS: tuple[ParameterSpec, ...] = (
    ParameterSpec("body", "g", "m/s^2", "gravitational acceleration", "Table I"),
    ParameterSpec("body", "m", "kg", "vehicle mass", "Table I"),
    ParameterSpec("body", "Ix", "kg*m^2", "inertia about x_B", "Table I"),
    ParameterSpec("body", "Iy", "kg*m^2", "inertia about y_B", "Table I"),
    ParameterSpec("body", "Iz", "kg*m^2", "inertia about z_B", "Table I"),
    *(
        ParameterSpec(
            "body",
            f"I{a}{b}",
            "kg*m^2",
            f"product of inertia: the ({a},{b}) entry of the inertia tensor, -integral {a} {b} dm",
            "not in the paper",
            positive=False,
            default=0.0,
            signed=True,
        )
        for a, b in ("xy", "xz", "yz")
    ),
    # Required with frame = "plus" | "x"; absent with [[rotor]] tables (ARM_LENGTH, _rotor_tables).
    ParameterSpec("body", "l", "m", "arm length, rotor axis to centre of mass", "Table I"),
    ParameterSpec("propeller", "D", "m", "propeller diameter", "Table II"),
    ParameterSpec("propeller", "CT", "", "thrust coefficient, T = CT rho n^2 D^4, n in rev/s", "Table II"),
    ParameterSpec("propeller", "CP", "", "power coefficient, P = CP rho n^3 D^5, n in rev/s", "Table II"),
    ParameterSpec("propeller", "rho", "kg/m^3", "air density", "Table II"),
    ParameterSpec(
        "propeller", "J", "kg*m^2", "propeller inertia about its axis", "not in the paper", positive=False, default=0.0
    ),
    ParameterSpec("motor", "V_nom", "V", "nominal voltage", "Table III"),
    ParameterSpec("motor", "rated_speed", "rad/s", "rated speed", "Table III"),
    ParameterSpec("motor", "no_load_speed", "rad/s", "no-load speed at V_nom", "Table III"),
    ParameterSpec("motor", "R", "ohm", "terminal resistance", "Table III"),
    ParameterSpec("motor", "L", "H", "terminal inductance", "Table III", positive=False),
    ParameterSpec("motor", "Ke", "V*s/rad", "back-EMF constant", "Table III"),
    ParameterSpec("motor", "Kt", "N*m/A", "torque constant", "Table III"),
    ParameterSpec("motor", "Jr", "kg*m^2", "rotor inertia of the motor", "Table III", positive=False),
    ParameterSpec(
        "motor",
        "tau",
        "s",
        "rotor-speed lag of speed_command and motor_command inputs",
        "Table III, hover",
        default_formula=(
            "J_rot/(Kt*Ke/R + 2*d*Omega_hover), Omega_hover = sqrt(m*g/sum(b_i*a_i,z)), every rotor at one "
            "speed (sqrt(m*g/(N*b)) for N rotors along z_B: their rms hover speed; the slowest rotor's where "
            "rotors have their own coefficients)"
        ),
    ),
    # Normalised motor commands (motor_command inputs, docs/conventions.md "Motor commands").
    ParameterSpec(
        "motor",
        "full_speed",
        "rad/s",
        "rotor speed at a normalised command of 1 (motor_command inputs)",
        "Table III, V_nom",
        default_formula="Omega_max, the steady speed at V_nom: Kt (V_nom - Ke Omega)/R = d Omega^2",
    ),
    ParameterSpec(
        "motor",
        "thrust_model_factor",
        "",
        "the steady thrust at a normalised command u is T_full (f u^2 + (1 - f) u), PX4's THR_MDL_FAC "
        "(motor_command inputs)",
        "not in the paper",
        positive=False,
        default=1.0,
        maximum=1.0,
    ),
    *AERO_PARAMETERS,
)

SPEC_BY_KEY: Mapping[str, ParameterSpec] = MappingProxyType({s.key: s for s in NUMERIC_PARAMETERS})

# The choices of each option: the one source (the loader, the studies and the tests read them).
ROTATIONS: tuple[str, ...] = tuple(ROTATIONAL_FORMS)
FRAMES: tuple[str, ...] = ("plus", "x")
# The frame of a file that lists its rotors as [[rotor]] tables (not a value a file may give).
ROTOR_TABLE_FRAME = "rotors"
ROTOR_SECTION = "rotor"
ARM_LENGTH = "l"  # the shorthand frames' one geometric key
INPUT_MODE_NAMES: tuple[str, ...] = tuple(INPUT_MODES)


@dataclass(frozen=True)
class ModelOptions:
    """The ``[model]`` table: which formulation, inputs and frame to derive (docs/conventions.md)."""

    rotation: str = "paper"
    inputs: str = "speed"
    frame: str = "plus"
    inductance: bool = False
    # Not a file key: how many rotors the airframe has (4 for the shorthand frames, else the
    # number of [[rotor]] tables, whose frame is ROTOR_TABLE_FRAME).
    n_rotors: int = field(default=4, metadata={"file": False})

    @property
    def mode(self) -> InputMode:
        """The input mode object (:mod:`quadgen.model.input_modes`) of ``inputs`` and its options."""
        return input_mode(self)

    @property
    def form(self) -> RotationalForm:
        """The rotational formulation object (:mod:`quadgen.model.rotational_forms`) of ``rotation``."""
        return rotational_form(self.rotation)

    def text(self, separator: str = " ") -> str:
        """``rotation=paper inputs=voltage frame=plus inductance=true``: the configuration as
        printed by the build summary, ``quadgen trim``, ``quadgen show`` and the C banner.
        A mode's own options (the inductance of the voltage mode) follow ``frame``; an airframe
        of ``[[rotor]]`` tables reads ``frame=rotors n_rotors=6``."""
        frame = [("frame", self.frame)]
        if self.frame == ROTOR_TABLE_FRAME:
            frame.append(("n_rotors", str(self.n_rotors)))
        items = (("rotation", self.rotation), ("inputs", self.inputs), *frame, *self.mode.option_items())
        return separator.join(f"{k}={v}" for k, v in items)


# The [codegen] table (how the C is emitted) as the file gives it: its keys and their defaults,
# the values of the shipped preset.  quadgen.codegen.options owns what they mean and checks them
# (a C identifier, the unrolled sub-steps, the C type); this module only reads and carries them.
CODEGEN_DEFAULTS: Mapping[str, object] = MappingProxyType({"prefix": "quadrotor", "substeps": 1, "real": "double"})


OPTION_CHOICES: Mapping[str, tuple] = MappingProxyType(
    {
        "model.rotation": ROTATIONS,
        "model.inputs": INPUT_MODE_NAMES,
        "model.frame": FRAMES,
        "model.inductance": (False, True),
    }
)

# Every option key and its default: the field defaults of ModelOptions and CODEGEN_DEFAULTS, which
# are the values of the shipped preset (a test checks this).  Every option may be omitted.
_OPTION_DEFAULTS = {
    **{f"model.{f.name}": f.default for f in dataclasses.fields(ModelOptions) if f.metadata.get("file", True)},
    **{f"codegen.{key}": value for key, value in CODEGEN_DEFAULTS.items()},
}

SCHEMA_KEYS: tuple[str, ...] = tuple([f"{s.section}.{s.key}" for s in NUMERIC_PARAMETERS] + list(_OPTION_DEFAULTS))

# The short names that :meth:`Parameters.replace` takes, each with its ``section.key``
# (``wind`` too, which stands for the three WIND_KEYS).
_REPLACE_KEYS: Mapping[str, str] = MappingProxyType({k.split(".")[1]: k for k in SCHEMA_KEYS})
# The keys a file may have: the schema's and the wind array.
FILE_KEYS: tuple[str, ...] = (*SCHEMA_KEYS, f"aero.{WIND}")

# Self-consistency checks that warn: relative difference allowed.
KE_KT_TOLERANCE = 1e-3
NO_LOAD_TOLERANCE = 0.10


@dataclass(frozen=True)
class DerivedQuantity:
    """A value computed from the primary parameters, with its unit and formula."""

    name: str
    value: float
    unit: str
    formula: str


@dataclass(frozen=True)
class Parameters:
    """A validated parameter file, every number in SI units.

    Attributes
    ----------
    source : str
        What the set is, as shown in ``quadgen show``, the C header and ``model.json``: the
        file's path (or ``preset:paper`` for the shipped default), followed by
        ``with k = v, ...`` once :meth:`replace` has changed a value.
    sha256 : str
        Hash of the bytes of ``file``, the file as read, before any :meth:`replace`.
    options : ModelOptions
    codegen : Mapping[str, object]
        The ``[codegen]`` table as written, with ``CODEGEN_DEFAULTS`` for the keys it omits;
        :func:`quadgen.codegen.options.codegen_options` checks it and is how the C reads it.
    values : Mapping[str, float]
        Primary numeric parameters by key (``m``, ``Ix``, ``CT``, ...), SI units.
    file : str
        The file's path, or ``preset:paper``, without the changes.
    computed : tuple[str, ...]
        The keys that were absent and whose value was computed from the others
        (``ParameterSpec.default_formula``, e.g. ``tau``); they are computed again after a
        :meth:`replace` that does not set them.
    changes : tuple[tuple[str, object], ...]
        ``(key, value)`` for every key whose value :meth:`replace` changed from the file's,
        in schema order; numbers in SI units.  Empty for a set read from a file.
    rotors : tuple[RotorGeometry, ...]
        The file's ``[[rotor]]`` tables (:mod:`quadgen.model.airframe`); empty for the
        shorthand frames ``plus`` and ``x``, whose rotors :attr:`geometry` expands.
    """

    source: str
    sha256: str
    options: ModelOptions
    codegen: Mapping[str, object] = field(repr=False)
    values: Mapping[str, float] = field(repr=False)
    file: str = ""
    changes: tuple[tuple[str, object], ...] = ()
    computed: tuple[str, ...] = ()
    rotors: tuple[RotorGeometry, ...] = ()

    def __getitem__(self, key: str) -> float:
        return self.values[key]

    def __reduce__(self):
        """Picklable (the values are a read-only mapping, which pickle refuses): the fields, with
        the values as a dict; unpickling makes them read-only again.  Dask sends sets this way."""
        state = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        state["values"], state["codegen"] = dict(self.values), dict(self.codegen)
        return (_restore_parameters, (state,))

    @functools.cached_property
    def fingerprint(self) -> str:
        """sha256 of the set's content (every value, option and rotor, as a table of SI numbers):
        equal for equal sets however they were made, so a cache can key on it."""
        return hashlib.sha256(json.dumps(_as_table(self), sort_keys=True).encode()).hexdigest()

    @property
    def provenance(self) -> str:
        """The set as generated files name it: :attr:`source` with the file's path reduced to its
        name (``my.toml with m = 0.7``), so the same file gives the same bytes however its path
        is written; :attr:`sha256` identifies the content.  Messages keep :attr:`source`."""
        if not self.file or self.file.startswith("preset:") or not self.source.startswith(self.file):
            return self.source
        return Path(self.file).name + self.source[len(self.file) :]

    def origin(self, key: str) -> str:
        """Where the value of ``key`` comes from, for ``show``, the C header and ``model.json``:
        ``replace()`` for a value changed in Python, ``computed`` for a key the file leaves to its
        formula (``tau``), the schema's source (``Table I``) where the value is the paper
        vehicle's (or the schema default's), else ``this file`` (a user's own value is
        not the paper's)."""
        spec = SPEC_BY_KEY[key]
        if key in dict(self.changes):
            return "replace()"
        if key in self.computed:
            return "computed"
        paper = _paper_values()
        reference = spec.default if spec.default is not None and key not in paper else paper.get(key)
        if reference is not None and math.isclose(self.values[key], reference, rel_tol=1e-12, abs_tol=0.0):
            return spec.source
        return "this file"

    # --- derived values (docs/conventions.md "From CT and CP to b and d", "Motor model") ---------------
    @property
    def b(self) -> float:
        """Thrust factor per (rad/s)^2 [N s^2]: b = CT rho D^4 / (2 pi)^2 (docs/conventions.md)."""
        v = self.values
        return v["CT"] * v["rho"] * v["D"] ** 4 / (2 * math.pi) ** 2

    @property
    def d(self) -> float:
        """Drag-torque factor per (rad/s)^2 [N m s^2]: d = CP rho D^5 / (2 pi)^3 (docs/conventions.md)."""
        v = self.values
        return v["CP"] * v["rho"] * v["D"] ** 5 / (2 * math.pi) ** 3

    @property
    def geometry(self) -> tuple[RotorGeometry, ...]:
        """Every rotor's position [m], axis and spin: the ``[[rotor]]`` tables, or the four
        rotors of the shorthand frame (:func:`quadgen.model.airframe.shorthand_rotors`)."""
        if self.rotors:
            return self.rotors
        return airframe.shorthand_rotors(self.options.frame, self.values[ARM_LENGTH])

    @property
    def n_rotors(self) -> int:
        """How many rotors the airframe has."""
        return self.options.n_rotors

    @property
    def is_shorthand_frame(self) -> bool:
        """Whether the rotors are the paper's four of ``frame = "plus" | "x"`` with ``l``."""
        return not self.rotors

    def inertia_tensor(self):
        """The 3 x 3 inertia tensor [kg m^2] about the centre of mass, body axes (NumPy)."""
        import numpy as np

        v = self.values
        return np.array([[v["Ix"], v["Ixy"], v["Ixz"]], [v["Ixy"], v["Iy"], v["Iyz"]], [v["Ixz"], v["Iyz"], v["Iz"]]])

    @functools.cached_property
    def rotor_coefficients(self) -> tuple[airframe.RotorCoefficients, ...]:
        """Each rotor's b [N s^2], d [N m s^2] and J_rot [kg m^2], in :attr:`geometry` order: its
        table's own where it gives them, else the airframe's (:func:`quadgen.model.airframe.rotor_coefficients`)."""
        return tuple(airframe.rotor_coefficients(r, self.values) for r in self.geometry)

    def rotor(self, index: int | None) -> airframe.RotorCoefficients:
        """The coefficients of rotor ``index`` (1..N), or of the airframe's default rotor
        (``[propeller]`` and ``[motor]``) for ``index=None``."""
        if index is None:
            return airframe.RotorCoefficients(self.b, self.d, self.J_rot)
        return self.rotor_coefficients[index - 1]

    @property
    def has_uniform_rotors(self) -> bool:
        """Whether every rotor has the airframe's coefficients (no ``[[rotor]]`` table gives its own)."""
        return not any(r.coefficients for r in self.rotors)

    def effectiveness(self):
        """E (6 x N) with [F; M] = E (b_i Omega_i^2), per newton of rotor thrust, body axes
        (:func:`quadgen.model.airframe.effectiveness_matrix`)."""
        c = self.rotor_coefficients
        return airframe.effectiveness_matrix(self.geometry, [r.b for r in c], [r.d for r in c])

    @property
    def aero(self) -> bool:
        """Whether the model has the aerodynamic terms: some ``[aero]`` coefficient is non-zero
        (docs/conventions.md "Aerodynamic effects").  With every coefficient 0 the equations are those of
        the model without them, and the wind is not a parameter of f."""
        return any(self.values[k] != 0.0 for k in AERO_COEFFICIENTS)

    def without_aero(self, **changes) -> Parameters:
        """The same vehicle in still air without aerodynamic terms (every ``[aero]`` coefficient
        and the wind 0), with ``changes`` (as :meth:`replace`): for the studies whose closed forms
        are those of the rigid body, and which fly the paper form too."""
        return self.replace(**{k: 0.0 for k in (*AERO_COEFFICIENTS, *WIND_KEYS)}, **changes)

    @property
    def J_rot(self) -> float:
        """Whole rotating inertia of one rotor [kg m^2]: motor Jr plus propeller J."""
        return self.values["Jr"] + self.values["J"]

    def derived(self) -> tuple[DerivedQuantity, ...]:
        """The derived quantities, each with unit and formula, in a fixed order."""
        v = self.values
        tau_e = v["L"] / v["R"]
        tau_m = self.J_rot * v["R"] / (v["Kt"] * v["Ke"])
        return (
            DerivedQuantity("b", self.b, "N*s^2", "CT*rho*D^4/(2*pi)^2"),
            DerivedQuantity("d", self.d, "N*m*s^2", "CP*rho*D^5/(2*pi)^3"),
            DerivedQuantity("J_rot", self.J_rot, "kg*m^2", "Jr + J"),
            DerivedQuantity("tau_e", tau_e, "s", "L/R (electrical time constant)"),
            DerivedQuantity("tau_m", tau_m, "s", "J_rot*R/(Kt*Ke) (mechanical time constant)"),
            DerivedQuantity("weight", v["m"] * v["g"], "N", "m*g"),
        )

    def replace(self, **changes) -> Parameters:
        """A copy with model options, codegen options or numeric values changed.

        Keys are the names inside their sections (``m``, ``inputs``, ``substeps``, ...); a
        number may carry a unit as in a file (``m="2 kg"``).  The wind is ``wind=[wx, wy, wz]``,
        as in a file, or its components ``w_x``, ``w_y``, ``w_z`` (recorded by those names).  The new set is validated by
        the same code as a file, so a bad value raises the :class:`ParameterError` the file
        would give.  Options that depend on each other change together, for example
        ``replace(inputs="speed", inductance=False)`` on a set with modelled inductance.
        The changed keys are recorded in ``changes`` and ``source``; ``sha256`` stays that of
        the file.

        Raises
        ------
        ParameterError
            For an unknown key or an invalid value.
        """
        table = _as_table(self)
        if WIND in changes:  # the array replaces the three components (and clashes with any of them given)
            for key in WIND_KEYS:
                del table["aero"][key]
        for key, value in changes.items():
            if key not in _REPLACE_KEYS and key != WIND:
                raise ParameterError(
                    self.source, key, value, f"unknown key{_nearest(key, sorted([*_REPLACE_KEYS, WIND]))}"
                )
            section, name = _REPLACE_KEYS[key].split(".") if key != WIND else ("aero", WIND)
            table[section][name] = value
        new = _from_table(table, self.source, self.sha256)
        merged = dict(self.changes)
        keys = [k for k in changes if k != WIND] + (list(WIND_KEYS) if WIND in changes else [])
        merged.update((k, _value_of(new, k)) for k in keys if _differs(_value_of(new, k), _value_of(self, k)))
        recorded = tuple((k, merged[k]) for k in _REPLACE_KEYS if k in merged)
        return dataclasses.replace(new, source=_describe(self.file, recorded), file=self.file, changes=recorded)


# ----------------------------------------------------------------------------------------------
def _restore_parameters(state: dict) -> Parameters:
    return Parameters(
        **{**state, "values": MappingProxyType(state["values"]), "codegen": MappingProxyType(state["codegen"])}
    )


@functools.lru_cache(maxsize=1)
def _paper_values() -> Mapping[str, float]:
    """The paper vehicle's values (the shipped preset, Tables I-III), against which
    :meth:`Parameters.origin` tells the paper's numbers from a user's."""
    return load_parameters(PRESET_NAME).values


def preset_path(name: str = PRESET_NAME) -> Path:
    """Path of a shipped preset (default: the paper's Tables I-III)."""
    return Path(str(resources.files("quadgen.model.presets").joinpath(f"{name}.toml")))


def preset_of(path: str | Path | None) -> str | None:
    """The preset a ``--params`` value names, or None for a file.

    ``preset:NAME`` always names a preset; a bare ``NAME`` of a shipped preset (``aero``) does
    when no file of that name exists (a file wins; a folder of that name, such as the output of
    ``quadgen build --out aero``, does not).  ``None`` is the default preset.
    """
    if path is None:
        return PRESET_NAME
    text = str(path)
    if text.startswith("preset:"):
        return text.removeprefix("preset:")
    if text in preset_names() and not Path(text).is_file():
        return text
    return None


def load_parameters(path: str | Path | None = None) -> Parameters:
    """Read and validate a parameter file; ``None`` reads the default preset, and
    ``"preset:NAME"`` or a bare preset name (:func:`preset_of`) a shipped preset.

    Raises
    ------
    ParameterError
        For any invalid content; the message names the file, the key and the value.
    """
    name = preset_of(path)
    if name is not None:
        if name not in preset_names():
            raise ParameterError(str(path), "", NO_VALUE, "no such preset; valid: " + ", ".join(preset_names()))
        raw = preset_path(name).read_bytes()
        source = f"preset:{name}"
    else:
        source = str(path)
        raw = _read_parameter_file(path, source)
    try:
        # A UTF-8 byte-order mark (some Windows editors write one) is not part of the TOML.
        table = tomllib.loads(raw.decode("utf-8").removeprefix("\ufeff"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ParameterError(source, "", NO_VALUE, f"not valid TOML: {exc}") from None
    return parse_parameters(table, source, hashlib.sha256(raw).hexdigest())


MAX_PARAMETER_FILE_BYTES = 1 << 20  # [bytes] a parameter file is a few kB; anything near this is not one


def _read_parameter_file(path, source: str) -> bytes:
    """The bytes of a parameter file: a regular file of at most MAX_PARAMETER_FILE_BYTES.

    An empty path, a folder, a device or a pipe (``/dev/zero`` would be read for ever) is refused
    before it is read, in one line naming it.
    """
    if str(path) == "":
        raise ParameterError("''", "", NO_VALUE, "the path is empty; give a parameter file (.toml)")
    file = Path(path)
    try:
        info = file.stat()
    except OSError as exc:
        raise ParameterError(source, "", NO_VALUE, f"cannot read the file ({exc.strerror})") from None
    if not stat.S_ISREG(info.st_mode):
        kind = "a folder" if stat.S_ISDIR(info.st_mode) else "not a regular file"
        raise ParameterError(source, "", NO_VALUE, f"is {kind}; give a parameter file (.toml)")
    if info.st_size > MAX_PARAMETER_FILE_BYTES:
        raise ParameterError(
            source,
            "",
            NO_VALUE,
            f"is {info.st_size} bytes, more than a parameter file ({MAX_PARAMETER_FILE_BYTES} at most)",
        )
    try:
        return file.read_bytes()
    except OSError as exc:
        raise ParameterError(source, "", NO_VALUE, f"cannot read the file ({exc.strerror})") from None


def parse_parameters(table: Mapping, source: str, sha256: str = "") -> Parameters:
    """Validate an already-parsed TOML table (see :func:`load_parameters`).

    Warns (:class:`QuadgenWarning`) about motor data that disagree with themselves.
    """
    params = _from_table(table, source, sha256)
    _warn_inconsistencies(params)
    return params


# The values of the keys that may be absent (ParameterSpec.default_formula), from a set whose
# other values are read: each the formula of its spec.
_COMPUTED_DEFAULTS = {"tau": motor.time_constant, "full_speed": motor.full_command_speed}


def _from_table(table: Mapping, source: str, sha256: str) -> Parameters:
    """Every check of a file or of :meth:`Parameters.replace`: one code path for both."""
    _reject_unknown_keys(table, source)
    wind = table.get("aero", {}).get(WIND)
    table = _wind_components(table, source)
    rotors = _rotor_tables(table, source)
    values = {}
    computed = []
    for spec in NUMERIC_PARAMETERS:
        key = f"{spec.section}.{spec.key}"
        section = table.get(spec.section, {})
        if rotors and spec.key == ARM_LENGTH:  # the rotor tables place every rotor (checked above)
            continue
        if spec.key not in section:
            if spec.default_formula:
                computed.append(spec.key)
                continue
            if spec.default is None:
                raise ParameterError(
                    source, key, NO_VALUE, f"missing; it is required ({spec.description}, {_unit_text(spec.unit)})"
                )
            values[spec.key] = spec.default
            continue
        values[spec.key] = _to_si(section[spec.key], spec, source)

    opts = {}
    for key, default in _OPTION_DEFAULTS.items():
        section_name, name = key.split(".")
        section = table.get(section_name, {})
        opts[name] = _check_option(key, section[name], source) if name in section else default
    if rotors:
        opts.update(frame=ROTOR_TABLE_FRAME, n_rotors=len(rotors))

    params = Parameters(
        source=source,
        sha256=sha256,
        options=ModelOptions(**{f.name: opts[f.name] for f in dataclasses.fields(ModelOptions) if f.name in opts}),
        codegen=MappingProxyType({key: opts[key] for key in CODEGEN_DEFAULTS}),
        values=MappingProxyType(values),
        file=source,
        rotors=rotors,
    )
    if computed:  # from the primary values, which are all read and checked by now
        values.update((k, float(_COMPUTED_DEFAULTS[k](params))) for k in computed)
        params = dataclasses.replace(params, values=MappingProxyType(values), computed=tuple(computed))
    _validate_whole(params, wind)
    return params


def _rotor_tables(table: Mapping, source: str) -> tuple[RotorGeometry, ...]:
    """The ``[[rotor]]`` tables, read and checked (:func:`quadgen.model.airframe.parse_rotor_tables`),
    or () where the file uses the shorthand ``frame`` and ``l``; both at once is an error."""
    if ROTOR_SECTION not in table:
        return ()
    for section, key in (("model", "frame"), ("body", ARM_LENGTH)):
        if key in table.get(section, {}):
            raise ParameterError(
                source,
                f"{section}.{key}",
                table[section][key],
                "given together with [[rotor]] tables; the tables place every rotor, so remove "
                f"{section}.{key} (frame and l are the shorthand of the paper's four rotors)",
            )
    spec = ParameterSpec("rotor", "position", "m", "rotor position, body axes", "", positive=False, signed=True)

    def length(value, key: str) -> float:
        return _to_si(value, dataclasses.replace(spec, key=key.split(".", 1)[1]), source)

    def coefficient(value, key: str) -> float:
        where, name = key.split(".", 1)
        unit, what = airframe.ROTOR_COEFFICIENTS[name]
        own = ParameterSpec(ROTOR_SECTION, name, unit, what, "", positive=name != "J")
        try:
            return _to_si(value, own, source)
        except ParameterError as exc:  # name the rotor: rotor[3].CT
            raise ParameterError(source, key, value, exc.reason) from None

    return airframe.parse_rotor_tables(table[ROTOR_SECTION], source, length, coefficient)


def _wind_components(table: Mapping, source: str) -> Mapping:
    """The table with ``[aero] wind = [wx, wy, wz]`` read into its components ``w_x, w_y, w_z``
    (SI); a table without ``wind`` as it is."""
    aero = table.get("aero", {})
    if WIND not in aero:
        return table
    wind, key = aero[WIND], f"aero.{WIND}"
    given = [f"aero.{k}" for k in WIND_KEYS if k in aero]
    if given:
        raise ParameterError(
            source,
            key,
            wind,
            f"given together with {', '.join(given)}; write the wind once, "
            "as wind = [wx, wy, wz] or as the keys w_x, w_y, w_z",
        )
    if not isinstance(wind, (list, tuple)) or len(wind) != len(WIND_KEYS):
        raise ParameterError(
            source,
            key,
            wind,
            "must be an array of three velocities [wx, wy, wz] "
            "(inertial, [m/s]), each a number or a string with a unit",
        )
    components = {}
    for name, axis, item in zip(WIND_KEYS, "xyz", wind):
        try:
            components[name] = _to_si(item, SPEC_BY_KEY[name], source)
        except ParameterError as exc:
            raise ParameterError(
                source, key, list(wind), f"its {axis} component {toml_literal(item)}: {exc.reason}"
            ) from None
    return {**table, "aero": {**{k: v for k, v in aero.items() if k != WIND}, **components}}


def _as_table(params: Parameters) -> dict:
    """The set as a TOML table of SI numbers, which :func:`_from_table` reads back unchanged."""
    table: dict = {}
    for short, key in _REPLACE_KEYS.items():
        section = key.split(".")[0]
        if params.rotors and short in ("frame", ARM_LENGTH):  # the rotor tables stand for both
            continue
        if short not in params.computed:  # absent in the file: computed again from the new values
            table.setdefault(section, {})[short] = _value_of(params, short)
    if params.rotors:
        table[ROTOR_SECTION] = [r.as_table() for r in params.rotors]
    return table


def _value_of(params: Parameters, short: str):
    section = _REPLACE_KEYS[short].split(".")[0]
    if section == "model":
        return getattr(params.options, short)
    if section == "codegen":
        return params.codegen[short]
    return params.values[short]


def _differs(a, b) -> bool:
    """Whether a replaced value is a change: by type too, since ``true == 1`` in Python and a
    ``substeps = true`` must be recorded (and refused) as written."""
    return (type(a), a) != (type(b), b)


def _describe(file: str, changes: tuple[tuple[str, object], ...]) -> str:
    """``file with k = v, ...``: the set's name once values are changed (byte-stable text)."""
    if not changes:
        return file
    return f"{file} with " + ", ".join(f"{k} = {toml_literal(v)}" for k, v in changes)


# ----------------------------------------------------------------------------------------------
def _unit_text(unit: str) -> str:
    return f"[{unit}]" if unit else "[dimensionless]"


def _reject_unknown_keys(table: Mapping, source: str) -> None:
    sections = sorted({k.split(".")[0] for k in FILE_KEYS} | {ROTOR_SECTION})
    for name, section in table.items():
        if name == ROTOR_SECTION:  # an array of tables, read by _rotor_tables
            continue
        if name not in sections:
            raise ParameterError(source, name, NO_VALUE, f"unknown section{_nearest(name, sections)}")
        if not isinstance(section, dict):
            raise ParameterError(source, name, section, "must be a table ([" + name + "])")
        valid = sorted(k.split(".")[1] for k in FILE_KEYS if k.startswith(name + "."))
        for key in section:
            if key not in valid:
                raise ParameterError(
                    source, f"{name}.{key}", section[key], f"unknown key{_nearest(key, valid, prefix=name + '.')}"
                )


def _nearest(word: str, candidates, prefix: str = "") -> str:
    close = difflib.get_close_matches(word, candidates, n=1, cutoff=0.5)
    if not close:
        close = [c for c in candidates if c.lower() == word.lower()]
    if close:
        return f"; did you mean '{prefix}{close[0]}'?"
    return "; valid: " + ", ".join(prefix + c for c in candidates)


def _to_si(value, spec: ParameterSpec, source: str) -> float:
    key = f"{spec.section}.{spec.key}"
    unit = _unit_text(spec.unit)
    if isinstance(value, bool) or not isinstance(value, (numbers.Real, str)):
        raise ParameterError(source, key, value, f"must be a number or a string with a unit, in {unit}")
    if isinstance(value, str):
        if spec.unit and _is_plain_number(value):
            raise ParameterError(
                source,
                key,
                value,
                f'no unit was given; write {float(value)!r} (SI, {unit}) or "{value.strip()} {spec.unit}"',
            )
        outcome = _text_in_unit(value, spec.unit)
        if outcome[0] == "not a quantity":
            raise ParameterError(source, key, value, f"not a number with a unit (expected {unit})")
        if outcome[0] == "dimension":
            raise ParameterError(
                source, key, value, f"unit of the wrong dimension: {outcome[1]} cannot be converted to {unit}"
            )
        if outcome[0] == "frequency":
            raise ParameterError(
                source,
                key,
                value,
                f"{outcome[1]} is a frequency, ambiguous for a rotation rate (pint reads 1 Hz as 1 rad/s, "
                "while a rotor at 1 Hz turns one revolution per second, 2 pi rad/s); write rps, rpm or rad/s",
            )
        number = outcome[1]
    else:
        number = float(value)
    if not math.isfinite(number):
        raise ParameterError(source, key, value, "must be finite (not NaN or inf)")
    if spec.positive and number <= 0:
        raise ParameterError(source, key, value, f"must be > 0 ({spec.description})")
    if number < 0 and not spec.signed:
        raise ParameterError(source, key, value, f"must be >= 0 ({spec.description})")
    if spec.maximum is not None and number > spec.maximum:
        raise ParameterError(source, key, value, f"must be <= {spec.maximum:g} ({spec.description})")
    return number


@functools.lru_cache(maxsize=4096)
def _text_in_unit(value: str, unit: str) -> tuple:
    """A parameter's text (``"0.53 kg"``) in ``unit`` (``spec.unit``), by pint: ``("ok", number)``,
    or the reason it is not, ``("not a quantity",)``, ``("dimension", its units)`` or
    ``("frequency", its units)`` (a frequency given for a rotation rate).  Cached: pint's parser
    is most of the time a parameter file takes to load, and the presets repeat their texts."""
    try:
        quantity = unit_registry().Quantity(value)
    except Exception:
        return ("not a quantity",)
    try:
        number = float(quantity.to(unit or "dimensionless").magnitude)
    except pint.DimensionalityError:
        return ("dimension", str(quantity.units))
    if _angle_exponent(unit) != 0 and _is_frequency(quantity.units):
        return ("frequency", str(quantity.units))
    return ("ok", number)


def _angle_exponent(unit) -> int:
    """The power of the angle in a unit (rad/s: 1, V*s/rad: -1, rpm: 1, N*s^2: 0)."""
    if not unit:
        return 0
    _factor, root = unit_registry().get_root_units(unit)
    return int(dict(root._units).get("radian", 0))


def _is_frequency(units) -> bool:
    """Whether a unit holds hertz without an angle (Hz, kHz, V/Hz; not rpm or rad/s): pint counts the
    radian as 1, so it would read Hz as rad/s one to one, where a rotation rate in Hz means
    revolutions per second.  1/s stays SI's rad/s."""
    names = list(units._units)  # {unit name: power}
    return any(name.endswith("hertz") for name in names) and _angle_exponent(units) == 0


def _is_plain_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _check_option(key: str, value, source: str):
    if key.startswith("codegen."):  # read as written; quadgen.codegen.options checks it
        return value
    choices = OPTION_CHOICES[key]
    if isinstance(value, bool) != isinstance(choices[0], bool) or value not in choices:
        valid = " | ".join(toml_literal(c) for c in choices)
        raise ParameterError(source, key, value, f"must be one of {valid}")
    return value


def _validate_whole(params: Parameters, wind=None) -> None:
    """Checks across keys: the input mode's rules (options that need each other, the motor
    values its states need; :meth:`InputMode.validate`), the rotational form's
    (:meth:`RotationalForm.validate`: the paper form's quadrotor in still air; a non-zero wind
    named as given, ``wind`` the array as written), and the inertia tensor."""
    source = params.source
    params.options.mode.validate(params)
    params.options.form.validate(params, wind)
    check_inertia_tensor(
        params.inertia_tensor(), lambda key, value, reason: ParameterError(source, f"body.{key}", value, reason)
    )


INERTIA_KEYS = {(0, 0): "Ix", (1, 1): "Iy", (2, 2): "Iz", (0, 1): "Ixy", (0, 2): "Ixz", (1, 2): "Iyz"}


def check_inertia_tensor(tensor, error, general: bool | None = None) -> None:
    """Raise ``error(key, value, reason)`` unless the 3 x 3 ``tensor`` [kg m^2] is that of a rigid
    body: positive definite, with principal moments satisfying the triangle inequality (each at
    most the sum of the other two).  The one check of the loader, of
    :func:`quadgen.codegen.functions.check_parameter_vector` and (in the same arithmetic) of the
    C's ``P_params_check``.

    ``general`` chooses the test: for principal axes (False; the default where every product is
    0) the triangle inequality of Ix, Iy, Iz, naming the moment that is too large; with products
    of inertia (True) the principal minors of I (positive definite) and of S = tr(I)/2 1 - I, the
    second moment of the mass (positive semidefinite: the triangle inequality of the principal
    moments), naming a product.
    """
    import numpy as np

    tensor = np.asarray(tensor, float)
    if general is None:
        general = bool(np.any(tensor - np.diag(np.diag(tensor))))
    if not general:
        moments = {"Ix": tensor[0, 0], "Iy": tensor[1, 1], "Iz": tensor[2, 2]}
        for big in moments:
            a, b = (k for k in moments if k != big)
            if moments[a] + moments[b] < moments[big]:
                raise error(
                    big,
                    float(moments[big]),
                    f"violates the triangle inequality of principal inertias: {a} + {b} = "
                    f"{moments[a] + moments[b]:g} < {big}; no rigid body has these inertias",
                )
        return
    places = {name: ij for ij, name in INERTIA_KEYS.items()}
    named = next((n for n in ("Ixy", "Ixz", "Iyz") if tensor[places[n]]), "Ixy")
    products = ", ".join(f"{n} = {tensor[places[n]]:g}" for n in ("Ixy", "Ixz", "Iyz"))
    if not inertia_tensor_is_positive_definite(tensor):
        raise error(
            named,
            float(tensor[places[named]]),
            f"with {products} the inertia tensor is not positive definite; no rigid body has these inertias",
        )
    if not inertia_tensor_has_a_mass_distribution(tensor):
        principal = np.linalg.eigvalsh(tensor)
        raise error(
            named,
            float(tensor[places[named]]),
            f"the principal moments {', '.join(f'{m:.4g}' for m in principal)} kg*m^2 (with {products}) violate "
            "the triangle inequality; no rigid body has these inertias",
        )


def inertia_tensor_is_positive_definite(I) -> bool:
    """I > 0 by its leading principal minors (Sylvester), in the arithmetic of the C checker."""
    m1 = I[0][0]
    m2 = I[0][0] * I[1][1] - I[0][1] * I[0][1]
    m3 = _det3(I)
    return bool(m1 > 0 and m2 > 0 and m3 > 0)


def inertia_tensor_has_a_mass_distribution(I) -> bool:
    """Whether S = tr(I)/2 1 - I, the second moment integral r r^T dm, is positive semidefinite:
    every principal minor >= 0.  For principal moments this is the triangle inequality (each
    at most the sum of the other two); the C checker computes the same minors in this order."""
    t = (I[0][0] + I[1][1] + I[2][2]) / 2
    S = [[t - I[0][0], -I[0][1], -I[0][2]], [-I[0][1], t - I[1][1], -I[1][2]], [-I[0][2], -I[1][2], t - I[2][2]]]
    minors = (
        S[0][0],
        S[1][1],
        S[2][2],
        S[0][0] * S[1][1] - S[0][1] * S[0][1],
        S[0][0] * S[2][2] - S[0][2] * S[0][2],
        S[1][1] * S[2][2] - S[1][2] * S[1][2],
        _det3(S),
    )
    return bool(all(m >= 0 for m in minors))


def _det3(A) -> float:
    return (
        A[0][0] * (A[1][1] * A[2][2] - A[1][2] * A[1][2])
        - A[0][1] * (A[0][1] * A[2][2] - A[1][2] * A[0][2])
        + A[0][2] * (A[0][1] * A[1][2] - A[1][1] * A[0][2])
    )


def _warn_rank_deficient(params: Parameters) -> None:
    """Warn where the rotors cannot set the controlled wrench independently: the rows of E an
    allocation controls (:func:`quadgen.model.airframe.controllable_rows`) have lower rank than
    their number.  A warning, not an error: such a vehicle is a valid model (it may still fall,
    or spin), and trim reports the rank again; the rotors at the centre of mass are named."""
    geometry = params.geometry
    rows = airframe.controllable_rows(geometry)
    matrix = params.effectiveness()[rows]
    rank = airframe.effectiveness_rank(matrix)
    if rank < matrix.shape[0]:
        at_centre = [r.index for r in geometry if math.hypot(*r.position) < airframe.SAME_POSITION_TOLERANCE]
        where = f"; rotor {', '.join(map(str, at_centre))} is at the centre of mass" if at_centre else ""
        controlled = "thrust and the three moments" if matrix.shape[0] == 4 else "the force and moment"
        warnings.warn(
            f"{params.source}: the {len(geometry)} rotors cannot set {controlled} independently "
            f"(effectiveness rank {rank} < {matrix.shape[0]}){where}",
            QuadgenWarning,
            stacklevel=4,
        )


# Values beyond any multirotor, from a 10 g micro drone to a 1,000 kg cargo vehicle: a value outside
# is most likely a unit slip ("25 furlong" for an arm) and gets a warning, not an error.
PLAUSIBLE = {
    "m": (0.005, 1000.0),
    "l": (0.01, 10.0),
    "D": (0.01, 5.0),
    "Ix": (1e-7, 1e4),
    "Iy": (1e-7, 1e4),
    "Iz": (1e-7, 1e4),
    "g": (1.0, 30.0),
    "rho": (0.01, 3.0),
    "V_nom": (1.0, 1000.0),
    "R": (1e-3, 100.0),
    "rated_speed": (10.0, 1e5),
    "no_load_speed": (10.0, 1e5),
}
ROTOR_POSITION_PLAUSIBLE = 10.0  # [m] from the centre of mass


def _warn_implausible(params: Parameters) -> None:
    v = params.values
    for key, (low, high) in PLAUSIBLE.items():
        if key in v and not low <= v[key] <= high:
            spec = SPEC_BY_KEY[key]
            warnings.warn(
                f"{params.source}: {spec.section}.{key} = {v[key]:g} {spec.unit} is outside any multirotor "
                f"({low:g} to {high:g} {spec.unit}); check its unit",
                QuadgenWarning,
                stacklevel=4,
            )
    for r in params.rotors:
        if math.hypot(*r.position) > ROTOR_POSITION_PLAUSIBLE:
            warnings.warn(
                f"{params.source}: rotor[{r.index}].position is {math.hypot(*r.position):g} m from the centre of "
                f"mass, beyond any multirotor ({ROTOR_POSITION_PLAUSIBLE:g} m); check its unit",
                QuadgenWarning,
                stacklevel=4,
            )


def _warn_inconsistencies(params: Parameters) -> None:
    v = params.values
    _warn_implausible(params)
    if params.rotors:
        _warn_rank_deficient(params)
    if abs(v["Ke"] - v["Kt"]) > KE_KT_TOLERANCE * max(v["Ke"], v["Kt"]):
        warnings.warn(
            f"{params.source}: motor.Ke = {v['Ke']:g} V*s/rad and motor.Kt = {v['Kt']:g} N*m/A differ; "
            "in SI units they should be equal for a DC motor",
            QuadgenWarning,
            stacklevel=3,
        )
    ideal = v["V_nom"] / v["Ke"]
    if abs(v["no_load_speed"] - ideal) > NO_LOAD_TOLERANCE * ideal:
        warnings.warn(
            f"{params.source}: motor.no_load_speed = {v['no_load_speed']:g} rad/s is far from "
            f"V_nom/Ke = {ideal:g} rad/s",
            QuadgenWarning,
            stacklevel=3,
        )
