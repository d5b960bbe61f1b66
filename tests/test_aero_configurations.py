"""Every configuration with aerodynamic effects builds, verifies and simulates.

rotation {exact, quaternion} (the paper form rejects the terms) x inputs {wrench, speed,
speed_command, voltage, voltage with inductance} x frame {plus, x}: the aero preset's
coefficients (all non-zero) and a wind.  For each, ``build`` writes the folder (it compiles the
C and verifies it against CasADi), and then, through the folder's C (``CModel.from_folder``):

- at seeded random states (tilted, rotating, up to 10 m/s through the air) the C dynamics,
  step and Jacobian equal CasADi's ``dynamics_p``, ``step_p`` and ``jacobian_p`` at the file's
  parameters bit for bit (the double C performs the operations of that parameter-symbolic graph
  in its order; tests/test_c_code.py, tests/test_c_params.py), and the functions with the
  numbers built in to the C's DOUBLE_RTOL (tests/helpers.py) of the row scale.  (The graph with p bound to
  its values as constants, tests/test_c_code.py's ``_parametric_references``, is not the reference here:
  CasADi folds the constants into the aerodynamic terms, which changes the last bit at some
  points.);
- ``simulate`` holds the steady flight trim at 5 m/s in the wind for 1 s and equals the chain
  of CasADi's ``step_p``, bit for bit.

The builds take about 5 s each, mostly the C compiler; pytest-xdist spreads them over the
cores (each test is in the xdist group of its configuration).
"""

from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from helpers import ALL_CONFIGURATIONS, DOUBLE_RTOL, FLOAT_RTOL, entry_scale, sweep
from quadgen.codegen.build import build, random_operating_points
from quadgen.codegen.c_runtime import CModel
from quadgen.codegen.trim import solve_trim
from quadgen.model import load_parameters
from quadgen.model.parameters import AERO_COEFFICIENTS, WIND_KEYS
from quadgen.model.signals import SignalKind

CONFIGS = [c for c in ALL_CONFIGURATIONS if c["rotation"] != "paper"]
WIND = (2.0, -1.0, 0.5)  # [m/s], inertial
N_POINTS = 200
SEED = 7
FLIGHT = (5.0, 0.0, 0.0)  # [m/s], the simulated steady flight


def aero_parameters(config):
    return load_parameters("aero").replace(**config, wind=list(WIND))


def _points(fns, trim):
    """build's seeded points around the hover trim, with velocities to 10 m/s and q of unit norm."""
    model = fns.model
    xs, us = random_operating_points(fns, trim, N_POINTS, SEED)
    rng = np.random.default_rng(SEED + 1)
    xs[:, list(model.state_indices(SignalKind.VELOCITY))] = rng.uniform(-10, 10, (N_POINTS, 3))
    iq = list(model.state_indices(SignalKind.ATTITUDE_QUATERNION))
    if iq:
        xs[:, iq] /= np.linalg.norm(xs[:, iq], axis=1, keepdims=True)
    return xs, us


def check_configuration(config, folder: Path) -> None:
    """Build, then compare the folder's C with CasADi and simulate (the module docstring)."""
    params = aero_parameters(config)
    result = build(params, folder)  # compiles the C and verifies it against CasADi
    fns = result.functions
    assert {*AERO_COEFFICIENTS, *WIND_KEYS} <= set(fns.parameter_names)
    c = CModel.from_folder(folder)
    p = ca.DM(fns.default_parameters)
    xs, us = _points(fns, result.trim)
    X, U = xs.T, us.T
    dt = 0.5 * min(result.linear.max_stable_dt, 0.01)

    got = np.array([c.dynamics(x, u) for x, u in zip(xs, us)])
    np.testing.assert_array_equal(got, np.array(fns.dynamics_p.map(N_POINTS)(X, U, p)).T)
    want = np.array(fns.dynamics.map(N_POINTS)(X, U)).T
    assert np.all(np.abs(got - want) <= DOUBLE_RTOL * entry_scale(want))

    got = np.array([c.step(x, u, dt) for x, u in zip(xs, us)])
    np.testing.assert_array_equal(got, np.array(fns.step_p.map(N_POINTS)(X, U, dt, p)).T)
    want = np.array(fns.step.map(N_POINTS)(X, U, dt)).T
    assert np.all(np.abs(got - want) <= DOUBLE_RTOL * entry_scale(want))

    nx, nu = fns.model.nx, fns.model.nu
    a_all, b_all = (np.array(m) for m in fns.jacobian_p.map(N_POINTS)(X, U, p))
    for k in range(0, N_POINTS, 20):
        a, b = c.jacobian(xs[k], us[k])
        np.testing.assert_array_equal(a, a_all[:, k * nx : (k + 1) * nx])
        np.testing.assert_array_equal(b, b_all[:, k * nu : (k + 1) * nu])

    flight = solve_trim(fns, velocity=FLIGHT)
    n = int(round(1.0 / dt))
    run = c.simulate(flight.x, np.tile(flight.u, (n, 1)), dt)
    assert np.all(np.isfinite(run))
    iv = list(fns.model.state_indices(SignalKind.VELOCITY))
    # The trim balances every rate to 1e-12 (m/s^2, rad/s^2), so over 1 s the velocity moves by
    # 1e-12 m/s plus what the unstable modes of the open loop make of it: far below 1e-6 m/s.
    assert np.abs(run[:, iv] - np.array(FLIGHT)).max() < 1e-6
    x, chain = flight.x, [flight.x]
    for _ in range(n):
        x = np.array(fns.step_p(x, flight.u, dt, p)).ravel()
        chain.append(x)
    np.testing.assert_array_equal(run, np.array(chain))


def test_the_configurations_are_every_allowed_one():
    assert len(CONFIGS) == 24 and {c["rotation"] for c in CONFIGS} == {"exact", "quaternion"}
    params = aero_parameters(CONFIGS[0])
    assert params.aero and all(params[k] != 0.0 for k in AERO_COEFFICIENTS)
    assert tuple(params[k] for k in WIND_KEYS) == WIND


@pytest.mark.parametrize("config", sweep(CONFIGS, covering=[]))
def test_aero_configuration_builds_verifies_and_simulates(config, tmp_path):
    check_configuration(config, tmp_path / "generated")


@pytest.mark.slow
@pytest.mark.parametrize("rotation", ["exact", "quaternion"])
def test_float_c_with_aero_is_within_the_float_bound(rotation, tmp_path):
    """The float build with every aerodynamic term and a wind: its dynamics and step are within
    the C's float bound (64 float eps of each entry's scale over the points) of CasADi's
    in double, at the points the configurations above use (the C sees them rounded to float)."""
    params = aero_parameters(dict(rotation=rotation, inputs="voltage", frame="x", inductance=False)).replace(
        real="float"
    )
    result = build(params, tmp_path / "generated")
    fns, c = result.functions, CModel.from_folder(tmp_path / "generated")
    xs, us = _points(fns, result.trim)
    xs, us = xs.astype(np.float32).astype(float), us.astype(np.float32).astype(float)
    dt = 0.5 * min(result.linear.max_stable_dt, 0.01)
    for got, want in (
        (
            np.array([c.dynamics(x, u) for x, u in zip(xs, us)], dtype=float),
            np.array(fns.dynamics.map(N_POINTS)(xs.T, us.T)).T,
        ),
        (
            np.array([c.step(x, u, dt) for x, u in zip(xs, us)], dtype=float),
            np.array(fns.step.map(N_POINTS)(xs.T, us.T, dt)).T,
        ),
    ):
        assert np.all(np.abs(got - want) <= FLOAT_RTOL * entry_scale(want))
