"""The identification report: a text table, a JSON document and figures
(docs/how-to/identify.md "The report and the identified file")."""

from __future__ import annotations

import math

import numpy as np

from quadgen.sims.identification.estimate import BIASES, CHANNELS, CONFIDENCE, Z95, Identification


def normalized_coefficients(result: Identification) -> dict[str, dict]:
    """With normalised commands: k_T = b Omega_full^2 [N] and k_Q = d Omega_full^2 [N m], the
    thrust and drag torque of one rotor at a command of 1 (and k_Q / k_T [m]), with intervals."""
    full = result.settings.full_speed
    out = {}
    for name, coefficient, unit in (("b", "k_T", "N"), ("d", "k_Q", "N*m")):
        if name in result.estimates:
            e = result.estimates[name]
            out[coefficient] = _entry(e.value * full**2, e.se * full**2, unit)
    if "b" in result.estimates and "d" in result.estimates:
        i, j = result.names.index("b"), result.names.index("d")
        b, d = result.estimates["b"].value, result.estimates["d"].value
        grad = np.zeros(len(result.names))
        grad[i], grad[j] = -d / b**2, 1.0 / b
        out["k_Q/k_T"] = _entry(d / b, math.sqrt(float(grad @ result.covariance @ grad)), "m")
    return out


def _entry(value: float, se: float, unit: str) -> dict:
    return {"value": value, "se": se, "ci95": [value - Z95 * se, value + Z95 * se], "unit": unit}


def as_dict(result: Identification, logs: list[dict], holdout: dict | None = None) -> dict:
    """Everything the report says, as JSON-ready data (SI units)."""
    s = result.settings
    return {
        "logs": logs,
        "settings": {
            "estimate": list(s.estimate),
            "full_speed_rad_s": s.full_speed,
            "inertia_ratio": s.inertia_ratio,
            "accel_bias": s.accel_bias,
            "filter": {"kind": "Savitzky-Golay", "window_s": s.filter_window, "order": s.filter_order},
            "confidence": CONFIDENCE,
        },
        "method": result.method,
        "samples_fitted": len(result.t),
        "estimates": {
            n: {
                **_entry(e.value, e.se, e.unit),
                "start": e.start,
                "derived": e.derived,
                "effective_samples": None if e.derived else e.effective_samples,
            }
            for n, e in result.estimates.items()
        },
        "normalized_commands": normalized_coefficients(result) if s.full_speed != 1.0 else {},
        "covariance": {"names": list(result.names), "matrix": result.covariance.tolist()},
        "correlation": {"names": list(result.names), "matrix": result.correlation.tolist()},
        "channels": [
            {
                "name": c.name,
                "unit": c.unit,
                "rmse": c.rmse,
                "r2": c.r2,
                "samples": c.samples,
            }
            for c in result.channels
        ],
        "autocorrelation_lags": result.lags,
        "condition_number": result.condition_number,
        "tau_scan": {"tau_s": result.tau_scan[0].tolist(), "cost": result.tau_scan[1].tolist()},
        "holdout": holdout,
        "notes": list(result.notes),
    }


def text(result: Identification, logs: list[dict], holdout: dict | None = None) -> str:
    """The report as a table for the terminal."""
    lines = []
    for log in logs:
        windows = ", ".join(f"{a:g}-{b:g} s" for a, b in log["windows"]) or "all of it"
        lines.append(
            f"log {log['name']} ({log['format']}, {log['rate_hz']:.1f} Hz, sha256 {log['sha256'][:12]}): {windows}"
        )
        lines += [f"  {n}" for n in log["notes"]]
    lines += [f"note: {n}" for n in result.notes]
    how = (
        f"filter Savitzky-Golay {result.settings.filter_window * 1e3:g} ms, order {result.settings.filter_order}"
        if result.method == "equation error"
        else "output error (the gyro itself against the simulated rates; the equation error's fit as the start)"
    )
    lines.append(f"{len(result.t)} samples fitted; {how}")
    lines.append("")
    lines.append(
        f"{'estimate':10s} {'value':>12s} {'std. error':>11s}   {'95 % interval':27s} {'base file':>11s} {'n_eff':>8s}  unit"
    )
    for n, e in result.estimates.items():
        lo, hi = e.interval
        mark = " (from the inertia ratio)" if e.derived else ""
        n_eff = "" if e.derived else f"{e.effective_samples:8.0f}"
        lines.append(
            f"{n:10s} {e.value:12.5g} {e.se:11.3g}   [{lo:11.5g}, {hi:11.5g}]  {e.start:11.5g} {n_eff:>8s}  {e.unit}{mark}"
        )
    extra = normalized_coefficients(result) if result.settings.full_speed != 1.0 else {}
    if extra:
        lines.append("")
        lines.append(f"per rotor at a command of 1 (Omega_full = {result.settings.full_speed:g} rad/s):")
        for n, e in extra.items():
            lines.append(
                f"{n:10s} {e['value']:12.5g} {e['se']:11.3g}   [{e['ci95'][0]:11.5g}, {e['ci95'][1]:11.5g}]  {'':11s}  {e['unit']}"
            )
    lines.append("")
    lines.append("correlation:")
    names = list(result.names)
    # columns wide enough that long names (thrust_model_factor, gyro_bias_x) stay apart
    width = max(8, 1 + max(len(n) for n in names))
    label = max(10, 1 + max(len(n) for n in names))
    lines.append(" " * label + "".join(f"{n:>{width}s}" for n in names))
    for i, n in enumerate(names):
        lines.append(f"{n:{label}s}" + "".join(f"{result.correlation[i, j]:{width}.3f}" for j in range(len(names))))
    lines.append("")
    lines.append(f"{'channel':12s} {'RMSE':>10s} {'R^2':>7s}  unit")
    for c in result.channels:
        lines.append(f"{c.name:12s} {c.rmse:10.4g} {c.r2:7.3f}  {c.unit}")
    lines.append(
        f"(the intervals count the residuals' autocorrelation over {result.lags} lags: n_eff is the number of "
        f"independent samples each is worth; condition number of the scaled Jacobian {result.condition_number:.3g})"
    )
    if holdout:
        lines.append("")
        lines.append(f"held-out replay ({holdout['samples']} samples): RMSE base file -> identified")
        for name in CHANNELS:
            a, b = holdout["base"][name], holdout["identified"][name]
            lines.append(f"  {name:12s} {a:10.4g} -> {b:10.4g}")
    biases = [n for n in result.estimates if n in BIASES]
    if biases:
        lines.append("accelerometer offsets are the sensor's: the report gives them, the identified file not")
    return "\n".join(lines) + "\n"


def plot(result: Identification, folder) -> list[str]:
    """Figures: measured against predicted (time series of the six channels), the residuals,
    and the tau scan.  Returns the paths written."""
    from quadgen.sims.figures_io import new_figure, save

    written = []
    fig, grid = new_figure(6, 1, width=9.0, height_per_row=1.8, title="identification: measured against predicted")
    axes = [row[0] for row in grid]
    # the fitted samples one after the other (the logs have clocks of their own)
    t = np.arange(len(result.t)) * float(np.median(np.diff(result.t)))
    for c, ax in enumerate(axes):
        ax.plot(t, result.measured[:, c], lw=0.6, label="measured (filtered)")
        ax.plot(t, result.predicted[:, c], lw=0.6, label="model")
        ax.set_ylabel(f"{result.channels[c].name} [{result.channels[c].unit}]")
    axes[0].legend(loc="upper right", fontsize="small")
    axes[-1].set_xlabel("fitted samples [s], the windows one after the other")
    written.append(save(fig, folder, "identify_fit"))
    fig, grid = new_figure(2, 3, width=11.0, height_per_row=3.0, title="identification: residuals")
    for c, ax in enumerate([ax for row in grid for ax in row]):
        ax.hist(result.measured[:, c] - result.predicted[:, c], bins=80)
        ax.set_xlabel(f"residual {result.channels[c].name} [{result.channels[c].unit}]")
        ax.set_ylabel("samples")
    written.append(save(fig, folder, "identify_residuals"))
    taus, costs = result.tau_scan
    if len(taus) > 1:
        fig, grid = new_figure(1, 1, width=6.0, height_per_row=3.5)
        ax = grid[0][0]
        ax.semilogx(taus, costs, "o-")
        if "tau" in result.estimates:
            ax.axvline(result.estimates["tau"].value, color="k", ls="--", label="estimate")
            ax.legend()
        ax.set_xlabel("tau [s]")
        ax.set_ylabel("weighted cost after a Gauss-Newton step [1]")
        ax.set_title("the rotor-speed lag: cost against tau")
        written.append(save(fig, folder, "identify_tau_scan"))
    return written
