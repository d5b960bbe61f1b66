"""LQR hover: a discrete LQR from the zero-order-hold A, B, closed on the nonlinear model
through the generated C.

The gain comes from scipy's discrete Riccati solver, u = u* - K (x - x*), evaluated every
``dt``; between updates the compiled ``P_step`` integrates the nonlinear model (in sub-steps
below the RK4 stability limit).  The vehicle starts tilted and displaced.  A second run clips
the inputs to the actuator limits: rotor speeds in [0, Omega_max(V_nom)], or voltages in
[0, V_nom].  Wrench inputs are flown as rotor speeds, whose limits are physical.

From a large enough upset (e.g. 30 deg roll and a 3 m offset) the unclipped law commands
negative rotor speeds; since thrust is b Omega^2 the sign of the command is lost and that run
diverges, while the clipped run recovers.  A diverging run ends at the first non-finite state.
"""

from __future__ import annotations

import math
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy.linalg

from quadgen.codegen.build import build
from quadgen.codegen.c_runtime import CModel, NonFiniteState
from quadgen.codegen.trim import steady_speed
from quadgen.model.parameters import Parameters
from quadgen.sims import figures_io


@dataclass(frozen=True)
class LqrConfig:
    params: Parameters
    dt: float = 0.01  # [s] control period
    duration: float = 10.0  # [s]
    roll_deg: float = 15.0
    pitch_deg: float = -10.0
    offset: tuple[float, float, float] = (1.0, -1.0, 0.5)  # [m] initial position error
    position_weight: float = 10.0
    angle_weight: float = 10.0
    input_weight: float = 1e-4  # per (rad/s)^2 or V^2 of each input
    velocity_weight: float = 1.0


@dataclass(frozen=True)
class LqrRun:
    label: str
    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    saturated_steps: int
    diverged_at: float | None = None  # [s] when the state stopped being finite, if it did


@dataclass(frozen=True)
class LqrResult:
    config: LqrConfig
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    x_trim: np.ndarray
    u_trim: np.ndarray
    K: np.ndarray
    closed_loop_eigenvalues: np.ndarray  # of Ad - Bd K
    u_min: np.ndarray
    u_max: np.ndarray
    runs: tuple[LqrRun, ...] = field(default=())

    def final_error(self, run: LqrRun) -> float | None:
        """max |x - x*| at the end of the run; None if it diverged."""
        if run.diverged_at is not None:
            return None
        return float(np.max(np.abs(run.x[-1] - self.x_trim)))

    def as_dict(self) -> dict:
        return {"state_names": list(self.state_names), "input_names": list(self.input_names),
                "K": self.K.tolist(), "spectral_radius": float(np.max(np.abs(self.closed_loop_eigenvalues))),
                "u_min": self.u_min.tolist(), "u_max": self.u_max.tolist(),
                "runs": [{"label": r.label, "final_max_error": self.final_error(r), "saturated_steps": r.saturated_steps,
                          "diverged_at": r.diverged_at,
                          "peak_input": float(np.max(r.u)), "lowest_input": float(np.min(r.u))} for r in self.runs]}


def _flight_params(params: Parameters) -> Parameters:
    inputs = "voltage" if params.options.inputs == "voltage" else "speed"
    return params.replace(inputs=inputs, real="double")


def design(A_d: np.ndarray, B_d: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Discrete LQR gain K = (R + B'PB)^-1 B'PA, P from the discrete algebraic Riccati equation."""
    P = scipy.linalg.solve_discrete_are(A_d, B_d, Q, R)
    return np.linalg.solve(R + B_d.T @ P @ B_d, B_d.T @ P @ A_d)


def run(config: LqrConfig, progress=lambda msg: None) -> LqrResult:
    from quadgen.codegen.linearize import linearize

    params = _flight_params(config.params)
    with tempfile.TemporaryDirectory(prefix="quadgen-lqr-") as tmp:
        progress("lqr: building and compiling the C model")
        built = build(params, Path(tmp) / "model")
        fns = built.functions
        model = fns.model
        cmodel = CModel(built.out_dir / f"{params.codegen.prefix}.c", params.codegen.prefix, "double", model.nx, model.nu)
        trim = built.trim
        lin = linearize(fns, trim, dt=config.dt)
        weights = np.ones(model.nx)
        for i, name in enumerate(model.state_names):
            if name in ("x", "y", "z"):
                weights[i] = config.position_weight
            elif name in ("phi", "theta", "psi"):
                weights[i] = config.angle_weight
            elif name.endswith("_dot"):
                weights[i] = config.velocity_weight
            else:  # motor speeds and currents: regulated only through the body states
                weights[i] = 1e-6
        Q = np.diag(weights)
        R = config.input_weight * np.eye(model.nu)
        K = design(lin.Ad, lin.Bd, Q, R)
        eig = np.linalg.eigvals(lin.Ad - lin.Bd @ K)

        if params.options.inputs == "voltage":
            u_min, u_max = np.zeros(model.nu), np.full(model.nu, params["V_nom"])
        else:
            u_min, u_max = np.zeros(model.nu), np.full(model.nu, steady_speed(params, params["V_nom"]))
        x0 = trim.x.copy()
        x0[model.state_index("phi")] = math.radians(config.roll_deg)
        x0[model.state_index("theta")] = math.radians(config.pitch_deg)
        for name, off in zip(("x", "y", "z"), config.offset):
            x0[model.state_index(name)] += off
        # RK4 sub-steps of at most half the stability limit of the fastest mode.
        n_sub = max(1, math.ceil(config.dt / (0.5 * lin.max_stable_dt))) if np.isfinite(lin.max_stable_dt) else 1
        runs = []
        for label, clip in (("unsaturated", False), ("saturated at the actuator limits", True)):
            progress(f"lqr: closed loop, {label}")
            n = int(round(config.duration / config.dt))
            xs = np.empty((n + 1, model.nx))
            us = np.empty((n, model.nu))
            xs[0] = x0
            saturated = 0
            diverged = None
            for k in range(n):
                u = trim.u - K @ (xs[k] - trim.x)
                if clip:
                    clipped = np.clip(u, u_min, u_max)
                    saturated += int(np.any(clipped != u))
                    u = clipped
                us[k] = u
                try:
                    xs[k + 1] = cmodel.simulate(xs[k], np.tile(u, (n_sub, 1)), config.dt / n_sub)[-1]
                except NonFiniteState:
                    xs[k + 1] = np.nan
                if not np.all(np.isfinite(xs[k + 1])):
                    diverged = (k + 1) * config.dt
                    xs, us = xs[: k + 1], us[: k + 1]
                    break
            t = np.arange(len(xs)) * config.dt
            runs.append(LqrRun(label, t, xs, us[: len(xs) - 1] if diverged else us, saturated, diverged))
    return LqrResult(config, model.state_names, model.input_names, trim.x, trim.u, K, eig, u_min, u_max, tuple(runs))


def summary_table(result: LqrResult) -> str:
    d = result.as_dict()
    c = result.config
    lines = [f"LQR hover (discrete, dt = {c.dt:g} s): spectral radius of Ad - Bd K = {d['spectral_radius']:.6f}",
             f"  start: roll {c.roll_deg:g} deg, pitch {c.pitch_deg:g} deg, position offset {c.offset} m",
             "  gain K (rows: inputs; columns: " + ", ".join(result.state_names) + "):"]
    for name, row in zip(result.input_names, result.K):
        lines.append(f"    {name:<8}" + " ".join(f"{v:>9.3g}" for v in row))
    for r in d["runs"]:
        if r["diverged_at"] is not None:
            lines.append(f"  {r['label']}: DIVERGED at t = {r['diverged_at']:g} s (inputs in "
                         f"[{r['lowest_input']:.4g}, {r['peak_input']:.4g}]; a negative rotor speed still gives "
                         "positive thrust b Omega^2, so the linear law loses its sign)")
            continue
        lines.append(f"  {r['label']}: max |x - x*| after {c.duration:g} s = {r['final_max_error']:.3g}; "
                     f"inputs in [{r['lowest_input']:.4g}, {r['peak_input']:.4g}], saturated in {r['saturated_steps']} steps "
                     f"(limits [{result.u_min[0]:.4g}, {result.u_max[0]:.4g}])")
    return "\n".join(lines)


def plot(result: LqrResult, folder) -> list[str]:
    fig, ax = figures_io.new_figure(3, 2, width=11.0, title="LQR hover recovery on the nonlinear model (generated C)")
    idx = {n: i for i, n in enumerate(result.state_names)}
    for col, r in enumerate(result.runs):
        for name in ("x", "y", "z"):
            ax[0][col].plot(r.t, r.x[:, idx[name]], label=name)
        figures_io.label(ax[0][col], "time [s]", "position [m]", r.label)
        for name in ("phi", "theta", "psi"):
            ax[1][col].plot(r.t, np.degrees(r.x[:, idx[name]]), label=name)
        figures_io.label(ax[1][col], "time [s]", "angle [deg]")
        for j, name in enumerate(result.input_names):
            ax[2][col].plot(r.t[:-1], r.u[:, j], label=name)
        ax[2][col].axhline(result.u_max[0], color="k", ls=":", lw=0.8, label="limit")
        ax[2][col].axhline(result.u_min[0], color="k", ls=":", lw=0.8)
        unit = "V" if result.input_names[0].startswith("V") else "rad/s"
        figures_io.label(ax[2][col], "time [s]", f"input [{unit}]")
    return [figures_io.save(fig, folder, "lqr_hover")]


def main(argv: list[str] | None = None) -> int:
    """``quadgen simulate lqr [options]``."""
    from quadgen.sims.studies import main_for

    return main_for("lqr")(argv)
