"""``quadgen export rotorpy``: the exported vehicle in RotorPy 3.0 has quadgen's state derivatives.

RotorPy (``rotorpy.vehicles.multirotor.Multirotor._s_dot_fn``) is an independent implementation
of the same physics (rigid body, rotor thrust and drag torque, first-order motor lag, parasitic
and rotor drag, translational lift), without rotor inertia.  quadgen's counterpart is the
quaternion form with speed-command inputs (the lag ``tau``) and J_rot = 0; it is compared through
its generated C.  Two facts of RotorPy 3.0 are worked around here, not in quadgen:

* ``Multirotor.__init__`` inverts its 4 x N allocation with ``numpy.linalg.inv``, which fails for
  N != 4; it is only used by RotorPy's other control abstractions, so the constructor is given
  the pseudo-inverse for the hexacopter;
* its state packing hard-codes 4 rotors (20 entries); the derivative ``_s_dot_fn`` takes any N
  and is called directly.

The flapping coefficient: with k_flap != 0 RotorPy's moment has the opposite sign to quadgen's
(the physical one), and the export negates the coefficient, so the derivatives agree with it too.
"""

from __future__ import annotations

import importlib.util
import re
import tomllib
import types
import warnings

import numpy as np
import pytest

from helpers import DOUBLE_RTOL
from quadgen.codegen.build import build
from quadgen.codegen.c_runtime import CModel
from quadgen.model.errors import QuadgenError, QuadgenWarning
from quadgen.model.parameters import load_parameters, parse_parameters, preset_path
from quadgen.model.rotorpy import quad_params_module
from quadgen.sims.cli import main

# RotorPy's state: x, v, q (scalar last), body rates, wind, rotor speeds; quadgen's names for each.
ROTORPY_ORDER = ("x", "y", "z", "x_dot", "y_dot", "z_dot", "qx", "qy", "qz", "qw", "omega_x", "omega_y", "omega_z")


def _rotorpy():
    from rotorpy.vehicles import multirotor

    return multirotor


def _vehicle(preset: str, **aero) -> object:
    """The preset flown as RotorPy can: quaternion form, speed commands with tau 0.02 s, J_rot = 0."""
    table = tomllib.loads(preset_path(preset).read_text())
    table["model"].update(rotation="quaternion", inputs="speed_command")
    table["motor"].update(Jr=0.0, tau=0.02)
    table["propeller"]["J"] = 0.0
    if aero:
        table["aero"] = aero
    return parse_parameters(table, f"{preset} as RotorPy flies it")


def _rotorpy_vehicle(params):
    module = types.ModuleType("exported")
    exec(compile(quad_params_module(params), "exported", "exec"), module.__dict__)
    mr = _rotorpy()
    original = np.linalg.inv
    if params.n_rotors != 4:  # see the module docstring
        np.linalg.inv = np.linalg.pinv
    try:
        return mr.Multirotor(module.quad_params, aero=True)
    finally:
        np.linalg.inv = original


AERO = dict(c_Dx=0.02, c_Dy=0.03, c_Dz=0.04, k_d=1.2e-4, k_z=2.3e-4, k_h=3.4e-3, wind=[1.0, -2.0, 0.5])


CASES = [("hframe", AERO), ("hexa", dict(AERO, k_flap=2.4e-6)), ("hexa", {}), ("hexa", AERO)]


@pytest.mark.slow
@pytest.mark.parametrize(
    "preset,aero",
    CASES,
    ids=[f"{p}-{'aero' if a else 'still'}{'-flapping' if 'k_flap' in a else ''}" for p, a in CASES],
)
def test_rotorpy_export_has_quadgens_state_derivatives(preset, aero, tmp_path):
    params = _vehicle(preset, **aero)
    result = build(params, tmp_path / "g")
    c = CModel.from_folder(tmp_path / "g")
    vehicle = _rotorpy_vehicle(params)
    model = result.functions.model
    names = model.state_names
    n = params.n_rotors
    wind = np.array([params["w_x"], params["w_y"], params["w_z"]])
    rng = np.random.default_rng(11)
    for _ in range(50):
        x = np.zeros(model.nx)
        q = rng.normal(size=4)
        x[[names.index(k) for k in ("qw", "qx", "qy", "qz")]] = q / np.linalg.norm(q)
        for k in ("x", "y", "z"):
            x[names.index(k)] = rng.uniform(-5, 5)
        for k in ("x_dot", "y_dot", "z_dot", "omega_x", "omega_y", "omega_z"):
            x[names.index(k)] = rng.uniform(-3, 3)
        speeds = rng.uniform(200, 450, n)
        x[[names.index(f"Omega_{i}") for i in range(1, n + 1)]] = speeds
        u = rng.uniform(200, 450, n)
        ours = c.dynamics(x, u).astype(float)
        s = np.concatenate([[x[names.index(k)] for k in ROTORPY_ORDER], wind, speeds])
        theirs = vehicle._s_dot_fn(0.0, s, u)
        index = {k: i for i, k in enumerate(ROTORPY_ORDER)}
        index.update({f"Omega_{i}": 15 + i for i in range(1, n + 1)})  # after the 3 wind entries
        theirs_in_ours = np.array([theirs[index[k]] for k in names])
        scale = np.abs(theirs_in_ours) + np.max(np.abs(theirs_in_ours))
        assert np.all(np.abs(ours - theirs_in_ours) <= DOUBLE_RTOL * scale), dict(zip(names, ours - theirs_in_ours))


def test_rotorpy_export_refuses_what_rotorpy_cannot_express(tmp_path, capsys):
    with pytest.raises(QuadgenError, match="is tilted; RotorPy 3.0's rotors all thrust along z_B"):
        quad_params_module(load_parameters("tilted-hexa"))
    table = tomllib.loads(preset_path("hexa").read_text())
    table["body"]["g"] = 9.80665
    with pytest.raises(QuadgenError, match="RotorPy 3.0 fixes g = 9.81"):
        quad_params_module(parse_parameters(table, "standard gravity"))
    assert main(["export", "rotorpy", "--params", "hexa", "--out", str(tmp_path / "hexa_params.py")]) == 0
    err = capsys.readouterr().err
    assert "J_rot = 2.82e-07 kg*m^2 is left out" in err
    spec = importlib.util.spec_from_file_location("hexa_params", tmp_path / "hexa_params.py")
    exported = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(exported)
    assert exported.quad_params["num_rotors"] == 6
    np.testing.assert_array_equal(exported.quad_params["rotor_directions"], [-1, -1, 1, 1, -1, 1])


def test_rotorpy_export_of_motor_commands_gives_their_map_to_speeds():
    """RotorPy commands rotor speeds: the module of a motor-command file says so, with the file's
    Omega_full and f (read back from the text), and a file of speed inputs has no such note."""
    params = load_parameters("crazyflie").replace(inputs="motor_command", thrust_model_factor=0.53)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", QuadgenWarning)  # J_rot (test above)
        text, plain = quad_params_module(params), quad_params_module(load_parameters("crazyflie"))
    doc = " ".join(text.split('"""')[1].split())
    found = re.search(r"Omega_full = ([0-9.e+-]+) rad/s and f = ([0-9.e+-]+):", doc)
    assert found and "cmd_motor_speeds" in doc
    assert (float(found.group(1)), float(found.group(2))) == (params["full_speed"], 0.53)
    assert "cmd_motor_speeds" not in plain
