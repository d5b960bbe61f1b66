"""Airframes as data: [[rotor]] tables, the effectiveness matrix, N-rotor trims, failures, presets.

Each number is checked against something independent of the code under test: a derivation by
hand (the hexacopter's effectiveness matrix), the shorthand '+' frame (the same vehicle as
tables), linear programs and closed forms (which hovers exist, the least-norm thrusts), rotation
covariance (the aerodynamic terms of a tilted rotor) and the lumped mass model the presets state.
"""

from __future__ import annotations

import json
import math
import re
import tomllib

import numpy as np
import pytest
import sympy as sp
from scipy.optimize import linprog, minimize

from helpers import AIRFRAME_CONFIGURATIONS, AIRFRAME_FAST, AIRFRAME_PRESETS, config_id, sweep
from quadgen.codegen.build import summary
from quadgen.codegen.functions import build_functions
from quadgen.codegen.linearize import linearize
from quadgen.codegen.trim import RESIDUAL_TOLERANCE, InfeasibleHover, solve_hover, solve_trim
from quadgen.model import aero
from quadgen.model.airframe import MAX_ROTORS, balanced_shares, effectiveness_rank
from quadgen.model.errors import ParameterError, QuadgenError, QuadgenWarning
from quadgen.model.motor import speeds_for_thrust, steady_speed, steady_state
from quadgen.model.parameters import load_parameters, parse_parameters, preset_path
from quadgen.model.quadrotor import build_model
from quadgen.model.rotors import Rotor
from quadgen.sims.cli import main

HEXA_ARM = 0.275  # [m], the hexa preset's (its file's comment)


def _functions(name: str, **changes):
    return build_functions(build_model(load_parameters(name).replace(**changes)))


def _table(name: str) -> dict:
    return tomllib.loads(preset_path(name).read_text())


# --- the effectiveness matrix ----------------------------------------------------------------------
def test_hexa_effectiveness_matrix_equals_a_derivation_by_hand():
    """Rotor i at r_i = l (cos psi_i, sin psi_i, 0), psi_i = 30 + 60 (i - 1) deg, along z_B: per newton,
    force (0, 0, 1); moment r_i x z_B = (l sin psi_i, -l cos psi_i, 0) and the drag reaction
    -s_i (d / b) z_B, with s = (+1, +1, -1, -1, +1, -1) as the file says (by hand)."""
    p = load_parameters("hexa")
    spins = (1, 1, -1, -1, 1, -1)
    by_hand = np.zeros((6, 6))
    for i in range(6):
        psi = math.radians(30 + 60 * i)
        by_hand[:, i] = [0, 0, 1, HEXA_ARM * math.sin(psi), -HEXA_ARM * math.cos(psi), -spins[i] * p.d / p.b]
    np.testing.assert_allclose(p.effectiveness(), by_hand, rtol=1e-14, atol=1e-16)
    model = build_model(p)
    symbolic = np.array(model.effectiveness.xreplace(model.airframe.values()), dtype=float)
    np.testing.assert_allclose(symbolic, by_hand, rtol=1e-14, atol=1e-16)
    assert effectiveness_rank(by_hand) == 4


@pytest.mark.slow
def test_model_json_and_c_header_hold_the_effectiveness_matrix(tmp_path):
    assert main(["build", "--params", "hexa", "--out", str(tmp_path / "g")]) == 0
    description = json.loads((tmp_path / "g" / "model.json").read_text())
    p = load_parameters("hexa")
    np.testing.assert_array_equal(np.array(description["effectiveness"]), p.effectiveness())
    assert description["effectiveness_rank"] == 4
    assert [r["spin"] for r in description["rotors"]] == [1, 1, -1, -1, 1, -1]
    source = (tmp_path / "g" / "quadrotor.c").read_text()
    block = source.split("quadrotor_effectiveness[6 * QUADROTOR_N_ROTORS] = {")[1].split("};")[0]
    values = np.array([float(v) for v in block.replace("\n", " ").split(",")]).reshape(6, 6)
    np.testing.assert_array_equal(values, p.effectiveness())
    header = (tmp_path / "g" / "quadrotor.h").read_text()
    assert "#define QUADROTOR_N_ROTORS 6" in header and "Rank 4." in header
    assert "#define QUADROTOR_ROTOR6_SPIN (-1)" in header


def test_the_plus_frame_as_rotor_tables_is_the_same_model(paper_params):
    """The '+' frame written out as four [[rotor]] tables (exact form, speed inputs) has the shorthand's
    dynamics at random points: the tables' path and the paper's layout agree."""
    shorthand = paper_params.replace(rotation="exact")
    table = tomllib.loads(preset_path().read_text())
    del table["model"]["frame"], table["body"]["l"]
    table["model"]["rotation"] = "exact"
    l = paper_params["l"]
    table["rotor"] = [
        {"position": [l, 0, 0], "spin": -1},
        {"position": [0, -l, 0], "spin": 1},
        {"position": [-l, 0, 0], "spin": -1},
        {"position": [0, l, 0], "spin": 1},
    ]
    tables = parse_parameters(table, "plus-as-tables")
    a, b = build_functions(build_model(shorthand)), build_functions(build_model(tables))
    rng = np.random.default_rng(3)
    for _ in range(20):
        x, u = rng.uniform(-1, 1, 12), rng.uniform(200, 400, 4)
        np.testing.assert_allclose(np.array(b.dynamics(x, u)), np.array(a.dynamics(x, u)), rtol=1e-13, atol=1e-13)
    np.testing.assert_array_equal(tables.effectiveness(), shorthand.effectiveness())


def test_geometry_coordinates_are_runtime_parameters():
    """A non-zero coordinate is a parameter of f (its value the file's), a zero stays structural."""
    model = build_model(load_parameters("tilted-hexa"))
    names = {q.name: q.value for q in model.parameters}
    assert names["rotor2_y"] == pytest.approx(HEXA_ARM, rel=1e-15) and "rotor2_x" not in names
    assert "rotor1_z" not in names  # every rotor at z = 0
    assert names["axis2_x"] == pytest.approx(-math.sin(math.radians(20)), rel=1e-13)
    assert "axis2_y" not in names  # rotor 2 (at 90 deg) tilts about x_B only


# --- the input modes with N rotors -----------------------------------------------------------------
def test_wrench_allocation_is_the_exact_minimum_norm_right_inverse():
    """A W = I on the controlled rows, and A's columns lie in the row space of W (minimum norm):
    A = W^T (W W^T)^-1, checked with NumPy's pseudo-inverse."""
    for name, n_inputs in (("hexa", 4), ("octo", 4), ("tilted-hexa", 4), ("tilted-hexa", 6)):
        inputs = "wrench" if n_inputs == 4 else "body_wrench"
        model = build_model(load_parameters(name).replace(inputs=inputs))
        values = {**model.airframe.values(), **model.parameter_values}
        A = np.array(model.airframe.allocation(model.mode.inputs()).xreplace(values), dtype=float)
        W = np.array(model.airframe.wrench_matrix.xreplace(values), dtype=float)
        rows = slice(2, 6) if model.airframe.axial else slice(0, 6)
        pinv = np.linalg.pinv(W[rows])
        if n_inputs == 4 and not model.airframe.axial:
            pinv = pinv[:, 2:6]
        np.testing.assert_allclose(A, pinv, rtol=1e-12, atol=1e-12 * np.max(np.abs(pinv)))


def test_speed_and_wrench_inputs_trim_alike_on_the_octocopter():
    """The speed-mode trim (thrusts of least norm) is the wrench mode's allocation of the weight."""
    speed = solve_hover(_functions("octo"))
    wrench = solve_hover(_functions("octo", inputs="wrench"))
    np.testing.assert_allclose([r.speed for r in speed.rotors], [r.speed for r in wrench.rotors], rtol=1e-12)
    p = load_parameters("octo")
    np.testing.assert_allclose(speed.u, math.sqrt(p["m"] * p["g"] / (8 * p.b)), rtol=1e-12)


def test_body_wrench_inputs_act_on_the_body_as_given():
    """F, M in body axes: level, at rest, xdot's accelerations are F / m - g z and the Euler equations
    at omega = 0 give I^-1 M (diagonal inertia here)."""
    fns = _functions("tilted-hexa", inputs="body_wrench", rotation="quaternion")
    p = fns.model.params
    x = fns.model.with_attitude(np.zeros(fns.model.nx), 0, 0, 0)
    u = np.array([0.4, -0.3, p["m"] * p["g"] + 1.0, 2e-3, -1e-3, 5e-4])
    xdot = np.array(fns.dynamics(x, u)).ravel()
    names = fns.model.state_names
    acc = [xdot[names.index(n)] for n in ("x_dot", "y_dot", "z_dot")]
    np.testing.assert_allclose(acc, [0.4 / p["m"], -0.3 / p["m"], 1.0 / p["m"]], rtol=1e-12, atol=1e-15)
    rates = [xdot[names.index(n)] for n in ("omega_x", "omega_y", "omega_z")]
    np.testing.assert_allclose(rates, u[3:] / [p["Ix"], p["Iy"], p["Iz"]], rtol=1e-12)


@pytest.mark.parametrize("name", ["hexa", "hframe"])
def test_body_wrench_needs_a_fully_actuated_airframe(name, tmp_path, capsys):
    table = _table(name)
    table["model"]["inputs"] = "body_wrench"
    assert main(["trim", "--params", _write(tmp_path, table)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and 'model.inputs = "body_wrench"' in err and "rank 4" in err


# --- trim with N rotors ----------------------------------------------------------------------------
def test_hexa_trim_after_a_failure_is_the_least_norm_thrust_of_a_linear_program():
    """Level hover is linear in the thrusts T_i = b Omega_i^2: E_rows T = (m g, 0, 0, 0).  The trim
    after rotor 1 fails must be the least-norm T >= 0 of that (SciPy's SLSQP on the thrusts, an
    independent method), every working rotor turning (the PPNNPN spins)."""
    p = load_parameters("hexa")
    trim = solve_hover(_functions("hexa"), failed_rotors=(1,))
    assert trim.residual <= RESIDUAL_TOLERANCE and trim.u[0] == 0.0
    assert trim.allocation.failed_rotors == (1,) and trim.allocation.rank == 4
    E = p.effectiveness()[2:6, 1:]
    w = [p["m"] * p["g"], 0, 0, 0]
    qp = minimize(
        lambda t: t @ t,
        np.full(5, w[0] / 5),
        jac=lambda t: 2 * t,
        constraints=[{"type": "eq", "fun": lambda t: E @ t - w, "jac": lambda t: E}],
        bounds=[(0, None)] * 5,
        method="SLSQP",
        options={"ftol": 1e-15, "maxiter": 500},
    )
    assert qp.success
    np.testing.assert_allclose([r.thrust for r in trim.rotors[1:]], qp.x, rtol=1e-6)
    assert min(r.speed for r in trim.rotors[1:]) > 200  # every remaining rotor turns


def test_alternating_hexa_hovers_after_a_failure_only_with_the_opposite_rotor_stopped(capfd):
    """With spins + - + - + -, the largest smallest thrust of any level hover without rotor 1 is 0
    (a linear program): the trim stops the opposite rotor 4 too, and the four left cannot set the
    yaw moment independently (Du et al., 2015).  The trim sees that its KKT system with rotor 4
    held is singular and keeps the first solution, without a Newton step that would make CasADi
    print NaN warnings."""
    table = _table("hexa")
    for rotor, spin in zip(table["rotor"], (1, -1, 1, -1, 1, -1)):
        rotor["spin"] = spin
    p = parse_parameters(table, "alternating hexa")
    E = p.effectiveness()[2:6]
    keep = [1, 2, 3, 4, 5]
    # maximise t subject to E T = w, T_i >= t
    lp = linprog(
        np.r_[np.zeros(5), -1.0],
        A_ub=np.hstack([-np.eye(5), np.ones((5, 1))]),
        b_ub=np.zeros(5),
        A_eq=np.hstack([E[:, keep], np.zeros((4, 1))]),
        b_eq=[p["m"] * p["g"], 0, 0, 0],
        bounds=[(0, None)] * 5 + [(None, None)],
    )
    assert lp.status == 0 and -lp.fun == pytest.approx(0.0, abs=1e-9)
    capfd.readouterr()
    trim = solve_hover(build_functions(build_model(p)), failed_rotors=(1,))
    assert capfd.readouterr().err == ""
    speeds = [r.speed for r in trim.rotors]
    assert speeds[0] == 0.0 and speeds[3] == 0.0 and min(speeds[1:3] + speeds[4:]) > 300
    assert effectiveness_rank(E[:, [1, 2, 4, 5]]) == 3


def test_octocopter_without_two_neighbours_cannot_hover_as_a_linear_program_says(capsys):
    p = load_parameters("octo")
    keep = [0, 3, 4, 5, 6, 7]
    t_max = p.b * steady_speed(p, p["V_nom"]) ** 2
    lp = linprog(
        np.ones(6), A_eq=p.effectiveness()[2:6, keep], b_eq=[p["m"] * p["g"], 0, 0, 0], bounds=[(0, t_max)] * 6
    )
    assert lp.status == 2  # infeasible
    assert main(["trim", "--params", "octo", "--failed-rotor", "2", "--failed-rotor", "3"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "no equilibrium within the actuator limits" in err


def test_quadrotor_with_a_failed_rotor_has_no_hover(capsys):
    assert main(["trim", "--failed-rotor", "3"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "no hover trim with constant yaw exists" in err and "rank 3" in err
    assert main(["trim", "--failed-rotor", "5"]) == 2
    assert "the airframe has rotors 1 to 4" in capsys.readouterr().err


# --- a thrust split with the moments balanced -------------------------------------------------------
def test_a_thrust_is_split_as_the_trim_splits_the_weight():
    """speeds_for_thrust: the paper's vehicle at sqrt(T / (4 b)) exactly, as before; the hframe's
    rear rotors with 0.20 / 0.16 of the front ones' thrust (by hand, the pitch balance); the
    omnicopter's at the hover trim's speeds scaled by sqrt(T / m g) (IPOPT and Newton, another
    method), its downward rotors stopped.  Each holds E t = (0, 0, T, 0, 0, 0)."""
    paper = load_parameters("paper")
    assert speeds_for_thrust(paper, 19.8) == (math.sqrt(19.8 / (4 * paper.b)),) * 4
    for name in ("hframe", "omnicopter"):
        p = load_parameters(name)
        b = np.array([c.b for c in p.rotor_coefficients])
        speeds = np.array(speeds_for_thrust(p, 15.0))
        wrench = p.effectiveness() @ (b * speeds**2)
        np.testing.assert_allclose(wrench, [0, 0, 15.0, 0, 0, 0], atol=1e-12 * 15.0)
        trim = solve_hover(_functions(name))
        scale = math.sqrt(15.0 / (p["m"] * p["g"]))
        np.testing.assert_allclose(speeds, [r.speed * scale for r in trim.rotors], rtol=1e-9, atol=1e-9)
    hframe = np.array(speeds_for_thrust(load_parameters("hframe"), 15.0))
    assert hframe[2] ** 2 / hframe[0] ** 2 == pytest.approx(0.20 / 0.16, rel=1e-12)


def test_no_balanced_split_is_one_line(tmp_path):
    """Rotors that all thrust down (axis -z_B) cannot give an upward force: one line naming the file."""
    lines = [line for line in preset_path("hframe").read_text().splitlines() if not line.startswith("axis")]
    down = [f"{line}\naxis = [0.0, 0.0, -1.0]" if line.startswith("position") else line for line in lines]
    file = tmp_path / "down.toml"
    file.write_text("\n".join(down) + "\n")
    with pytest.warns(QuadgenWarning, match=r"effectiveness rank 4 < 6"):  # not along +z_B: all six rows count
        p = load_parameters(file)
    assert all(r.axis == (0.0, 0.0, -1.0) for r in p.geometry)
    with pytest.raises(QuadgenError, match=r"down.toml: no thrusts >= 0 give a vertical force with the moments"):
        speeds_for_thrust(p, 10.0)


@pytest.mark.slow
def test_the_paper_studies_on_an_airframe_split_the_thrust_with_the_moments_balanced(capsys):
    """simulate paper on the hframe: its rear motors carry 0.20 / 0.36 of the thrust each pair,
    so 15 N needs the steady voltage of T_rear = 15 (0.20 / 0.36) / 2 = 4.1667 N (by hand: Kt i = d
    Omega^2, V = R i + Ke Omega), 12.794 V, beyond V_nom; it is not flown saturated (clipping would
    flip it).  On the omnicopter every study is beyond V_nom: at most 8.37 N with the moments
    balanced (the max thrust's programme) is less than the 10 N of the smallest.  Neither
    tumbles, as equal speeds made them (the hframe's run ended in a CVODES traceback)."""
    p = load_parameters("hframe")
    rear = 15.0 * (0.20 / 0.36) / 2
    omega = math.sqrt(rear / p.b)
    volts = p["R"] * p.d * omega**2 / p["Kt"] + p["Ke"] * omega
    assert main(["simulate", "paper", "--params", "hframe", "--no-figures", "--json"]) == 0
    studies = {s["name"]: s for s in json.loads(capsys.readouterr().out)["studies"]}
    twice = studies["15 N for 1 s, and again at 3 s for 1 s"]
    assert twice["needed_voltage"] == pytest.approx(volts, rel=1e-12) and not twice["feasible"]
    assert twice["motor_saturated_z_end"] is None and "clipping each motor" in twice["motor_saturated_not_flown"]
    assert max(abs(s["max_error"]) for s in studies.values()) < 1e-8  # still the closed forms (20)-(23)
    assert main(["simulate", "paper", "--params", "omnicopter", "--no-figures", "--json"]) == 0
    omni = json.loads(capsys.readouterr().out)["studies"]
    assert solve_hover(_functions("omnicopter")).max_thrust < 10.0
    assert not any(s["feasible"] for s in omni)


# --- max thrust and thrust-to-weight ---------------------------------------------------------------
def _best_vertex(gain, rows: np.ndarray, target, top: np.ndarray) -> float:
    """max gain^T t over rows t = target, 0 <= t <= top, by enumeration: a linear programme's
    optimum is at a basic feasible solution, so every choice of r basic thrusts (r the rank of
    ``rows``) with the others at 0 or at their maximum, solved exactly, gives the optimum as the
    best feasible one.  Independent of the simplex that quadgen runs.  NaN if none is feasible."""
    import itertools

    u, s, vt = np.linalg.svd(rows)
    r = int(np.sum(s > 1e-12 * s[0]))
    basis_rows, basis_target = vt[:r], (u[:, :r].T @ np.asarray(target, float)) / s[:r]
    n = len(top)
    best = math.nan
    for basis in itertools.combinations(range(n), r):
        a_basis = basis_rows[:, basis]
        if abs(np.linalg.det(a_basis)) < 1e-12:
            continue
        rest = [i for i in range(n) if i not in basis]
        for at_top in itertools.product((0.0, 1.0), repeat=len(rest)):
            t = np.zeros(n)
            t[rest] = np.array(at_top) * top[rest]
            t[list(basis)] = np.linalg.solve(a_basis, basis_target - basis_rows[:, rest] @ t[rest])
            if np.all(t >= -1e-12 * top.max()) and np.all(t <= top * (1 + 1e-12)):
                value = float(np.asarray(gain) @ t)
                best = value if math.isnan(best) else max(best, value)
    return best


def _most_along_z(e: np.ndarray, top: np.ndarray, moment=(0.0, 0.0, 0.0)) -> float:
    """The max thrust's programme for a trim whose rotor force is along z_B by :func:`_best_vertex`:
    the moments held at ``moment``, no force across z_B."""
    rows = np.vstack([e[3:], e[:2]])
    return _best_vertex(e[2], rows, [*moment, 0.0, 0.0], top)


def _authority_by_vertices(e: np.ndarray, top: np.ndarray, thrust: float, moment=(0.0, 0.0, 0.0)) -> np.ndarray:
    """moment_authority's six programmes for a trim whose rotor force is along z_B, by
    :func:`_best_vertex`: each moment's change from ``moment`` with the thrust along z_B and the
    other two moments held (the force across z_B free)."""
    out = np.zeros((3, 2))
    for axis in range(3):
        others = [k for k in range(3) if k != axis]
        rows = np.vstack([e[2], e[[3 + k for k in others]]])
        target = [thrust, *(moment[k] for k in others)]
        least = -_best_vertex(-e[3 + axis], rows, target, top)
        out[axis] = least - moment[axis], _best_vertex(e[3 + axis], rows, target, top) - moment[axis]
    return out


def _top_thrusts(p) -> np.ndarray:
    return np.array([p.rotor(i).b * steady_speed(p, p["V_nom"], i) ** 2 for i in range(1, len(p.geometry) + 1)])


@pytest.mark.parametrize("name", ["paper", "hexa", "octo", "coax8"])
def test_max_thrust_of_rotors_that_balance_at_full_speed_is_their_sum(name):
    p = load_parameters(name)
    trim = solve_hover(_functions(name))
    total = math.fsum(_top_thrusts(p))
    assert trim.max_thrust == pytest.approx(total, rel=1e-12)
    assert trim.thrust_to_weight == pytest.approx(total / (p["m"] * p["g"]), rel=1e-12)


def test_hframe_max_thrust_is_the_collective_until_the_rear_rotors_saturate():
    """Four rotors along z_B: the moment balance leaves one direction, the trim's own thrusts t*,
    so the most is sum t* times min_i (T_max / t*_i).  The rear rotors (x = -0.16 m) carry
    0.20 / 0.16 = 5/4 of the front ones' (x = +0.20 m), so it is 0.9 of the sum (by hand)."""
    p = load_parameters("hframe")
    trim = solve_hover(_functions("hframe"))
    t_star = np.array([r.thrust for r in trim.rotors])
    top = _top_thrusts(p)
    assert t_star[2] / t_star[0] == pytest.approx(0.20 / 0.16, rel=1e-10)
    assert trim.max_thrust == pytest.approx(t_star.sum() * np.min(top / t_star), rel=1e-10)
    assert trim.max_thrust == pytest.approx(0.9 * top.sum(), rel=1e-10)


def test_tilted_hexa_max_thrust_is_the_vertical_part_of_its_sum():
    """Rotors tilted 20 deg alternately about their arms: at full speed the across forces and the
    moments cancel by symmetry, and no thrust can give more than its vertical part: cos 20 deg of
    the sum (by hand, and the vertex enumeration)."""
    p = load_parameters("tilted-hexa")
    trim = solve_hover(_functions("tilted-hexa"))
    top = _top_thrusts(p)
    assert trim.max_thrust == pytest.approx(math.cos(math.radians(20)) * top.sum(), rel=1e-10)
    assert trim.max_thrust == pytest.approx(_most_along_z(p.effectiveness(), top), rel=1e-10)


def test_omnicopter_max_thrust_is_the_best_vertex_of_its_programme():
    """Rotors that point many ways: far less than the sum of their thrusts, checked by enumerating
    the programme's vertices, and between what the trim's own thrusts scaled up give and the sum
    of the thrusts' vertical parts."""
    p = load_parameters("omnicopter")
    trim = solve_hover(_functions("omnicopter"))
    e, top = p.effectiveness(), _top_thrusts(p)
    t_star = np.array([r.thrust for r in trim.rotors])
    assert trim.max_thrust == pytest.approx(_most_along_z(e, top), rel=1e-10)
    turning = t_star > 0  # the least-norm trim stops some rotors
    scaled = p["m"] * p["g"] * np.min(top[turning] / t_star[turning])
    assert scaled <= trim.max_thrust * (1 + 1e-12) and trim.max_thrust < 0.3 * top.sum()
    assert trim.max_thrust <= np.sum(np.maximum(e[2], 0.0) * top)


def test_max_thrust_after_a_failure_is_the_best_vertex_without_that_rotor(capsys):
    """The hexa without rotor 1: the failed rotor's maximum is 0 (the vertex enumeration over the
    other five), less than the whole hexa's; the trim's text prints the same number."""
    p = load_parameters("hexa")
    trim = solve_hover(_functions("hexa"), failed_rotors=(1,))
    top = _top_thrusts(p)
    top[0] = 0.0
    expected = _most_along_z(p.effectiveness(), top)
    assert trim.max_thrust == pytest.approx(expected, rel=1e-10) and expected < 0.9 * top.sum()
    assert main(["trim", "--params", "hexa", "--failed-rotor", "1"]) == 0
    assert f"with the moments balanced: {expected:.6g} N" in capsys.readouterr().out


def test_moment_authority_of_the_paper_quadrotor_is_its_closed_form(paper_params, capsys):
    """The '+' frame with the thrust held at W = m g: roll needs t4 - t2 with t1 = t3 (pitch 0) and
    t1 + t3 = t2 + t4 (yaw 0), so at most l W / 2 (t2 = 0, t4 = W / 2 <= T_max); yaw needs
    t1 = t3 = W / 2 and t2 = t4 = 0, so at most (d / b) W (by hand).  The text prints them."""
    p = paper_params
    trim = solve_hover(_functions("paper"))
    w, kappa = p["m"] * p["g"], p.d / p.b
    assert w / 2 <= _top_thrusts(p).max()
    expected = np.array([[-p["l"] * w / 2, p["l"] * w / 2]] * 2 + [[-kappa * w, kappa * w]])
    np.testing.assert_allclose(trim.moment_authority, expected, rtol=1e-10)
    assert main(["trim"]) == 0
    out = capsys.readouterr().out
    assert f"roll {-p['l'] * w / 2:.4g} to {p['l'] * w / 2:.4g}, " in out and "no margin" not in out
    assert trim.as_dict()["moment_authority_Nm"]["yaw"] == pytest.approx([-kappa * w, kappa * w], rel=1e-10)


def test_moment_authority_of_a_heavy_quadrotor_is_limited_by_the_top_thrust(paper_params):
    """With thrust-to-weight 1.2, T_max = 0.3 W < W / 2: roll then has t4 = T_max and
    t2 = W / 2 - T_max, so l (2 T_max - W / 2) = 0.1 l W (by hand)."""
    p = paper_params
    t_max = p.b * steady_speed(p, p["V_nom"]) ** 2
    heavy = p.replace(m=4 * t_max / (1.2 * p["g"]))
    trim = solve_hover(build_functions(build_model(heavy)))
    assert trim.thrust_to_weight == pytest.approx(1.2, rel=1e-10)
    w = heavy["m"] * heavy["g"]
    np.testing.assert_allclose(trim.moment_authority[0], [-0.1 * p["l"] * w, 0.1 * p["l"] * w], rtol=1e-9)


@pytest.mark.parametrize("name", ["hframe", "tilted-hexa", "omnicopter"])
def test_moment_authority_of_an_airframe_is_the_best_vertex_of_each_programme(name):
    p = load_parameters(name)
    trim = solve_hover(_functions(name))
    expected = _authority_by_vertices(p.effectiveness(), _top_thrusts(p), p["m"] * p["g"])
    np.testing.assert_allclose(trim.moment_authority, expected, rtol=1e-9, atol=1e-12)
    assert np.all(trim.moment_authority[:, 0] < 0) and np.all(trim.moment_authority[:, 1] > 0)


def test_authority_and_max_thrust_in_forward_flight_hold_the_trims_own_rotor_moment(capsys):
    """The aero preset at 10 m/s: the rotors' moment at the trim, M* = E_M b Omega*^2, balances the
    flapping and drag moments (about 0.03 N m in pitch), so the margins are about M*, not about 0:
    pitch -0.637 to +0.582 N m, not symmetric.  Each range and the max thrust are the vertex
    enumeration's with M* held (M* from the trim's speeds, by hand); 0 lies inside each range.
    (The rotor force is along z_B: the paper's rotors.)"""
    p = load_parameters("aero")
    trim = solve_trim(_functions("aero"), velocity=(10.0, 0.0, 0.0))
    b = np.array([c.b for c in p.rotor_coefficients])
    e, top = p.effectiveness(), _top_thrusts(p)
    wrench = e @ (b * np.array([r.speed for r in trim.rotors]) ** 2)
    moment = wrench[3:]
    assert abs(moment[1]) > 0.02 and np.allclose(wrench[:2], 0.0)
    expected = _authority_by_vertices(e, top, wrench[2], moment)
    np.testing.assert_allclose(trim.moment_authority, expected, rtol=1e-9, atol=1e-12)
    assert np.all(trim.moment_authority[:, 0] < 0) and np.all(trim.moment_authority[:, 1] > 0)
    assert trim.moment_authority[1, 0] == pytest.approx(-0.6373, abs=1e-4)
    assert trim.moment_authority[1, 1] == pytest.approx(0.5824, abs=1e-4)
    assert trim.max_thrust == pytest.approx(_most_along_z(e, top, moment), rel=1e-10)
    assert trim.max_thrust < top.sum()  # the pitch moment it must keep costs thrust


def test_rotors_in_a_line_have_no_roll_authority(tmp_path, capsys):
    """Four rotors on the x_B axis: the roll moment sum_i y_i t_i is 0 whatever the thrusts (by
    hand), so its range is [0, 0] and the text says "no authority about roll"; pitch and yaw keep
    theirs."""
    rotors = "".join(
        f"[[rotor]]\nposition = [{x}, 0.0, 0.0]\nspin = {s}\n" for x, s in ((0.3, -1), (0.1, 1), (-0.1, -1), (-0.3, 1))
    )
    table = preset_path("hframe").read_text()
    file = tmp_path / "line.toml"
    file.write_text(table[: table.index("\n[[rotor]]") + 1] + rotors)
    assert main(["trim", "--params", str(file)]) == 0
    out = capsys.readouterr().out
    assert "roll 0 to 0, pitch -" in out and "no authority about roll: the rotors cannot move that moment" in out
    assert "no margin" not in out


def test_alternating_hexa_without_a_rotor_has_no_margin_as_du_et_al_find(tmp_path, capsys):
    """Du, Quan and Cai (2015): the hexa of spins + - + - + - is not controllable without one
    rotor (its hover on the edge of the attainable wrenches), the PPNNPN hexa is.  Each moment's
    range then has 0 at one end for the first, and inside it for the second (and the vertex
    enumeration agrees); the text names the axes without margin."""
    table = _table("hexa")
    for rotor, spin in zip(table["rotor"], (1, -1, 1, -1, 1, -1)):
        rotor["spin"] = spin
    alternating = parse_parameters(table, "alternating hexa")
    for p, edge in ((alternating, True), (load_parameters("hexa"), False)):
        trim = solve_hover(build_functions(build_model(p)), failed_rotors=(1,))
        top = _top_thrusts(p)
        top[0] = 0.0
        expected = _authority_by_vertices(p.effectiveness(), top, p["m"] * p["g"])
        np.testing.assert_allclose(trim.moment_authority, expected, rtol=1e-9, atol=1e-12)
        at_an_end = (trim.moment_authority[:, 0] == 0.0) | (trim.moment_authority[:, 1] == 0.0)
        assert at_an_end.all() if edge else not at_an_end.any()
    spins = iter(("+1", "-1", "+1", "-1", "+1", "-1"))
    text = re.sub(r"spin = [+-]1", lambda _: f"spin = {next(spins)}", preset_path("hexa").read_text())
    file = tmp_path / "alternating.toml"
    file.write_text(text)
    np.testing.assert_array_equal(load_parameters(file).effectiveness(), alternating.effectiveness())
    assert main(["trim", "--params", str(file), "--failed-rotor", "1"]) == 0
    assert "no margin about roll, pitch, yaw: the trim is on the edge" in capsys.readouterr().out


def test_a_coaxial_octocopter_with_smaller_lower_propellers_trims_to_its_least_norm_thrusts(tmp_path):
    """The coax8 with a 0.24 m propeller on each lower rotor: Newton's method on the KKT conditions
    stalls from the guess (its line search creeping at a residual of 1e-4), and the trim falls
    back on IPOPT and polishes; the speeds are the least sum Omega_i^4 of the balanced thrusts,
    SLSQP's on sum (t_i / b_i)^2 (airframe.balanced_shares, an independent method)."""
    text = preset_path("coax8").read_text()
    text = re.sub(r"(# [^\n]*lower\nposition = [^\n]*\n)", r"\1D = 0.24\n", text)
    file = tmp_path / "coax_own.toml"
    file.write_text(text)
    p = load_parameters(file)
    b = np.array([c.b for c in p.rotor_coefficients])
    assert len(set(b.round(12))) == 2
    for inputs in ("speed", "voltage"):
        trim = solve_hover(build_functions(build_model(p.replace(inputs=inputs))))
        assert trim.residual <= RESIDUAL_TOLERANCE
    speeds = np.array([r.speed for r in solve_hover(build_functions(build_model(p))).rotors])
    shares = balanced_shares(p.effectiveness(), b)
    np.testing.assert_allclose(speeds, np.sqrt(p["m"] * p["g"] * shares / b), rtol=1e-8)


def test_voltage_trim_after_a_failure_is_the_least_electrical_power():
    """With voltage inputs the trim minimises sum V_i i_i.  Level hover fixes the thrusts' balance,
    E T = w; in steady state P(T) = R i^2 + Ke Omega i with Omega = sqrt(T / b), i = d Omega^2 / Kt
    (docs/conventions.md "Motor model"), so the optimum is that of SLSQP on T (independent)."""
    p = load_parameters("hexa")
    trim = solve_hover(_functions("hexa", inputs="voltage"), failed_rotors=(2,))
    assert trim.allocation.objective == "least electrical power"

    def power(t):
        w = np.sqrt(np.maximum(t, 0) / p.b)
        i = p.d * w**2 / p["Kt"]
        return float(np.sum(p["R"] * i**2 + p["Ke"] * w * i))

    E = p.effectiveness()[2:6, [0, 2, 3, 4, 5]]
    weight = [p["m"] * p["g"], 0, 0, 0]
    qp = minimize(
        power,
        np.full(5, weight[0] / 5),
        constraints=[{"type": "eq", "fun": lambda t: E @ t - weight}],
        bounds=[(0, None)] * 5,
        method="SLSQP",
        options={"ftol": 1e-14, "maxiter": 500},
    )
    assert qp.success
    thrusts = [r.thrust for k, r in enumerate(trim.rotors) if k != 1]
    np.testing.assert_allclose(thrusts, qp.x, rtol=1e-5)
    volts = [steady_state(p, r.speed)[0] for r in trim.rotors]
    np.testing.assert_allclose(trim.u, volts, rtol=1e-12, atol=1e-12)


def test_tilted_hexa_holds_a_pitched_hover(capsys):
    """trim --pitch 10: in body axes the rotor thrusts E (b Omega^2) carry the weight R^T (0, 0, m g)
    with no moment (fully actuated); level-hover vehicles refuse a held attitude."""
    assert main(["trim", "--params", "tilted-hexa", "--pitch", "10", "--json"]) == 0
    trim = json.loads(capsys.readouterr().out)
    assert trim["fully_actuated"] and trim["effectiveness_rank"] == 6 and trim["attitude_given"]
    assert trim["euler_deg"] == pytest.approx([0.0, 10.0, 0.0], abs=1e-12)
    p = load_parameters("tilted-hexa")
    thrusts = np.array([r["thrust_N"] for r in trim["rotors"]])
    wrench = p.effectiveness() @ thrusts
    theta = math.radians(10)
    weight_body = p["m"] * p["g"] * np.array([-math.sin(theta), 0.0, math.cos(theta)])
    np.testing.assert_allclose(wrench[:3], weight_body, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(wrench[3:], 0.0, atol=1e-13)
    assert main(["trim", "--params", "hexa", "--pitch", "10"]) == 2
    assert "needs a fully actuated vehicle" in capsys.readouterr().err


def test_failed_rotor_columns_of_b_are_zero():
    fns = _functions("hexa", inputs="voltage")
    lin = linearize(fns, solve_hover(fns, failed_rotors=(3,)))
    k = fns.model.input_index("V_3")
    assert not np.any(lin.B[:, k]) and np.any(lin.B[:, fns.model.input_index("V_2")])


# --- the studies -----------------------------------------------------------------------------------
@pytest.mark.slow
def test_tilted_hexa_lqr_recovers_from_an_upset_about_a_pitched_hover(capsys):
    assert main(["simulate", "lqr", "--params", "tilted-hexa", "--hold-pitch", "10", "--no-figures", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["trim_euler_deg"] == pytest.approx([0.0, 10.0, 0.0], abs=1e-9)
    clipped = result["runs"][1]
    assert clipped["diverged_at"] is None and clipped["final_max_error"] < 1e-3


@pytest.mark.slow
def test_failure_study_recovers_on_the_hexa_and_reports_the_loss_on_the_paper_quadrotor(capsys):
    assert main(["simulate", "failure", "--params", "hexa", "--no-figures", "--json"]) == 0
    hexa = json.loads(capsys.readouterr().out)
    assert hexa["recovered"] and hexa["ended"] == "end of the run"
    assert max(abs(e) for e in hexa["final_position_error_m"]) < 1e-3 and hexa["altitude_loss_m"] < 0.2
    assert hexa["failed_trim_u"][0] == 0.0 and min(hexa["failed_trim_u"][1:]) > 200
    assert main(["simulate", "failure", "--no-figures", "--json"]) == 0
    quad = json.loads(capsys.readouterr().out)
    assert not quad["recovered"] and quad["failed_trim_u"] is None
    assert "no hover trim with constant yaw exists" in quad["no_trim_reason"]
    assert quad["ended"] in ("lost altitude", "non-finite state")
    assert hexa["redesigned"] and hexa["unstabilizable_reason"] is None and not quad["redesigned"]


@pytest.mark.slow
def test_no_lqr_about_a_trim_that_stops_another_rotor_of_the_tilted_hexa(capsys):
    """The tilted hexa without rotor 1 hovers with rotor 4 stopped: 2 b Omega_4 = 0 zeroes its
    column of B, and two attitude modes at 0 are left that no rotor reaches (the PBH test of
    test_trim_linearize's).  The failure study says so and does not redesign (it redesigned, and
    the run diverged, claiming nothing); simulate lqr about that trim is one line and exit 2."""
    argv = ["simulate", "failure", "--params", "tilted-hexa", "--duration", "1.5", "--fail-time", "0.5"]
    assert main([*argv, "--no-figures", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["failed_trim_u"][0] == 0.0 and out["failed_trim_u"][3] == 0.0
    assert not out["redesigned"] and not out["recovered"]
    assert out["unstabilizable_reason"].startswith("no feedback can stabilise it: 2 modes that no input reaches")
    assert "the trim stops rotor 4" in out["unstabilizable_reason"]
    assert main([*argv, "--no-figures"]) == 0
    assert "No LQR about it: the healthy LQR flies on" in capsys.readouterr().out
    assert main(["simulate", "lqr", "--params", "tilted-hexa", "--failed-rotor", "1", "--no-figures"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "no LQR about this trim: no feedback can stabilise it" in err


@pytest.mark.slow
def test_lqr_reports_each_rotors_limit_and_leaves_a_failed_rotor_out_of_its_input_range(tmp_path, capsys):
    """A hexa whose rotor 1 has its own 0.24 m propeller (a lighter load: a higher top speed at
    V_nom, the motor's steady speed) prints its limits as a range of top speeds, not rotor 1's
    as every rotor's; and with rotor 1 failed, the inputs' range is the working rotors' (the
    failed one's 0 is not a lowest input)."""
    text = preset_path("hexa").read_text()
    first = text.index("spin", text.index("[[rotor]]"))
    file = tmp_path / "own.toml"
    file.write_text(text[: text.index("\n", first)] + "\nD = 0.24" + text[text.index("\n", first) :])
    p = load_parameters(file)
    tops = [steady_speed(p, p["V_nom"], i) for i in range(1, 7)]
    assert tops[0] > tops[1] == pytest.approx(max(tops[1:]))
    assert main(["simulate", "lqr", "--params", str(file), "--duration", "2", "--no-figures"]) == 0
    assert f"(limits [0, {tops[1]:.4g} to {tops[0]:.4g}] rad/s)" in capsys.readouterr().out
    argv = ["simulate", "lqr", "--params", "hexa", "--failed-rotor", "1", "--duration", "2", "--no-figures", "--json"]
    assert main(argv) == 0
    runs = json.loads(capsys.readouterr().out)["runs"]
    assert all(r["lowest_input"] > 0.0 for r in runs)  # the five working rotors turn; rotor 1 is held at 0


@pytest.mark.slow
def test_the_trims_rotor_thrusts_with_translational_lift_balance_the_weight_on_tilted_rotors():
    """The tilted hexa with translational lift alone ([aero] k_h) at 8 m/s: the sum of the reported
    rotor thrusts along their axes, turned to inertial axes by the trim's attitude, is the weight
    (by hand: no drag, so no other force).  The report takes each rotor's lift across its own axis, k_h (|v|^2 - (v . a_i)^2), as
    the model does; across z_B it missed the weight by 0.05 N.  With rotor 1 failed the model's
    lumped lift, which does not depend on Omega, still acts on it, and the report says so."""
    text = preset_path("tilted-hexa").read_text() + "\n[aero]\nk_h = 2.5e-3\n"
    p = parse_parameters(tomllib.loads(text), "lift")
    axes = np.array([r.axis for r in p.geometry])
    weight = p["m"] * p["g"]
    for failed in ((), (1,)):
        trim = solve_trim(build_functions(build_model(p)), velocity=(8.0, 0.0, 0.0), failed_rotors=failed)
        phi, theta, psi = trim.euler_angles
        rotation = (
            np.array([[math.cos(psi), -math.sin(psi), 0], [math.sin(psi), math.cos(psi), 0], [0, 0, 1]])
            @ np.array([[math.cos(theta), 0, math.sin(theta)], [0, 1, 0], [-math.sin(theta), 0, math.cos(theta)]])
            @ np.array([[1, 0, 0], [0, math.cos(phi), -math.sin(phi)], [0, math.sin(phi), math.cos(phi)]])
        )
        force = rotation @ sum(r.thrust * a for r, a in zip(trim.rotors, axes))
        np.testing.assert_allclose(force, [0.0, 0.0, weight], atol=1e-9 * weight)
        v = rotation.T @ np.array([8.0, 0.0, 0.0])  # the air in body axes
        lift_1 = 2.5e-3 * (v @ v - (v @ axes[0]) ** 2)  # rotor 1's, by hand
        assert trim.rotors[0].thrust == pytest.approx(p.b * trim.rotors[0].speed ** 2 + lift_1, rel=1e-12)


@pytest.mark.slow
@pytest.mark.parametrize(
    "study",
    [["simulate", "mpc"], ["simulate", "failure", "--fail-rotor", "2"], ["simulate", "montecarlo", "--samples", "4"]],
)
def test_every_study_that_designs_an_lqr_refuses_a_trim_no_feedback_stabilises(study, tmp_path, capsys):
    """The tilted hexa without its rotor 1 table (five rotors) hovers with rotor 3 stopped: two
    attitude modes at 0 that no rotor reaches.  The MPC (its terminal cost and its LQR), the
    failure study's healthy LQR and the Monte Carlo's nominal design refuse it in one line, as
    simulate lqr does (they designed an LQR about it, and flew it, without a word)."""
    text = preset_path("tilted-hexa").read_text()
    first = text.index("\n[[rotor]]")
    second = text.index("\n[[rotor]]", first + 1)
    file = tmp_path / "five.toml"
    file.write_text(text[:first] + text[second:])
    assert main([*study, "--params", str(file), "--no-figures"]) == 2
    warning, error = capsys.readouterr().err.strip().splitlines()  # the rank warning of five tilted rotors
    assert "effectiveness rank 5 < 6" in warning
    assert error.startswith("quadgen: error: ") and "no LQR about this trim: no feedback can stabilise it" in error
    assert "the trim stops rotor 3" in error


# --- the sweep over every airframe preset ----------------------------------------------------------
@pytest.mark.parametrize("config", sweep(AIRFRAME_CONFIGURATIONS, ids=config_id, covering=AIRFRAME_FAST))
def test_every_airframe_preset_trims_and_holds_its_hover_in_c(built, config):
    """Build (C = CasADi is the build's verification, and test_c_code's bit-for-bit sweep), trim to
    the residual tolerance, and fly 1 s of the C's simulate at the trim: the hover holds."""
    result, c = built(**config, real="double")
    trim = result.trim
    assert trim.residual <= RESIDUAL_TOLERANCE and result.no_hover is None
    assert result.verified_points > 0
    limit = result.linear.max_stable_dt
    dt = min(0.01, 0.5 * limit) if math.isfinite(limit) else 0.01
    n = int(math.ceil(1.0 / dt))
    x = c.simulate(trim.x, np.tile(trim.u, (n, 1)), dt)
    model = result.functions.model
    drift = np.abs(x[-1] - trim.x)
    scale = np.maximum(1.0, np.abs(trim.x))
    assert np.all(drift <= 1e-9 * scale), dict(zip(model.state_names, drift))
    # the build's summary gives every rotor's hover, not rotor 1's (the hframe's rear rotors turn faster)
    speeds = [r.speed for r in trim.rotors]
    volts = [r.voltage for r in trim.rotors]
    text = summary(result)
    if f"{min(speeds):.6g}" == f"{max(speeds):.6g}":
        assert f"hover: rotor speed {speeds[0]:.6g} rad/s" in text
    else:
        assert f"hover: rotor speeds {min(speeds):.6g} to {max(speeds):.6g} rad/s" in text
        assert f"{min(volts):.4g} to {max(volts):.4g} V per motor" in text


def test_presets_state_their_lumped_inertia():
    """Each airframe preset's inertia is the lumped model its comment states: motor point masses at
    the hubs plus a central sphere (I = 0.4 m r^2), Ix = sum m (y^2 + z^2) + I_hub, ..."""
    lumped = {"hexa": (0.08, 0.08), "octo": (0.08, 0.1), "coax8": (0.08, 0.1), "hframe": (0.06, 0.05)}
    lumped["omnicopter"] = (0.04, 0.06)
    lumped["tilted-hexa"] = lumped["hexa"]
    measured = {"crazyflie"}  # identified inertia, its sources named (test_the_crazyflie_preset_is_its_sources)
    assert set(lumped) == set(AIRFRAME_PRESETS) - measured
    for name, (m_motor, radius) in lumped.items():
        p = load_parameters(name)
        r = np.array([g.position for g in p.rotors])
        hub = p["m"] - m_motor * len(r)
        i_hub = 0.4 * hub * radius**2
        expected = [
            m_motor * np.sum(r[:, 1] ** 2 + r[:, 2] ** 2) + i_hub,
            m_motor * np.sum(r[:, 0] ** 2 + r[:, 2] ** 2) + i_hub,
            m_motor * np.sum(r[:, 0] ** 2 + r[:, 1] ** 2) + i_hub,
        ]
        np.testing.assert_allclose([p["Ix"], p["Iy"], p["Iz"]], expected, rtol=1e-9, err_msg=name)
        assert "Source:" in preset_path(name).read_text()


def test_coaxial_pairs_share_an_axis_line_and_spin_opposite():
    rotors = load_parameters("coax8").rotors
    for upper, lower in zip(rotors[0::2], rotors[1::2]):
        assert upper.position[:2] == lower.position[:2] and upper.position[2] > lower.position[2]
        assert upper.spin == -lower.spin


# --- the aerodynamic terms of a tilted rotor ------------------------------------------------------
def test_aerodynamic_terms_of_a_tilted_rotor_rotate_with_it():
    """The disc-frame terms are covariant: a rotor along R0 z_B at R0 r in the airflow R0 v has the
    force and moment R0 F, R0 M of the rotor along z_B at r in the airflow v (R0 any rotation)."""
    k = aero.AeroCoefficients((0, 0, 0), sp.Float(0.3), sp.Float(0.1), sp.Float(0.02), sp.Float(0.05), (0, 0, 0))
    r = sp.Matrix([0.2, -0.1, 0.05])
    v = sp.Matrix([3.0, -1.0, 0.5])
    omega = sp.Matrix([0.3, -0.2, 0.1])
    R0 = sp.Matrix(sp.rot_axis1(0.4).T * sp.rot_axis2(-0.7).T * sp.rot_axis3(1.1).T)
    plain = aero.aero_wrench((Rotor(1, r, 1),), (400.0,), v, omega, k)
    tilted = aero.aero_wrench(
        (Rotor(1, R0 * r, 1, sp.ImmutableMatrix(R0 * sp.Matrix([0, 0, 1]))),), (400.0,), R0 * v, R0 * omega, k
    )
    np.testing.assert_allclose(np.array(tilted.force, float), np.array(R0 * plain.force, float), rtol=1e-12)
    np.testing.assert_allclose(np.array(tilted.moment, float), np.array(R0 * plain.moment, float), rtol=1e-12)


# --- bad rotor tables ------------------------------------------------------------------------------
def _hexa_with(tmp_path, edit) -> str:
    table = _table("hexa")
    edit(table)
    return _write(tmp_path, table)


def _write(tmp_path, table) -> str:
    lines = ["rotor = []"] if table.get("rotor") == [] else []
    for section, values in table.items():
        if section == "rotor":
            continue
        lines.append(f"[{section}]")
        lines += [f"{k} = {_toml(v)}" for k, v in values.items()]
    for rotor in table.get("rotor", []):
        lines.append("[[rotor]]")
        lines += [f"{k} = {_toml(v)}" for k, v in rotor.items()]
    path = tmp_path / "bad.toml"
    path.write_text("\n".join(lines) + "\n")
    return str(path)


def _toml(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    return repr(v)


def _set(path, value):
    def edit(table):
        *keys, last = path
        target = table
        for key in keys:
            target = target[key]
        target[last] = value

    return edit


BAD_TABLES = {
    "zero axis": (_set(("rotor", 2, "axis"), [0, 0, 0]), "rotor[3].axis = [0, 0, 0]: is zero"),
    "spin 2": (_set(("rotor", 0, "spin"), 2), "rotor[1].spin = 2: must be +1"),
    "spin true": (_set(("rotor", 0, "spin"), True), "rotor[1].spin = true: must be +1"),
    "spin missing": (lambda t: t["rotor"][4].pop("spin"), "rotor[5].spin: missing"),
    "same disc": (
        lambda t: t["rotor"][1].update(position=list(t["rotor"][0]["position"])),
        "rotor[2].position = [0.238156986040721, 0.1375, 0.0]: rotor 1 is at the same position with the same axis",
    ),
    "no rotor": (lambda t: t.update(rotor=[]), "rotor: 0 rotors; an airframe has 1 to 16"),
    "too many": (
        lambda t: t.update(
            rotor=[{"position": [0.3 * math.cos(k), 0.3 * math.sin(k), 0.0], "spin": 1} for k in range(MAX_ROTORS + 1)]
        ),
        "rotor: 17 rotors; an airframe has 1 to 16",
    ),
    "with frame": (_set(("model", "frame"), "x"), 'model.frame = "x": given together with [[rotor]] tables'),
    "with l": (_set(("body", "l"), 0.2), "body.l = 0.2: given together with [[rotor]] tables"),
    "unknown key": (_set(("rotor", 0, "tilt"), 10), "rotor[1].tilt = 10: unknown key"),
    "short position": (
        _set(("rotor", 0, "position"), [0.1, 0.2]),
        "rotor[1].position = [0.1, 0.2]: must be an array of three",
    ),
    "bad unit": (_set(("rotor", 0, "position"), ["2 kg", 0, 0]), 'its x component "2 kg": unit of the wrong dimension'),
    "paper form": (
        _set(("model", "rotation"), "paper"),
        'model.rotation = "paper": the paper form (eqs. 12-14) models the paper\'s plus or x quadrotor only',
    ),
    "b with CT": (
        lambda t: t["rotor"][1].update(b=1.5e-5, CT=0.1),
        "rotor[2].b = 1.5e-05: given together with rotor[2].CT, which also sets it; give b or the propeller",
    ),
    "d with D": (
        lambda t: t["rotor"][2].update(d=2.5e-7, D=0.2),
        "rotor[3].d = 2.5e-07: given together with rotor[3].D, which also sets it",
    ),
    "negative b": (_set(("rotor", 3, "b"), -1e-5), "rotor[4].b = -1e-05: must be > 0"),
    "J of the wrong unit": (_set(("rotor", 0, "J"), "2 g*cm"), 'rotor[1].J = "2 g*cm": unit of the wrong dimension'),
    "not positive definite": (
        lambda t: t["body"].update(Ixy=0.03),
        "body.Ixy = 0.03: with Ixy = 0.03, Ixz = 0, Iyz = 0 the inertia tensor is not positive definite",
    ),
}


@pytest.mark.parametrize("case", list(BAD_TABLES))
def test_bad_rotor_table_is_one_line_and_exit_2(case, tmp_path, capsys):
    edit, message = BAD_TABLES[case]
    path = _hexa_with(tmp_path, edit)
    assert main(["show", "--params", path]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert err.startswith(f"quadgen: error: {path}: ") and message in err, err


def test_a_rank_deficient_rotor_set_warns_naming_the_rotor_at_the_centre(tmp_path):
    table = _table("hexa")
    table["rotor"] = [{"position": [0.0, 0.0, 0.0], "spin": 1}, {"position": [0.2, 0.0, 0.0], "spin": -1}]
    with pytest.warns(QuadgenWarning, match=r"rank 2 < 4\); rotor 1 is at the centre of mass"):
        parse_parameters(table, "two rotors")


def test_products_of_inertia_enter_eulers_equations(tmp_path):
    """With Ixz != 0, omega_dot = I^-1 (tau - omega x I omega) (NumPy's solve, independent of SymPy's
    symbolic inverse) in the hframe preset, at a random state with zero inputs' moments aside."""
    fns = _functions("hframe", rotation="quaternion")
    p = fns.model.params
    assert p["Ixz"] != 0 and "Ixz" in fns.parameter_names
    rng = np.random.default_rng(7)
    x = fns.model.with_attitude(np.zeros(fns.model.nx), 0.1, -0.2, 0.3)
    names = fns.model.state_names
    omega = rng.uniform(-2, 2, 3)
    x[[names.index(n) for n in ("omega_x", "omega_y", "omega_z")]] = omega
    u = rng.uniform(250, 350, 4)
    xdot = np.array(fns.dynamics(x, u)).ravel()
    got = xdot[[names.index(n) for n in ("omega_x", "omega_y", "omega_z")]]
    wrench = p.effectiveness() @ (p.b * u**2)
    J, I = p.J_rot, p.inertia_tensor()
    h = J * sum(r.spin * w * np.array(r.axis) for r, w in zip(p.rotors, u))
    want = np.linalg.solve(I, wrench[3:] - np.cross(omega, I @ omega) - np.cross(omega, h))
    np.testing.assert_allclose(got, want, rtol=1e-12)


def test_inertia_checks_of_a_runtime_parameter_vector():
    fns = _functions("hframe")
    names = fns.parameter_names
    p = fns.default_parameters
    p[names.index("Ixz")] = 0.02
    from quadgen.codegen.functions import check_parameter_vector

    with pytest.raises(Exception, match="not positive definite"):
        check_parameter_vector(fns.model, p)


def test_wrench_mode_refuses_a_rank_deficient_airframe(tmp_path):
    table = _table("hexa")
    table["rotor"] = [{"position": [0.2 * k, 0.0, 0.0], "spin": (-1) ** k} for k in range(1, 5)]
    table["model"]["inputs"] = "wrench"
    with pytest.raises(ParameterError, match="rank 3 of 4"):
        parse_parameters(table, "collinear")


def test_failed_rotor_refused_with_wrench_inputs():
    with pytest.raises(Exception, match="a failed rotor with wrench inputs"):
        solve_hover(_functions("hexa", inputs="wrench"), failed_rotors=(1,))


def test_held_attitude_of_a_trim_that_cannot_exist_is_one_line(capsys):
    with pytest.raises(InfeasibleHover):
        solve_hover(_functions("coax8"), attitude=(0.0, 0.1))


def test_batch_runs_of_an_airframe_equal_single_runs(built):
    """P_simulate_batch of the hexacopter: each run equals P_simulate bit for bit, with the
    geometry among the runtime parameters (rotor 2 moved for the second run)."""
    result, c = built(preset="hexa", rotation="exact", inputs="speed", inductance=False, real="double")
    trim, model = result.trim, result.functions.model
    rng = np.random.default_rng(4)
    x0s = np.tile(trim.x, (3, 1)) + rng.uniform(-0.05, 0.05, (3, model.nx))
    us = np.tile(trim.u, (3, 200, 1)) * rng.uniform(0.99, 1.01, (3, 200, model.nu))
    params = np.tile(c.params_default, (3, 1))
    params[1, list(result.functions.parameter_names).index("rotor2_y")] *= 1.05
    states, status = c.simulate_batch(x0s, us, 1e-3, params=params, threads=2, path="batch")
    assert np.all(status == -1)
    for k in range(3):
        np.testing.assert_array_equal(states[k], c.simulate_p(x0s[k], us[k], 1e-3, params[k]))
    assert np.max(np.abs(states[1] - c.simulate(x0s[1], us[1], 1e-3))) > 0  # the moved rotor acts


@pytest.mark.slow
def test_monte_carlo_on_an_airframe(capsys):
    """The LQR Monte Carlo study on the hexacopter: the nominal vehicle (zero spread) recovers in
    every sample, as on the paper's."""
    argv = ["simulate", "montecarlo", "--params", "hexa", "--samples", "8", "--executor", "local"]
    assert main([*argv, "--spread", "m=0", "--mc-duration", "4", "--no-figures", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["recovery"] == 1.0 and data["samples"] == 8


def test_show_lists_the_rotors_of_an_airframe(capsys):
    assert main(["show", "--params", "tilted-hexa"]) == 0
    out = capsys.readouterr().out
    assert "body.l" not in out and "Rotors: position [m], axis, spin" in out
    assert "  2   (0, 0.275, 0)  (-0.34202, 0, 0.939693)  +1" in out  # rotor 2 at 90 deg, tilted about x_B
    assert "force_x = " in out and "n_rotors=6" in out


def test_the_crazyflie_preset_is_its_sources():
    """The preset's b and d from Foerster's fits at full command (thrust 2.130295e-11 c^2 +
    1.032633e-6 c + 5.48456e-4 N, speed 0.04076521 c + 380.8359 rad/s, torque 0.005964552 m times
    the thrust, c = 65535), its rotors on the firmware's 0.046 m arms, and its stand-in motor's
    steady speed at V_nom that same full-command speed."""
    from quadgen.model import motor

    p = load_parameters("crazyflie")
    c = 65535.0
    thrust = 2.130295e-11 * c**2 + 1.032633e-6 * c + 5.48456e-4
    speed = 0.04076521 * c + 380.8359
    assert p.b == pytest.approx(thrust / speed**2, rel=1e-12)
    assert p.d == pytest.approx(0.005964552 * p.b, rel=1e-12)
    assert [np.hypot(*g.position[:2]) for g in p.rotors] == pytest.approx([0.046] * 4, rel=1e-12)
    assert [g.spin for g in p.rotors] == [1, -1, 1, -1]  # M1, M3 counter-clockwise seen from above
    assert motor.steady_speed(p, p["V_nom"]) == pytest.approx(speed, rel=1e-9)
    assert p["m"] == 0.027 and "Foerster" in preset_path("crazyflie").read_text()
