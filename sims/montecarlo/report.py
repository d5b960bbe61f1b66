"""The report of the Monte Carlo study: its summary table and its figure."""

from __future__ import annotations

from quadgen.sims import figures_io
from quadgen.sims.montecarlo.statistics import MonteCarloResult


def summary_table(result: MonteCarloResult) -> str:
    d = result.as_dict()
    c = d["criterion"]
    s = d["settling_s"]
    fmt = lambda v: "-" if v is None else f"{v:.3g} s"  # noqa: E731
    spread = (
        ", ".join(
            [f"{k}={v:g}" for k, v in d["spread"].items() if v]
            + [f"{k}=+-{v:g}" for k, v in d["absolute_spread"].items()]
        )
        or "none"
    )
    ident = d["from_identification"]
    if ident is not None:
        spread += f"; {', '.join(ident['parameters'])} normal from {ident['file']}"
    lines = [
        f"Monte Carlo LQR hover recovery: {d['samples']} vehicles, seed {d['seed']}, {d['distribution']} "
        f"spread {spread} ({d['redraws']} unphysical draws redrawn); upset {result.config.initial}",
        f"  recovered: {d['recovered']} of {d['samples']} ({100 * d['recovery']:.2f} %), diverged {d['diverged']}; "
        f"criterion |position error| < {c['position_m']:g} m and |angle error| < {c['angle_deg']:g} deg "
        f"for the last {c['hold_s']:g} s of {c['duration_s']:g} s",
        f"  settling time (recovered runs): p50 {fmt(s['p50'])}, p90 {fmt(s['p90'])}, p99 {fmt(s['p99'])}; "
        f"nominal vehicle from the largest upset {fmt(d['nominal_settling_s'])}",
        "  largest position error at the end: "
        + ", ".join(
            f"{k} " + ("diverged" if v is None else f"{v:.3g} m") for k, v in d["final_position_error_m"].items()
        ),
        f"  {d['executor']}, {d['workers']} worker(s), {d['chunks']} chunks: {d['samples_per_second']:.4g} samples/s",
    ]
    if d["by_decile"]:
        lines.append("  recovery [%] per decile of each parameter (low .. high):")
        for name, row in d["by_decile"].items():
            lines.append(
                f"    {name:<6}" + " ".join("  -" if r is None else f"{100 * r:>5.1f}" for r in row["recovery"])
            )
    lines.append("  worst cases:")
    for w in d["worst"]:
        pars = ", ".join(
            [
                f"{k}={v / result.plan.nominal[result.plan.parameter_names.index(k)]:.3f}x"
                for k, v in w["parameters"].items()
                if d["spread"][k]
            ]
            + [f"{k}={v:.3g}" for k, v in w["parameters"].items() if k in d["absolute_spread"]]
        )
        verdict = (
            "recovered"
            if w["recovered"]
            else f"diverged at {w['diverged_at']:g} s"
            if w["diverged_at"] is not None
            else "not recovered"
        )
        score = "inf" if w["score"] is None else f"{w['score']:.3g}"
        lines.append(
            f"    #{w['index']}: {verdict}, final error {score} x band; {pars or 'nominal'}; upset "
            + ", ".join(f"{k}={v:.3g}" for k, v in w["initial"].items())
        )
    return "\n".join(lines)


def plot(result: MonteCarloResult, folder) -> list[str]:
    t = result.times
    fig, ax = figures_io.new_figure(
        2,
        2,
        width=11.0,
        title=f"Monte Carlo LQR hover recovery: {result.index.size} vehicles, {100 * result.recovery:.1f} % recover",
    )
    for row, (which, unit, nominal) in enumerate(
        (("altitude", "z - z* [m]", result.nominal_altitude), ("tilt", "tilt [deg]", result.nominal_tilt))
    ):
        a = ax[row][0]
        a.fill_between(t, result.envelope(which, 0.01), result.envelope(which, 0.99), alpha=0.3, label="1-99 %")
        a.plot(t, result.envelope(which, 0.5), label="median")
        a.plot(t, nominal, "k--", lw=1, label="nominal, largest upset")
        figures_io.label(a, "time [s]", unit, f"{which} envelope" if row == 0 else "")
    settled = result.settling[result.recovered]
    a = ax[0][1]
    a.hist(settled, bins=min(50, max(5, settled.size // 20)) if settled.size else 5)
    figures_io.label(a, "settling time [s]", "vehicles", "settling time (recovered)", legend=False)
    a = ax[1][1]
    names = result.most_influential()
    if len(names) == 2:
        j = [result.plan.parameter_names.index(n) for n in names]
        rel = 100 * (result.values[:, j] / result.plan.nominal[j] - 1.0)
        ok = result.recovered
        a.scatter(rel[ok, 0], rel[ok, 1], s=4, c="tab:green", label="recovered")
        a.scatter(rel[~ok, 0], rel[~ok, 1], s=10, c="tab:red", marker="x", label="not recovered")
        figures_io.label(
            a,
            f"{names[0]} deviation [%]",
            f"{names[1]} deviation [%]",
            "recovery against the two most influential parameters",
        )
    else:
        a.text(0.5, 0.5, "fewer than two parameters spread", ha="center", va="center", transform=a.transAxes)
        figures_io.label(a, "", "", "recovery against the parameters", legend=False)
    return [figures_io.save(fig, folder, "montecarlo")]
