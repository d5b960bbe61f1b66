"""A RotorPy ``quad_params`` module of a parameter set (``quadgen export rotorpy``).

RotorPy 3.0 (``rotorpy.vehicles.multirotor.Multirotor``) models N rotors that all thrust along
z_B with one thrust and one drag coefficient (``k_eta`` = b, ``k_m`` = d), a first-order motor lag
(``tau_m``), the aerodynamic terms of quadgen's ``[aero]`` table, and no rotor inertia.  The
export maps, in body FLU axes as both use:

* ``rotor_pos['r<i>']`` = r_i [m]; ``rotor_directions[i]`` = -s_i: RotorPy's yaw moment of rotor
  i is ``rotor_directions[i] k_m Omega_i^2``, quadgen's drag reaction -s_i d Omega_i^2;
* ``k_flap`` = -k_flap: RotorPy 3.0's flapping moment is -k_flap Omega_i (v_i x z_B), the
  opposite of the physical sign quadgen uses (docs/conventions.md "Aerodynamic effects"), so the
  exported coefficient gives RotorPy quadgen's moment;
* ``tau_m`` = ``[motor] tau``: RotorPy's rotors follow their commands as quadgen's
  ``speed_command`` inputs do;
* ``rotor_speed_max`` = Omega_max(V_nom).

Refused, naming why: a tilted rotor (RotorPy's thrust is along z_B), g other than RotorPy's fixed
9.81 m/s^2.  A rotating inertia J_rot > 0 is exported with a warning: RotorPy has no gyroscopic or
spin-up terms, so its derivatives equal quadgen's only with J_rot = 0.  RotorPy's commands are rotor
speeds: for a file of normalised motor commands the module's docstring gives their map to speeds
(``[motor] full_speed`` and ``thrust_model_factor``), which RotorPy has no parameter for.
"""

from __future__ import annotations

import textwrap
import warnings

from quadgen.model import motor
from quadgen.model.airframe import is_axial
from quadgen.model.errors import QuadgenError, QuadgenWarning

ROTORPY_G = 9.81  # [m/s^2], RotorPy 3.0's Multirotor.g


def _command_note(params) -> str:
    """For a file of normalised motor commands: RotorPy's commands are rotor speeds, and how
    quadgen's commands map to them (docs/conventions.md "Motor commands")."""
    if params.options.inputs != "motor_command":
        return ""
    full, factor = params["full_speed"], params["thrust_model_factor"]
    note = (
        "RotorPy's commands are rotor speeds (cmd_motor_speeds); this file's quadgen inputs are normalised motor "
        f"commands u, whose steady speed is Omega_full sqrt(f u^2 + (1 - f) u) with Omega_full = {full!r} rad/s and "
        f"f = {factor!r}: command RotorPy with that speed."
    )
    return "\n" + textwrap.fill(note, 100)


def quad_params_module(params) -> str:
    """The text of a Python module defining RotorPy's ``quad_params`` for ``params``.

    Raises
    ------
    QuadgenError
        Where RotorPy cannot express the vehicle (tilted rotors, rotors with their own b or d,
        g != 9.81 m/s^2).
    """
    geometry = params.geometry
    if not is_axial(geometry):
        tilted = [g.index for g in geometry if g.axis != (0.0, 0.0, 1.0)]
        raise QuadgenError(
            f"{params.source}: rotor {', '.join(map(str, tilted))} is tilted; RotorPy 3.0's rotors all thrust "
            "along z_B, so it cannot express this vehicle"
        )
    distinct = sorted({(c.b, c.d) for c in params.rotor_coefficients})
    if len(distinct) > 1:
        own = [g.index for g in geometry if g.coefficients]
        raise QuadgenError(
            f"{params.source}: rotor {', '.join(map(str, own))} has its own coefficients; RotorPy 3.0 has one "
            "k_eta and one k_m for every rotor, so it cannot express this vehicle"
        )
    if params["g"] != ROTORPY_G:
        raise QuadgenError(
            f"{params.source}: body.g = {params['g']!r}: RotorPy 3.0 fixes g = {ROTORPY_G} m/s^2; set g = {ROTORPY_G}"
        )
    if max(c.J_rot for c in params.rotor_coefficients) > 0:
        warnings.warn(
            f"{params.source}: J_rot = {params.J_rot:g} kg*m^2 is left out: RotorPy has no rotor inertia "
            "(gyroscopic and spin-up terms), so its derivatives equal quadgen's only with J_rot = 0",
            QuadgenWarning,
            stacklevel=2,
        )
    v = params.values
    positions = "\n".join(
        f"        'r{g.index}': np.array([{g.position[0]!r}, {g.position[1]!r}, {g.position[2]!r}])," for g in geometry
    )
    directions = ", ".join(str(-g.spin) for g in geometry)
    entries = [
        ("mass", v["m"], "kg"),
        ("Ixx", v["Ix"], "kg*m^2"),
        ("Iyy", v["Iy"], "kg*m^2"),
        ("Izz", v["Iz"], "kg*m^2"),
        ("Ixy", v["Ixy"], "kg*m^2, the tensor's (x,y) entry"),
        ("Iyz", v["Iyz"], "kg*m^2"),
        ("Ixz", v["Ixz"], "kg*m^2"),
    ]
    aero = [
        ("c_Dx", v["c_Dx"], "N/(m/s)^2"),
        ("c_Dy", v["c_Dy"], "N/(m/s)^2"),
        ("c_Dz", v["c_Dz"], "N/(m/s)^2"),
        ("k_eta", distinct[0][0], "N/(rad/s)^2, quadgen's b"),
        ("k_m", distinct[0][1], "N*m/(rad/s)^2, quadgen's d"),
        ("k_d", v["k_d"], "N/((m/s)(rad/s))"),
        ("k_z", v["k_z"], "N/((m/s)(rad/s))"),
        ("k_h", v["k_h"], "N/(m/s)^2"),
        ("k_flap", -v["k_flap"], "N*m/((m/s)(rad/s)): minus quadgen's, RotorPy's sign is the opposite"),
        ("tau_m", v["tau"], "s, quadgen's [motor] tau"),
        ("rotor_speed_min", 0.0, "rad/s"),
        ("rotor_speed_max", motor.steady_speed(params, v["V_nom"], 1), "rad/s, Omega_max at V_nom"),
        ("motor_noise_std", 0.0, "rad/s"),
    ]
    lines = [
        f'"""RotorPy 3.0 quad_params of {params.provenance} (quadgen export rotorpy).',
        "",
        "Body FLU axes; rotor_directions[i] = -spin_i (RotorPy's yaw moment is rotor_directions k_m Omega^2);",
        "k_flap is minus quadgen's (RotorPy 3.0's flapping moment has the opposite sign).  RotorPy has no",
        f'rotor inertia: quadgen\'s J_rot = {params.J_rot!r} kg*m^2 is not in this file.{_command_note(params)}"""',
        "",
        "import numpy as np",
        "",
        "quad_params = {",
        *(f"    {name!r}: {value!r},  # {unit}" for name, value, unit in entries),
        f"    'num_rotors': {len(geometry)},",
        f"    'rotor_radius': {v['D'] / 2!r},  # m",
        "    'rotor_pos': {",
        positions,
        "    },",
        f"    'rotor_directions': np.array([{directions}]),",
        "    'rI': np.array([0.0, 0.0, 0.0]),  # m, the IMU at the centre of mass",
        *(f"    {name!r}: {value!r},  # {unit}" for name, value, unit in aero),
        "}",
        "",
    ]
    return "\n".join(lines)
