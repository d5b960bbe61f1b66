"""Rotors with coefficients of their own: a ``[[rotor]]`` table's ``b``, ``d``, propeller (``D``,
``CT``, ``CP``) and ``J``.

The test airframe is tests/data/airframes/hexa-mixed-rotors.toml: the hexa preset with rotor 2 on
its own propeller (CT, CP), rotor 4 with its own b and d, rotor 5 with a heavier propeller (J).
Each number is checked against something independent of the derivation: the conventions' formulas
for b and d written out here, a Newton-Euler derivative in NumPy from those formulas, the balance
of forces and moments at the trim, and PX4's effectiveness formula.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from helpers import AIRFRAME_FILES
from quadgen.codegen.functions import build_functions, check_parameter_vector
from quadgen.codegen.trim import RESIDUAL_TOLERANCE, solve_hover
from quadgen.model.errors import QuadgenError
from quadgen.model.parameters import load_parameters
from quadgen.model.quadrotor import build_model
from quadgen.sims.cli import main

MIXED = next(p for p in AIRFRAME_FILES if p.stem == "hexa-mixed-rotors")
OWN = {2: ("CT", "CP"), 4: ("b", "d"), 5: ("J",)}  # what each rotor of MIXED gives (its file)


@pytest.fixture(scope="module")
def mixed():
    return load_parameters(MIXED)


def _by_hand(params):
    """(b_i, d_i, J_i) of each rotor from the file's numbers: b = CT rho D^4 / (2 pi)^2,
    d = CP rho D^5 / (2 pi)^3 (docs/conventions.md), J = Jr + J_propeller."""
    v = params.values
    rho, diameter = v["rho"], v["D"]
    out = []
    for g in params.geometry:
        own = dict(g.coefficients)
        ct, cp = own.get("CT", v["CT"]), own.get("CP", v["CP"])
        b = own.get("b", ct * rho * diameter**4 / (2 * math.pi) ** 2)
        d = own.get("d", cp * rho * diameter**5 / (2 * math.pi) ** 3)
        out.append((b, d, v["Jr"] + own.get("J", v["J"])))
    return np.array(out)


def test_each_rotor_has_the_coefficients_its_table_gives(mixed):
    hand = _by_hand(mixed)
    got = np.array([(c.b, c.d, c.J_rot) for c in mixed.rotor_coefficients])
    assert got == pytest.approx(hand, rel=1e-15)
    assert got[3, :2].tolist() == [1.5e-5, 2.5e-7]  # rotor 4's own b and d, as written
    assert got[4, 2] == pytest.approx(2.82e-7 + 0.5e-7, rel=1e-15)  # Jr + "0.5 g*cm^2"
    same = [i for i in range(6) if i + 1 not in OWN]
    assert np.all(got[same] == [mixed.b, mixed.d, mixed.J_rot])
    assert not mixed.has_uniform_rotors and load_parameters("hexa").has_uniform_rotors


def test_own_coefficients_are_parameters_of_f_with_the_files_values(mixed):
    model = build_model(mixed)
    values = {q.name: q.value for q in model.parameters}
    hand = _by_hand(mixed)
    expected = {"rotor2_b": hand[1, 0], "rotor2_d": hand[1, 1], "rotor4_b": 1.5e-5, "rotor4_d": 2.5e-7}
    expected["rotor5_J_rot"] = hand[4, 2]
    for name, value in expected.items():
        assert values[name] == pytest.approx(value, rel=1e-15), name
    own = {n for n in values if n.startswith("rotor") and n.split("_", 1)[1] in ("b", "d", "J_rot")}
    assert own == set(expected)  # rotors without their own keep the airframe's b, d, J_rot
    with pytest.raises(QuadgenError, match=r"rotor4_b = -1.0 N\*s\^2: must be > 0"):
        p = np.array([q.value for q in model.parameters])
        p[[q.name for q in model.parameters].index("rotor4_b")] = -1.0
        check_parameter_vector(model, p)


def test_effectiveness_matrix_column_is_each_rotors_own_drag_over_thrust(mixed):
    """E column i = [a_i; r_i x a_i - s_i (d_i / b_i) a_i], by hand; the symbolic E of the
    derivation evaluated, and Parameters.effectiveness, both equal it."""
    hand = _by_hand(mixed)
    columns = []
    for g, (b, d, _j) in zip(mixed.geometry, hand):
        r, a = np.array(g.position), np.array(g.axis)
        columns.append(np.concatenate([a, np.cross(r, a) - g.spin * d / b * a]))
    expected = np.array(columns).T
    model = build_model(mixed)
    values = {**model.airframe.values(), **model.parameter_values}
    symbolic = np.array(model.effectiveness.xreplace(values), dtype=float)
    assert symbolic == pytest.approx(expected, rel=1e-14, abs=1e-17)
    assert mixed.effectiveness() == pytest.approx(expected, rel=1e-14, abs=1e-17)


def _rotation(q):
    w, x, y, z = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def _newton_euler(params, x, volts):
    """xdot of the quaternion form with voltage inputs (no inductance), in NumPy from the
    conventions: rotor i thrusts b_i Omega_i^2 a_i, its drag reacts -s_i d_i Omega_i^2 a_i, its
    motor J_i Omega_i_dot = Kt (V_i - Ke Omega_i) / R - d_i Omega_i^2, and the rotors' momentum
    h = sum J_i s_i Omega_i a_i gives -omega x h - sum J_i s_i Omega_i_dot a_i."""
    v, hand = params.values, _by_hand(params)
    q, omega, speeds = x[6:10], x[10:13], x[13:]
    force, moment, h, spin_up = np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3)
    rates = []
    for g, (b, d, j), w, volt in zip(params.geometry, hand, speeds, volts):
        r, a = np.array(g.position), np.array(g.axis)
        rate = (v["Kt"] * (volt - v["Ke"] * w) / v["R"] - d * w * w) / j
        rates.append(rate)
        force += b * w * w * a
        moment += np.cross(r, b * w * w * a) - g.spin * d * w * w * a
        h += j * g.spin * w * a
        spin_up -= j * g.spin * rate * a
    inertia = params.inertia_tensor()
    torque = moment + spin_up - np.cross(omega, inertia @ omega) - np.cross(omega, h)
    omega_dot = np.linalg.solve(inertia, torque)
    acc = _rotation(q) @ force / v["m"] - np.array([0, 0, v["g"]])
    w_, x_, y_, z_ = q
    ox, oy, oz = omega
    q_dot = 0.5 * np.array(
        [
            -x_ * ox - y_ * oy - z_ * oz,
            w_ * ox + y_ * oz - z_ * oy,
            w_ * oy - x_ * oz + z_ * ox,
            w_ * oz + x_ * oy - y_ * ox,
        ]
    )
    return np.concatenate([[x[1], acc[0], x[3], acc[1], x[5], acc[2]], q_dot, omega_dot, rates])


def test_derivative_with_own_coefficients_equals_newton_euler_by_hand(mixed):
    """At random states, CasADi's f of the quaternion form with voltage inputs (every rotor's b,
    d and J in the mixer, the motors, the gyroscopic and spin-up terms) equals the NumPy
    derivation; both are double sums of a few terms, so they agree to rounding (1e-12 relative)."""
    params = mixed.replace(rotation="quaternion", inputs="voltage")
    functions = build_functions(build_model(params))
    model = functions.model
    assert model.state_names[13:] == tuple(f"Omega_{i}" for i in range(1, 7))
    rng = np.random.default_rng(7)
    for _ in range(20):
        x = rng.normal(size=model.nx)
        x[6:10] /= np.linalg.norm(x[6:10])
        x[13:] = rng.uniform(200, 450, 6)
        volts = rng.uniform(3, 12, 6)
        got = np.array(functions.dynamics(x, volts)).ravel()
        expected = _newton_euler(params, x, volts)
        assert got == pytest.approx(expected, rel=1e-12, abs=1e-12 * np.max(np.abs(expected)))


@pytest.mark.parametrize("inputs", ["speed", "voltage"])
def test_hover_of_unequal_rotors_balances_forces_and_moments(mixed, inputs):
    """The trim's rotor speeds give, with each rotor's own b and d, thrust m g and no moment; the
    trim's per-rotor report is b_i Omega_i^2 and d_i Omega_i^2."""
    params = mixed.replace(inputs=inputs)
    trim = solve_hover(build_functions(build_model(params)))
    assert trim.residual <= RESIDUAL_TOLERANCE
    hand = _by_hand(params)
    speeds = np.array([r.speed for r in trim.rotors])
    thrusts = hand[:, 0] * speeds**2
    wrench = params.effectiveness() @ thrusts
    weight = params["m"] * params["g"]
    assert wrench[2] == pytest.approx(weight, rel=1e-12)
    assert np.abs(wrench[3:]) == pytest.approx(np.zeros(3), abs=1e-12 * weight)
    assert [r.thrust for r in trim.rotors] == pytest.approx(thrusts, rel=1e-12)
    assert [r.drag_torque for r in trim.rotors] == pytest.approx(hand[:, 1] * speeds**2, rel=1e-12)
    assert len(set(np.round(speeds, 6))) == 6  # unequal rotors turn at unequal speeds


def test_actuator_limit_of_each_rotor_is_its_own_steady_speed(mixed):
    """Omega_max,i solves Kt (V_nom - Ke Omega) / R = d_i Omega^2 (a quadratic, by hand)."""
    v, hand = mixed.values, _by_hand(mixed)
    limits = mixed.options.mode.actuator_limits(mixed)
    k = v["Kt"] * v["Ke"] / v["R"]
    for top, d in zip(limits.u_max, hand[:, 1]):
        assert top == pytest.approx(
            (-k + math.sqrt(k * k + 4 * d * v["Kt"] * v["V_nom"] / v["R"])) / (2 * d), rel=1e-14
        )
    assert len(set(limits.u_max)) == 3  # the airframe's, rotor 2's, rotor 4's


def test_show_marks_each_rotors_own_coefficients(capsys):
    assert main(["show", "--params", str(MIXED)]) == 0
    out = capsys.readouterr().out
    rows = {int(line.split()[0]): line for line in out.split("Rotors:")[1].split("Derived")[0].splitlines()[1:]}
    assert rows[2].count("*") == 2 and rows[4].count("*") == 2 and rows[5].count("*") == 1
    assert all("*" not in rows[i] for i in (1, 3, 6))


def test_rotorpy_export_refuses_rotors_with_their_own_coefficients(capsys, tmp_path):
    assert main(["export", "rotorpy", "--params", str(MIXED), "--out", str(tmp_path / "q.py")]) == 2
    err = capsys.readouterr().err.strip()
    assert "rotor 2, 4, 5 has its own coefficients; RotorPy 3.0 has one k_eta and one k_m" in err
    assert len(err.splitlines()) == 1


def test_px4_rotors_with_different_ct_and_km_get_their_own_b_and_d(tmp_path, capsys):
    """PX4 rotors whose CT and |KM| differ import as tables with b = CT / Omega_full^2 and d = |KM| b;
    the effectiveness quadgen derives is PX4's (column [a; r x a - KM a] in FLU), and the export
    gives back each rotor's CT and KM."""
    full_speed = 800.0
    frd = [
        ((0.2, 0.2, 0.0), 0.05, 6.5),
        ((-0.2, -0.2, 0.0), 0.05, 6.5),
        ((0.2, -0.2, 0.0), -0.04, 5.0),
        ((-0.2, 0.2, 0.0), -0.06, 7.0),
    ]
    lines = ["param set-default CA_ROTOR_COUNT 4"]
    for i, ((x, y, z), km, ct) in enumerate(frd):
        lines += [
            f"param set-default CA_ROTOR{i}_{k} {v!r}"
            for k, v in (("PX", x), ("PY", y), ("PZ", z), ("KM", km), ("CT", ct))
        ]
    source = tmp_path / "4099_mixed"
    source.write_text("\n".join(lines) + "\n")
    out = tmp_path / "mixed.toml"
    assert main(["import", "px4", str(source), "--out", str(out)]) == 2
    assert "give --full-speed" in capsys.readouterr().err
    assert main(["import", "px4", str(source), "--out", str(out), "--full-speed", str(full_speed)]) == 0
    params = load_parameters(out)
    for g, ((x, y, z), km, ct), c in zip(params.geometry, frd, params.rotor_coefficients):
        assert c.b == pytest.approx(ct / full_speed**2, rel=1e-15) and c.d == pytest.approx(abs(km) * c.b, rel=1e-15)
        assert g.spin == (1 if km > 0 else -1) and g.position == (x, -y, -z)
    px4 = []
    for (x, y, z), km, _ct in frd:
        r, a = np.array([x, -y, -z]), np.array([0.0, 0.0, 1.0])  # FRD -> FLU; PX4's default axis is up
        px4.append(np.concatenate([a, np.cross(r, a) - km * a]))
    assert params.effectiveness() == pytest.approx(np.array(px4).T, rel=1e-14, abs=1e-16)
    capsys.readouterr()
    assert main(["export", "px4", "--params", str(out), "--full-speed", str(full_speed)]) == 0
    exported = dict(line.split()[2:4] for line in capsys.readouterr().out.splitlines() if line.startswith("param"))
    for i, (_pos, km, ct) in enumerate(frd):
        assert float(exported[f"CA_ROTOR{i}_CT"]) == pytest.approx(ct, rel=1e-14)
        assert float(exported[f"CA_ROTOR{i}_KM"]) == pytest.approx(km, rel=1e-14)


@pytest.mark.parametrize(
    ("text", "si"),
    [
        ('"1.5e-5 N/(rad/s)^2"', 1.5e-5),
        ('"1.5e-5 N*s^2"', 1.5e-5),
        ('"1.6449e-7 N/rpm^2"', 1.6449e-7 / (2 * math.pi / 60) ** 2),
    ],
)
def test_a_rotors_own_b_in_units(text, si, tmp_path):
    path = tmp_path / "units.toml"
    path.write_text(MIXED.read_text().replace("b = 1.5e-5 ", f"b = {text} ", 1))
    assert load_parameters(path).rotor_coefficients[3].b == pytest.approx(si, rel=1e-12)


def test_a_rotors_own_b_per_hertz_squared_is_ambiguous(tmp_path, capsys):
    path = tmp_path / "hz.toml"
    path.write_text(MIXED.read_text().replace("b = 1.5e-5 ", 'b = "5.9e-4 N/Hz^2" ', 1))
    assert main(["show", "--params", str(path)]) == 2
    assert 'rotor[4].b = "5.9e-4 N/Hz^2": ' in capsys.readouterr().err
