"""The paper's future work: how far does the vehicle move sideways after it tilts?

Two parts, each in the three rotational formulations (the quaternion form integrates the same
body-rate physics as the exact form, so those two agree to the integrator's tolerance):

* **hold**: start at roll phi and pitch theta, at rest, with equal rotor speeds giving the
  thrust that keeps the altitude, T = m g / (cos phi cos theta).  The attitude stays put and
  the closed form is a constant lateral acceleration: x'' = g tan(theta),
  y'' = -g tan(phi) / cos(theta), z'' = 0 (eqs. 9-11 at psi = 0).
* **manoeuvre**: start level and reach the same attitude in ``rotate_time`` by a bang-bang
  moment profile designed on the paper form's double integrator (alpha = 4 angle / t^2,
  reversed at half time), then hold.  For a single-axis tilt the two formulations agree; for
  combined roll and pitch the exact form's Euler-angle kinematics couple the axes and the
  paths part.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from quadgen.codegen.functions import build_functions
from quadgen.model.errors import QuadgenError
from quadgen.model.input_modes import WrenchMode
from quadgen.model.parameters import ROTATIONS
from quadgen.model.quadrotor import build_model
from quadgen.model.signals import SignalKind
from quadgen.sims import figures_io
from quadgen.sims.simulate import Segment, SimulationResult, simulate, thrust_to_input
from quadgen.sims.study_configs import TiltConfig


@dataclass(frozen=True)
class TiltRun:
    rotation: str
    hold: SimulationResult
    manoeuvre: SimulationResult


@dataclass(frozen=True)
class TiltResult:
    config: TiltConfig
    runs: tuple[TiltRun, ...]
    accel_x: float  # closed-form lateral accelerations during the hold [m/s^2]
    accel_y: float

    def closed_form(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(x, y) [m] of the hold from rest at the origin."""
        return 0.5 * self.accel_x * t**2, 0.5 * self.accel_y * t**2

    def hold_error(self, run: TiltRun) -> float:
        """max |(x, y, z) - closed form| [m] over the hold."""
        xs, ys = self.closed_form(run.hold.t)
        return float(
            max(
                np.max(np.abs(run.hold.state("x") - xs)),
                np.max(np.abs(run.hold.state("y") - ys)),
                np.max(np.abs(run.hold.state("z"))),
            )
        )

    def as_dict(self) -> dict:
        c = self.config
        out = {
            "roll_deg": c.roll_deg,
            "pitch_deg": c.pitch_deg,
            "hold_time": c.hold_time,
            "accel_x": self.accel_x,
            "accel_y": self.accel_y,
            "closed_form_x": float(self.closed_form(np.array([c.hold_time]))[0][0]),
            "closed_form_y": float(self.closed_form(np.array([c.hold_time]))[1][0]),
            "runs": [],
        }
        for r in self.runs:
            m = r.manoeuvre
            out["runs"].append(
                {
                    "rotation": r.rotation,
                    "hold_x": float(r.hold.state("x")[-1]),
                    "hold_y": float(r.hold.state("y")[-1]),
                    "hold_max_error": self.hold_error(r),
                    "manoeuvre_x": float(m.state("x")[-1]),
                    "manoeuvre_y": float(m.state("y")[-1]),
                    "manoeuvre_z": float(m.state("z")[-1]),
                    "manoeuvre_attitude_deg": [float(np.degrees(m.angle(n)[-1])) for n in ("phi", "theta", "psi")],
                }
            )
        return out


def run(config: TiltConfig, progress=lambda msg: None) -> TiltResult:
    p = config.params
    phi, theta = math.radians(config.roll_deg), math.radians(config.pitch_deg)
    if not (abs(phi) < math.pi / 2 and abs(theta) < math.pi / 2):
        raise QuadgenError(
            f"--roll {config.roll_deg:g} --pitch {config.pitch_deg:g}: roll and pitch must lie strictly between -90 and 90 degrees"
        )
    g, m = p["g"], p["m"]
    hold_thrust = m * g / (math.cos(phi) * math.cos(theta))
    runs = []
    for rotation in ROTATIONS:
        progress(f"tilt: {rotation} formulation")
        # Without the file's [aero] terms: the closed form is the rigid body's in still air, and
        # the paper form has no aerodynamic terms.
        fns = build_functions(build_model(p.without_aero(rotation=rotation, **WrenchMode().options())))
        model = fns.model
        x0 = model.with_attitude(np.zeros(model.nx), phi, theta, 0.0)
        hold_u = tuple(thrust_to_input(model.params, hold_thrust))
        hold = simulate(fns, x0, [Segment(0.0, hold_u)], config.hold_time, dt=config.dt)
        # Bang-bang tilt from level, designed on I angle'' = moment.
        t_r = config.rotate_time
        tau_x = 4 * phi / t_r**2 * p["Ix"]
        tau_y = 4 * theta / t_r**2 * p["Iy"]
        segments = [
            Segment(0.0, _wrench(model, m * g, tau_x, tau_y)),
            Segment(t_r / 2, _wrench(model, m * g, -tau_x, -tau_y)),
            Segment(t_r, hold_u),
        ]
        manoeuvre = simulate(
            fns, model.with_attitude(np.zeros(model.nx), 0.0, 0.0, 0.0), segments, t_r + config.hold_time, dt=config.dt
        )
        runs.append(TiltRun(rotation, hold, manoeuvre))
    accel_x = g * math.tan(theta)
    accel_y = -g * math.tan(phi) / math.cos(theta) + 0.0  # + 0.0: no negative zero in reports
    return TiltResult(config, tuple(runs), accel_x, accel_y)


def _wrench(model, thrust: float, tau_x: float, tau_y: float) -> tuple[float, ...]:
    """Wrench inputs: total thrust [N], roll and pitch moments [N m], no yaw moment."""
    u = [0.0] * model.nu
    u[model.input_index_of(SignalKind.THRUST)] = thrust
    u[model.input_index_of(SignalKind.MOMENT, axis="x")] = tau_x
    u[model.input_index_of(SignalKind.MOMENT, axis="y")] = tau_y
    return tuple(u)


def summary_table(result: TiltResult) -> str:
    c = result.config
    d = result.as_dict()
    lines = [
        f"Tilt to roll {c.roll_deg:g} deg, pitch {c.pitch_deg:g} deg; hold {c.hold_time:g} s with "
        f"T = m g / (cos phi cos theta)",
        f"  closed form: x'' = g tan(theta) = {result.accel_x:.6g} m/s^2, y'' = -g tan(phi)/cos(theta) = "
        f"{result.accel_y:.6g} m/s^2 -> x = {d['closed_form_x']:.6f} m, y = {d['closed_form_y']:.6f} m",
    ]
    if c.params.aero:
        lines.append("  (the file's [aero] terms are left out: the closed form is the rigid body's in still air)")
    for r in d["runs"]:
        lines.append(
            f"  {r['rotation']:<6} hold: x = {r['hold_x']:.6f} m, y = {r['hold_y']:.6f} m "
            f"(max |error| {r['hold_max_error']:.2e} m); after a {c.rotate_time:g} s bang-bang tilt from level: "
            f"x = {r['manoeuvre_x']:.4f} m, y = {r['manoeuvre_y']:.4f} m, z = {r['manoeuvre_z']:.4f} m, "
            "attitude (" + ", ".join(f"{a:.3f}" for a in r["manoeuvre_attitude_deg"]) + ") deg"
        )
    by_form = {r["rotation"]: r for r in d["runs"]}
    for a, b in (("paper", "exact"), ("exact", "quaternion")):
        ra, rb = by_form[a], by_form[b]
        lines.append(
            f"  {b} - {a} after the manoeuvre: dx = {rb['manoeuvre_x'] - ra['manoeuvre_x']:+.4g} m, "
            f"dy = {rb['manoeuvre_y'] - ra['manoeuvre_y']:+.4g} m"
        )
    return "\n".join(lines)


def plot(result: TiltResult, folder) -> list[str]:
    fig, ax = figures_io.new_figure(2, 2, width=11.0, title="Tilt and hold: lateral motion (paper's future work)")
    t = result.runs[0].hold.t
    xs, ys = result.closed_form(t)
    for r in result.runs:
        ax[0][0].plot(r.hold.t, r.hold.state("x"), label=f"x, {r.rotation} form")
        ax[0][0].plot(r.hold.t, r.hold.state("y"), label=f"y, {r.rotation} form")
    ax[0][0].plot(t, xs, "k--", label="x, g tan(theta) t^2 / 2")
    ax[0][0].plot(t, ys, "k:", label="y, closed form")
    figures_io.label(ax[0][0], "time [s]", "position [m]", "hold from the tilted attitude")
    xs_p, ys_p = result.closed_form(result.runs[0].hold.t)
    err = result.runs[1].hold.state("x") - xs_p
    ax[1][0].plot(result.runs[1].hold.t, err, label="exact form x - closed form")
    figures_io.label(ax[1][0], "time [s]", "error [m]")
    for r in result.runs:
        m = r.manoeuvre
        ax[0][1].plot(m.t, m.state("x"), label=f"x, {r.rotation}")
        ax[0][1].plot(m.t, m.state("y"), label=f"y, {r.rotation}")
        for name in ("phi", "theta", "psi"):
            ax[1][1].plot(m.t, np.degrees(m.angle(name)), label=f"{name}, {r.rotation}")
    figures_io.label(ax[0][1], "time [s]", "position [m]", "bang-bang tilt from level, then hold")
    figures_io.label(ax[1][1], "time [s]", "angle [deg]")
    return [figures_io.save(fig, folder, "tilt")]
