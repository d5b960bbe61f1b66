"""The paper-conformance report: the comparer finds differences, the report covers every item."""

import json
import math

import pytest
import sympy as sp

from quadgen.model import paper_equations as paper
from quadgen.model.conformance import compare_expressions, conformance_report
from quadgen.model.parameters import preset_names
from quadgen.sims.cli import main

EXPECTED_ITEMS = [
    "2",
    "7.U1",
    "7.U2",
    "7.U3",
    "7.U4",
    "8",
    "9",
    "10",
    "11",
    "12",
    "13",
    "14",
    "18",
    "19",
    "IV.apex",
    "IV.z16",
]

a, b, k, x, y = sp.symbols("a b k x y", real=True)


def test_comparer_agrees_on_equal_and_trig_identical_expressions():
    assert compare_expressions(a * (x + y), a * x + a * y, {x, y}) == []
    assert compare_expressions(sp.sin(x) ** 2 + sp.cos(x) ** 2, sp.Integer(1), {x}) == []


def test_comparer_names_sign_factor_and_missing_terms():
    (sign,) = compare_expressions(a * x + b * y, a * x - b * y, {x, y})
    assert sign.startswith("opposite sign") and "y" in sign
    (factor,) = compare_expressions(a * x + b * y, a * x + 2 * b * y, {x, y})
    assert factor.startswith("factor 2")
    (missing,) = compare_expressions(a * x + b * y, a * x, {x, y})
    assert "lacks the term b*y" in missing
    (extra,) = compare_expressions(a * x, a * x + k * y, {x, y})
    assert "has a term k*y" in extra
    (whole,) = compare_expressions(a * x - b * y, b * y - a * x, {x, y})
    assert whole.startswith("opposite sign of the whole expression")


def test_report_covers_every_listed_item(paper_params):
    findings = conformance_report(paper_params)
    assert [f.equation for f in findings] == EXPECTED_ITEMS
    assert {f.verdict for f in findings} <= {"agrees", "differs"}
    assert all(f.detail for f in findings)


def test_report_follows_the_transcription(paper_params, monkeypatch):
    """Correct a printed equation and its verdict flips: findings come from comparing."""
    before = {f.equation: f.verdict for f in conformance_report(paper_params)}
    fixed = dict(paper.EQ7_INPUTS, U4=-paper.EQ7_INPUTS["U4"])
    monkeypatch.setattr(paper, "EQ7_INPUTS", fixed)
    broken = dict(
        paper.EQ9_14_ACCELERATIONS,
        **{"11": -paper.g + 2 * sp.cos(paper.phi) * sp.cos(paper.theta) * paper.U1 / paper.m},
    )
    monkeypatch.setattr(paper, "EQ9_14_ACCELERATIONS", broken)
    after = {f.equation: f for f in conformance_report(paper_params)}
    assert before["7.U4"] != after["7.U4"].verdict == "agrees"
    assert before["11"] == "agrees" and after["11"].verdict == "differs"
    assert after["11"].detail.startswith("factor 2")


def test_yaw_moment_sign_follows_the_spin_directions(paper_params):
    """Independent physics: a CCW rotor (2, 4) spun faster yaws the body clockwise (negative)."""
    findings = {f.equation: f for f in conformance_report(paper_params)}
    # Printed U4 is + for rotors 2 and 4, so it must be reported as of opposite sign.
    assert findings["7.U4"].verdict == "differs" and "opposite sign" in findings["7.U4"].detail


def test_printed_b_is_per_rev_per_second(paper_params):
    findings = {f.equation: f for f in conformance_report(paper_params)}
    ratio = paper.EQ18_B.value / paper_params.b
    assert ratio == pytest.approx((2 * math.pi) ** 2, rel=1e-3)  # printed CT rho D^4 to 4 digits
    assert f"{ratio:.4g}" in findings["18"].detail and "CT*rho*D^4 =" in findings["18"].detail


def test_printed_d_is_found_to_use_ct(paper_params):
    """Hand: CT rho D^5 = 0.121 * 1.255 * 0.254^5 = 1.6055e-4, within 0.3 % of the printed 1.61e-4,
    while CP rho D^5 = 6.568e-5 is 2.45 times smaller."""
    finding = {f.equation: f for f in conformance_report(paper_params)}["19"]
    assert finding.verdict == "differs"
    assert "matches CT*rho*D^5 = 0.0001605" in finding.detail and "no 2*pi conversion" in finding.detail
    assert "inconsistent with the print" in finding.detail


def test_section_iv_figures_against_hand_kinematics(paper_params):
    m, g = paper_params["m"], paper_params["g"]
    acc = 19.8 / m - g
    v2, z2 = acc * 2, 0.5 * acc * 4
    apex = z2 + v2**2 / (2 * g)
    z16 = z2 + v2 * 14 - 0.5 * g * 14**2
    findings = {f.equation: f for f in conformance_report(paper_params)}
    assert f"{apex:.6g}" in findings["IV.apex"].detail and findings["IV.apex"].verdict == "agrees"
    assert f"{z16:.6g}" in findings["IV.z16"].detail and findings["IV.z16"].verdict == "differs"
    assert z16 == pytest.approx(-134.925283, abs=1e-6)  # the section IV figure, from the simulation


def test_cli_json_lists_the_same_items(capsys):
    assert main(["check-paper", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["equation"] for r in rows] == EXPECTED_ITEMS
    assert all(set(r) == {"equation", "verdict", "detail"} for r in rows)


def test_cli_text_report(capsys):
    assert main(["check-paper"]) == 0
    out = capsys.readouterr().out
    for item in EXPECTED_ITEMS:
        assert f"({item})" in out
    assert "16 items compared" in out


def test_cli_show(capsys):
    assert main(["show"]) == 0
    out = capsys.readouterr().out
    assert "rotation=paper inputs=speed frame=plus" in out and "d(psi_dot)/dt" in out
    assert "motor.rated_speed" in out and "1364.18" in out  # 13027 rpm in rad/s
    assert main(["show", "--latex"]) == 0
    assert r"\frac" in capsys.readouterr().out


def _vehicle_file(tmp_path, old, new):
    from quadgen.model.parameters import preset_path

    text = preset_path().read_text()
    assert old in text
    path = tmp_path / "other.toml"
    path.write_text(text.replace(old, new, 1))
    return path


def _cli_rows(capsys, *args):
    assert main(["check-paper", "--json", *args]) == 0
    return {r["equation"]: r for r in json.loads(capsys.readouterr().out)}


def test_other_vehicle_numeric_rows_use_the_papers_vehicle(tmp_path, capsys, paper_params):
    """A 2 kg file: the section IV figures are still those of the paper's 0.53 kg vehicle."""
    path = _vehicle_file(tmp_path, "m = 0.53 ", "m = 2.0 ")
    mine, preset = _cli_rows(capsys, "--params", str(path)), _cli_rows(capsys)
    assert list(mine) == EXPECTED_ITEMS
    assert {k: r["verdict"] for k, r in mine.items()} == {k: r["verdict"] for k, r in preset.items()}
    m, g = paper_params["m"], paper_params["g"]  # hand kinematics as above, for the paper's mass
    acc = 19.8 / m - g
    z16 = 2 * acc + 2 * acc * 14 - 0.5 * g * 14**2
    row = mine["IV.z16"]["detail"]
    assert f"{z16:.6g}" in row and "off by -0.4353 m" in row
    assert "paper's own vehicle (preset:paper, Table I: body.m = 0.53 kg, body.g = 9.81 m/s^2)" in row
    assert f"{path} has body.m = 2 kg" in row
    # The 2 kg vehicle's own figure (about -958.7 m) is not reported against the paper's print.
    acc2 = 19.8 / 2.0 - g
    assert f"{2 * acc2 + 2 * acc2 * 14 - 0.5 * g * 14**2:.6g}" not in row
    # b and d depend on the propeller only, which the file shares with the paper: no note.
    for item in ("18", "19"):
        assert mine[item]["detail"] == preset[item]["detail"]
    for k in EXPECTED_ITEMS[:12]:  # the symbolic rows do not depend on the values
        assert mine[k]["detail"] == preset[k]["detail"]


def test_other_propeller_b_and_d_use_the_papers_propeller(tmp_path, capsys):
    path = _vehicle_file(tmp_path, "D = 0.254 ", "D = 0.3 ")
    mine, preset = _cli_rows(capsys, "--params", str(path)), _cli_rows(capsys)
    for item in ("18", "19"):
        assert mine[item]["verdict"] == preset[item]["verdict"]
        assert mine[item]["detail"].startswith(
            preset[item]["detail"] + "; with the paper's own vehicle (preset:paper, Table II"
        )
        assert mine[item]["detail"].endswith(f"{path} has propeller.D = 0.3 m")
    for item in ("IV.apex", "IV.z16"):  # m and g are the paper's
        assert mine[item]["detail"] == preset[item]["detail"]


@pytest.mark.slow
def test_check_paper_on_a_file_with_aero_compares_the_paper_form_and_says_so(paper_params, capsys):
    """The aero preset (quaternion form, [aero] terms; check-paper refused it) is compared as the
    paper's vehicle in the paper form without the aerodynamic terms: its report is the default
    preset's, row by row, and the text says what was left out."""
    from quadgen.model import load_parameters

    aero = load_parameters("aero")
    assert aero.aero and aero.options.rotation == "quaternion"
    got = [f.as_dict() for f in conformance_report(aero)]
    assert got == [f.as_dict() for f in conformance_report(paper_params)]
    main(["check-paper", "--params", "aero"])
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("note: the paper's equations are compared with quadgen's paper form") and (
        'rotation = "quaternion"' in out[0]
    )
    assert out[1] == "note: the file's [aero] terms are left out: the paper's model has none"
    main(["check-paper"])
    assert not capsys.readouterr().out.startswith("note:")


@pytest.mark.slow
def test_show_names_common_subexpressions_of_long_equations_and_they_read_back(capsys):
    """show --params aero printed 176 KB, lines of 4,600 columns: its equations are now given with
    their common subexpressions named, a few KB, and the text read back (each a_k substituted in
    order) is the model's f at random points; --full prints them expanded; --latex is a document."""
    import numpy as np

    from quadgen.model import build_model, load_parameters

    assert main(["show", "--params", "aero"]) == 0
    out = capsys.readouterr().out
    assert len(out) < 12_000 and "Common subexpressions (a0 to a" in out
    text = out.split("Parameters (")[0]
    names, model = {}, build_model(load_parameters("aero"))
    symbols = {s.name: s for s in model.h.free_symbols | model.stage_exprs.free_symbols}
    equations = {}
    for line in text.splitlines():
        lhs, eq, rhs = line.strip().partition(" = ")
        if not eq:
            continue
        expr = sp.sympify(rhs, locals={**symbols, **names, "Max": sp.Max})
        if lhs[0] == "a" and lhs[1:].isdigit():
            names[lhs] = expr
        else:
            equations[lhs] = expr
    rng = np.random.default_rng(1)
    for _ in range(3):
        stage_symbols = {sig.symbol for sig in model.stage}
        point = {s: sp.Float(rng.uniform(0.5, 1.5)) for s in symbols.values() if s not in stage_symbols}
        stage = {sig.symbol: equations[sig.name].xreplace(point) for sig in model.stage}
        for sig, expr in zip(model.states, model.h):
            want = float(sp.sympify(expr).xreplace(stage).xreplace(point))
            got = float(equations[f"d({sig.name})/dt"].xreplace(stage).xreplace(point))
            assert got == pytest.approx(want, rel=1e-12, abs=1e-12), sig.name
    assert main(["show", "--params", "aero", "--full"]) == 0
    assert len(capsys.readouterr().out) > 100_000
    assert main(["show", "--latex"]) == 0
    latex = capsys.readouterr().out.strip()
    assert latex.startswith(r"\documentclass{article}") and latex.endswith(r"\end{document}")
    assert latex.count(r"\begin{align*}") == latex.count(r"\end{align*}") == 2
    assert r"\frac{d}{dt} \dot{\psi} &=" in latex and r"\tau_{x} &=" in latex
    assert "motor.rated_speed" in latex.split(r"\begin{verbatim}")[1]  # the parameter table, inside


# Every shipped vehicle (aero: its subexpressions named), and the widest equations expanded; the
# fast lane compiles the aero preset's.
LATEX_CASES = [
    pytest.param(args, marks=() if args == ["--params", "aero"] else pytest.mark.slow)
    for args in ([["--params", name] for name in preset_names()] + [["--params", "aero", "--full"]])
]


@pytest.mark.parametrize("args", LATEX_CASES, ids=lambda a: "-".join(x.strip("-") for x in a[1:]))
def test_show_latex_compiles_with_pdflatex(args, tmp_path, capsys):
    """``quadgen show --latex > model.tex`` is a document pdflatex compiles as it is, for every
    shipped vehicle (configurations with ``_`` in their names, the aero preset's named
    subexpressions) and the expanded aero equations."""
    import shutil
    import subprocess

    assert shutil.which("pdflatex"), "pdflatex is required (.ci/run installs texlive-latex-base)"
    assert main(["show", "--latex", *args]) == 0
    (tmp_path / "model.tex").write_text(capsys.readouterr().out)
    run = subprocess.run(
        ["pdflatex", "-interaction=nonstopmode", "-halt-on-error", "model.tex"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 0, run.stdout[-2000:]
    assert (tmp_path / "model.pdf").stat().st_size > 0
