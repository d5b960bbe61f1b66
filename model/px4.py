"""PX4 rotor geometry in and out: ``CA_ROTOR*`` parameters to ``[[rotor]]`` tables and back.

PX4's control allocator (``src/modules/control_allocator``, ``ActuatorEffectivenessRotors``)
describes rotor i by ``CA_ROTOR{i}_PX, PY, PZ`` [m] and ``AX, AY, AZ`` (the thrust direction,
normalised by PX4) in the body frame **FRD** (x forward, y right, z down), ``KM`` (the reaction
torque per unit thrust [m]: positive for a counter-clockwise rotor, negative for a clockwise one)
and ``CT`` (the thrust at full command [N]: thrust = CT u^2, u in [0, 1] the motor command).
Defaults where a line is absent: positions 0, axis (0, 0, -1) (up), KM 0.05, CT 6.5.

quadgen's body frame is FLU (x forward, y left, z up): a vector (x, y, z) in FRD is (x, -y, -z)
in FLU, positions and axes alike.  quadgen's rotor turns at spin * Omega * axis, and its drag
reaction on the body is -spin d Omega^2 axis; PX4's is -KM CT u^2 axis.  So

* spin = sign(KM) (KM > 0 is counter-clockwise seen from the side the thrust points to, spin +1);
* |KM| = d / b [m];
* CT = b Omega_full^2, with Omega_full [rad/s] the rotor speed at full command u = 1: PX4 does not
  describe it, so the user gives it (``--full-speed``, written as ``[motor] full_speed``), or the
  propeller of the base file stays.
* ``THR_MDL_FAC`` f, PX4's thrust model T = CT (f u^2 + (1 - f) u), is ``[motor]
  thrust_model_factor`` (the ``motor_command`` inputs, docs/conventions.md "Motor commands"),
  except PX4's default 0, which is not a measurement (the base file's stays, and the file says so).

PX4 does not describe the mass, the inertia, the propeller's diameter or the motor: those come
from a base parameter file (default: the paper's preset), and the written file says so.  Rotors
that differ in CT or |KM| get their own b and d in their tables (this needs Omega_full).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

from quadgen.model.airframe import DEFAULT_AXIS, MAX_ROTORS, RotorGeometry
from quadgen.model.errors import QuadgenError

# PX4's defaults (src/modules/control_allocator/module.yaml).
PX4_DEFAULTS = {"PX": 0.0, "PY": 0.0, "PZ": 0.0, "AX": 0.0, "AY": 0.0, "AZ": -1.0, "KM": 0.05, "CT": 6.5}
_FIELDS = ("PX", "PY", "PZ", "AX", "AY", "AZ", "KM", "CT")
# "param set-default NAME VALUE" (airframe files), "param set NAME VALUE", or "NAME VALUE" / "NAME,VALUE"
# / "NAME\tVALUE" (a parameter dump: QGroundControl's .params has "1\t1\tNAME\tVALUE\tTYPE").
_LINE = re.compile(r"(?:param\s+set(?:-default)?\s+)?(CA_ROTOR(?:_COUNT|\d+_[A-Z]+)|THR_MDL_FAC)[\s,=]+([-+0-9.eE]+)")
THRUST_MODEL_FACTOR = "THR_MDL_FAC"  # PX4's; quadgen's [motor] thrust_model_factor
# PX4's default THR_MDL_FAC, a thrust linear in the command, left to the user to tune: every parameter
# dump (and a ULog's) carries it, so the import takes it as unmeasured and keeps the base file's.
PX4_THRUST_MODEL_DEFAULT = 0.0


@dataclass(frozen=True)
class Px4Rotor:
    """One rotor as PX4 states it: FRD position [m], axis (as given), KM [m], CT [N]."""

    index: int  # PX4's, from 0
    position: tuple[float, float, float]
    axis: tuple[float, float, float]
    km: float
    ct: float


def _values(text: str, source: str) -> dict[str, float]:
    """Every ``CA_ROTOR_COUNT``, ``CA_ROTOR{i}_*`` and ``THR_MDL_FAC`` value of the text (anything
    else is ignored; a later value of a name wins, as in PX4)."""
    values: dict[str, float] = {}
    for line in text.splitlines():
        line = line.split("#", 1)[0]
        for match in _LINE.finditer(line):
            name, value = match.groups()
            try:
                values[name] = float(value)
            except ValueError:
                raise QuadgenError(f"{source}: {name} = {value!r}: not a number") from None
    return values


def read_thrust_model_factor(text: str, source: str) -> float | None:
    """PX4's ``THR_MDL_FAC`` of an airframe or parameter file, or None where it is not set.

    Raises
    ------
    QuadgenError
        A value outside [0, 1], PX4's range and quadgen's.
    """
    factor = _values(text, source).get(THRUST_MODEL_FACTOR)
    if factor is not None and not 0.0 <= factor <= 1.0:
        raise QuadgenError(f"{source}: {THRUST_MODEL_FACTOR} = {factor:g}: PX4's thrust model factor is in [0, 1]")
    return factor


def read_px4(text: str, source: str) -> tuple[Px4Rotor, ...]:
    """The rotors of a PX4 airframe or parameter file (every ``CA_ROTOR_COUNT`` and ``CA_ROTOR{i}_*``
    line; anything else is ignored, a later value of a name wins as in PX4).

    Raises
    ------
    QuadgenError
        No ``CA_ROTOR_COUNT``, a count outside 1..MAX_ROTORS, or a value that is not a number.
    """
    values = _values(text, source)
    if "CA_ROTOR_COUNT" not in values:
        raise QuadgenError(f"{source}: no CA_ROTOR_COUNT; not a PX4 multirotor airframe or parameter file")
    count = values["CA_ROTOR_COUNT"]
    if count != int(count) or not 1 <= count <= MAX_ROTORS:
        raise QuadgenError(f"{source}: CA_ROTOR_COUNT = {count:g}: quadgen takes 1 to {MAX_ROTORS} rotors")
    rotors = []
    for i in range(int(count)):
        field = {f: values.get(f"CA_ROTOR{i}_{f}", PX4_DEFAULTS[f]) for f in _FIELDS}
        rotors.append(
            Px4Rotor(
                i,
                (field["PX"], field["PY"], field["PZ"]),
                (field["AX"], field["AY"], field["AZ"]),
                field["KM"],
                field["CT"],
            )
        )
    return tuple(rotors)


def _frd_flu(v) -> tuple[float, float, float]:
    """FRD <-> FLU: (x, y, z) -> (x, -y, -z), its own inverse; 0 stays +0."""
    return (v[0] + 0.0, -v[1] + 0.0, -v[2] + 0.0)


def to_quadgen(rotors, source: str) -> tuple[RotorGeometry, ...]:
    """The ``[[rotor]]`` geometry (FLU, axes as PX4 gives them; quadgen normalises them when it
    reads the file) of PX4 rotors; quadgen's rotor i + 1 is PX4's rotor i.

    Raises
    ------
    QuadgenError
        A rotor with KM = 0 (no spin direction) or with a zero axis (PX4 ignores such a rotor).
    """
    out = []
    for r in rotors:
        if r.km == 0:
            raise QuadgenError(
                f"{source}: CA_ROTOR{r.index}_KM = 0: no spin direction (quadgen's rotors turn; give KM > 0 "
                "for counter-clockwise or < 0 for clockwise)"
            )
        if not any(r.axis):
            raise QuadgenError(f"{source}: CA_ROTOR{r.index}_A* = (0, 0, 0): a zero thrust axis")
        out.append(RotorGeometry(r.index + 1, _frd_flu(r.position), _frd_flu(r.axis), 1 if r.km > 0 else -1))
    return tuple(out)


def common_coefficients(rotors) -> tuple[float, float] | None:
    """(|KM| [m], CT [N]) where every rotor has the same, else None (rotors of their own)."""
    km = {abs(r.km) for r in rotors}
    ct = {r.ct for r in rotors}
    return (km.pop(), ct.pop()) if len(km) == 1 and len(ct) == 1 else None


def parameter_file(
    rotors,
    source: str,
    base_text: str,
    base_name: str,
    full_speed: float | None,
    thrust_model_factor: float | None = None,
) -> str:
    """The text of a quadgen parameter file: the PX4 rotors as ``[[rotor]]`` tables, everything PX4
    does not describe from ``base_text`` (a parameter file's text, without its frame, l and
    rotors), and, with ``full_speed`` [rad/s], the propeller's CT and CP set so that b and d are
    PX4's: b = CT_px4 / Omega_full^2, d = |KM| b, and ``[motor] full_speed``; with
    ``thrust_model_factor`` (PX4's THR_MDL_FAC), ``[motor] thrust_model_factor``.  The rotation form becomes the first that models
    any airframe ("exact") where the base's does not ("paper", the paper's quadrotor only)."""
    import tomllib

    from quadgen.model.parameter_text import parameter_file_text
    from quadgen.model.parameters import ModelOptions, parse_parameters
    from quadgen.model.rotational_forms import ROTATIONAL_FORMS

    geometry = to_quadgen(rotors, source)
    common = common_coefficients(rotors)
    if common is None and full_speed is None:
        kms = sorted({abs(r.km) for r in rotors})
        cts = sorted({r.ct for r in rotors})
        raise QuadgenError(
            f"{source}: the rotors have different |KM| ({', '.join(f'{k:g}' for k in kms)}) or CT "
            f"({', '.join(f'{c:g}' for c in cts)}); give --full-speed (the rotor speed at full command) "
            "to write each rotor's own b and d"
        )
    base = tomllib.loads(base_text)
    base.get("model", {}).pop("frame", None)
    base.get("body", {}).pop("l", None)
    base.pop("rotor", None)
    rotation = base.get("model", {}).get("rotation", ModelOptions.rotation)
    if rotation in ROTATIONAL_FORMS and not ROTATIONAL_FORMS[rotation].any_airframe:
        base.setdefault("model", {})["rotation"] = next(n for n, f in ROTATIONAL_FORMS.items() if f.any_airframe)
    notes = [
        f"# quadgen parameter file of the PX4 rotor geometry in {Path(source).name}",
        "# (quadgen import px4; PX4's FRD body frame turned into quadgen's FLU: y and z negated).",
        "# PX4 does not describe the mass, the inertia, the propeller or the motor: they are",
        f"# those of {base_name}.",
    ]
    own: dict[int, dict] = {}
    if common is None:  # each rotor its own b = CT / Omega_full^2 and d = |KM| b
        own = {
            g.index: {"b": r.ct / full_speed**2, "d": abs(r.km) * r.ct / full_speed**2}
            for g, r in zip(geometry, rotors)
        }
        notes.append(
            f"# Each rotor's b = CA_ROTOR*_CT / Omega_full^2 (Omega_full = {full_speed:g} rad/s) and d = |KM| b are in its"
        )
        notes.append("# table (the rotors differ in CT or |KM|); [propeller] is the base's.")
    elif full_speed is not None:
        km, ct = common
        props = parse_parameters(tomllib.loads(base_text), base_name)
        b = ct / full_speed**2
        d = km * b
        rho, diameter = props["rho"], props["D"]
        base.setdefault("propeller", {})["CT"] = b * (2 * math.pi) ** 2 / (rho * diameter**4)
        base["propeller"]["CP"] = d * (2 * math.pi) ** 3 / (rho * diameter**5)
        notes.append(
            f"# b = CA_ROTOR*_CT / Omega_full^2 = {ct:g} N / ({full_speed:g} rad/s)^2 and d = |KM| b = {km:g} m * b: the"
        )
        notes.append("# propeller's CT and CP below are set to give them with its D and rho.")
    else:
        km, ct = common
        notes.append(
            f"# PX4's CT = {ct:g} N and |KM| = {km:g} m are not used (no --full-speed): b and d are the base propeller's."
        )
    motor = base.setdefault("motor", {})
    if full_speed is not None:
        motor["full_speed"] = full_speed
    if thrust_model_factor == PX4_THRUST_MODEL_DEFAULT:
        notes.append(
            f"# THR_MDL_FAC = {thrust_model_factor:g} is PX4's default (a thrust linear in the command), which PX4"
        )
        notes.append("# leaves to be tuned: not used, [motor] thrust_model_factor is the base's.")
    elif thrust_model_factor is not None:
        motor["thrust_model_factor"] = thrust_model_factor
        notes.append(f"# [motor] thrust_model_factor is PX4's THR_MDL_FAC = {thrust_model_factor:g}.")
    rotor_tables = []
    for g in geometry:
        rotor = {"position": list(g.position)}
        if g.axis != DEFAULT_AXIS:
            rotor["axis"] = list(g.axis)
        rotor["spin"] = g.spin
        rotor.update(own.get(g.index, {}))
        rotor_tables.append(rotor)
    return parameter_file_text(
        [n.removeprefix("# ") for n in notes], base, rotor_tables, [f"PX4 rotor {g.index - 1}" for g in geometry]
    )


def px4_lines(params, full_speed: float) -> str:
    """``param set-default CA_ROTOR_COUNT`` and ``CA_ROTOR{i}_PX .. CT`` lines of a parameter set
    (FLU to FRD; KM = spin d / b; CT = b Omega_full^2, ``full_speed`` = Omega_full [rad/s] the rotor
    speed at full command), each rotor's own b and d where it has them, and ``THR_MDL_FAC``, the
    file's ``[motor] thrust_model_factor``."""
    lines = [
        f"# PX4 rotor geometry of {params.provenance} (quadgen export px4; FLU -> FRD: y and z negated).",
        f"# KM = d / b [m] with the rotor's spin; CT = b Omega_full^2 with Omega_full = {full_speed!r} rad/s",
        "# (the rotor speed at full command).  The effectiveness matrix PX4 computes from these is quadgen's.",
        f"param set-default CA_ROTOR_COUNT {len(params.geometry)}",
    ]
    for g, own in zip(params.geometry, params.rotor_coefficients):
        i = g.index - 1
        km, ct = own.d / own.b, own.b * full_speed**2
        (px, py, pz), (ax, ay, az) = _frd_flu(g.position), _frd_flu(g.axis)
        for name, value in (("PX", px), ("PY", py), ("PZ", pz), ("AX", ax), ("AY", ay), ("AZ", az)):
            lines.append(f"param set-default CA_ROTOR{i}_{name} {value!r}")
        lines.append(f"param set-default CA_ROTOR{i}_KM {g.spin * km!r}")
        lines.append(f"param set-default CA_ROTOR{i}_CT {ct!r}")
    lines.append(
        "# THR_MDL_FAC: PX4's thrust T = CT (f u^2 + (1 - f) u) of a command u, f = [motor] thrust_model_factor"
    )
    lines.append(f"param set-default {THRUST_MODEL_FACTOR} {params['thrust_model_factor']!r}")
    return "\n".join(lines) + "\n"
