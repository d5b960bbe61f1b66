"""Nonlinear MPC study: reaches the target, keeps the bounds, against the clipped LQR."""

import json
from pathlib import Path

import numpy as np
import pytest

from helpers import assert_png
from quadgen.sims import mpc
from quadgen.sims.cli import main
from quadgen.sims.study_configs import MpcConfig


@pytest.fixture(scope="module")
def result(paper_params):
    """The default study (speed inputs): 2 m sideways and 1 m up from hover, 4 s."""
    return mpc.run(MpcConfig(paper_params))


@pytest.mark.slow
def test_mpc_reaches_the_target(result):
    """Within 5 cm by 2 s (the move takes about 1.4 s; the clipped LQR about 2 s), and within
    1 cm at 4 s: the terminal cost is the LQR's cost-to-go, so the loop settles like the LQR."""
    t_reach = result.time_to_reach(result.mpc)
    assert t_reach is not None and t_reach <= 2.0
    assert result.position_error(result.mpc)[-1] < 0.01
    assert result.as_dict()["unsuccessful_solves"] == 0


@pytest.mark.slow
def test_mpc_keeps_the_bounds_and_uses_them(result):
    """IPOPT relaxes each bound by bound_relax_factor * max(1, |bound|) (4.9e-6 rad/s at the
    upper limit; measured: 4.9e-6, the relaxed bound itself, clipped): no first control may leave the limits by more.  The applied inputs are clipped,
    so they lie within the limits exactly.  The move is sized so that the limits are active."""
    tol = mpc.IPOPT_OPTIONS["bound_relax_factor"] * np.maximum(1.0, np.abs(result.u_max)) + 4 * np.finfo(
        float
    ).eps * np.abs(result.u_max)  # the rounding of the relaxed bound
    assert np.all(result.mpc_u <= result.u_max + tol) and np.all(result.mpc_u >= result.u_min - tol)
    assert np.all(result.mpc.u <= result.u_max) and np.all(result.mpc.u >= result.u_min)
    assert result.active_periods() >= 1
    assert np.max(result.mpc.u) == pytest.approx(result.u_max[0], abs=mpc.ACTIVE_FRACTION * result.u_max[0])


@pytest.mark.slow
def test_mpc_reaches_the_target_sooner_than_the_clipped_lqr(result):
    """The measure: time to stay within 5 cm.  The LQR has the same Q and a 10x larger R, and
    runs at 100 Hz against the MPC's 20 Hz, so this is not a foregone conclusion."""
    t_mpc, t_lqr = result.time_to_reach(result.mpc), result.time_to_reach(result.lqr)
    assert t_lqr is not None and t_mpc < t_lqr


def test_warm_start_shift_moves_every_block_one_interval():
    nx, nu, N = 2, 1, 3
    X = np.arange(nx * (N + 1), dtype=float)
    U = 100 + np.arange(nu * N, dtype=float)
    shifted = mpc._shift(np.concatenate([X, U]), nx, nu, N)
    assert shifted.tolist() == [2, 3, 4, 5, 6, 7, 6, 7, 101, 102, 102]
    lam_g = np.arange(nx * (N + 1), dtype=float)  # initial-state rows, then N defects
    assert mpc._shift_lam_g(lam_g, nx, N).tolist() == [0, 1, 4, 5, 6, 7, 6, 7]


@pytest.mark.slow
def test_simulate_mpc_cli_json_and_figure(tmp_path, capsys):
    assert (
        main(
            [
                "simulate",
                "mpc",
                "--json",
                "--out",
                str(tmp_path),
                "--duration",
                "2",
                "--horizon",
                "5",
                "--dx",
                "1",
                "--dy",
                "0",
                "--dz",
                "0.5",
            ]
        )
        == 0
    )
    data = json.loads(capsys.readouterr().out)
    assert data["target_offset"] == [1.0, 0.0, 0.5] and data["horizon"] == 5 and data["solves"] == 40
    assert data["max_bound_violation"] <= max(data["bound_tolerance"])
    for key in ("time_to_reach", "final_position_error", "cost"):
        assert key in data["runs"]["MPC"] and key in data["runs"]["clipped LQR"]
    assert data["solve_time_median"] > 0 and data["iterations_max"] >= 1
    for f in data["figures"]:
        assert_png(f)
    assert Path(data["figures"][0]).name == "mpc.png"


@pytest.mark.slow
def test_mpc_in_the_quaternion_form_flies_the_exact_forms_move(paper_params):
    """The quaternion form's MPC weighs the tangent-space error (delta, omega) where the Euler
    forms weigh the angles and their rates.  The two agree to first order about hover and differ
    by terms of second order in the attitude, |eta|^2 / 2 relative: at the move's tilts of up to
    about 0.15 rad that is 1 %, which on the 2.2 m move bounds the paths' difference by about
    2 cm; 1 cm is allowed (1.8 mm measured).  Both reach the target as the default study does."""
    exact = mpc.run(MpcConfig(paper_params.replace(rotation="exact")))
    quaternion = mpc.run(MpcConfig(paper_params.replace(rotation="quaternion")))
    assert quaternion.as_dict()["unsuccessful_solves"] == 0
    assert quaternion.time_to_reach(quaternion.mpc) <= 2.0 and quaternion.position_error(quaternion.mpc)[-1] < 0.01
    idx = list(quaternion.position_indices)
    assert np.max(np.abs(quaternion.mpc.x[:, idx] - exact.mpc.x[:, idx])) < 0.01
    assert quaternion.mpc.e.shape == (len(quaternion.mpc.t), 12)
