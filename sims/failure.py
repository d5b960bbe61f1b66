"""Rotor failure in hover: the LQR redesigned on the remaining rotors after a detection delay.

The vehicle hovers under the discrete LQR of :mod:`quadgen.sims.lqr_hover` (the same weights
and control period, inputs clipped to the actuator limits, the nonlinear model integrated by the
generated C: :func:`quadgen.sims.closed_loop.run_closed_loop`).  At ``fail_time`` rotor K stops
giving force and moment: its input is held at 0 from then on (with voltage inputs its motor
then spins down through its own dynamics).  For ``detection_delay`` the healthy LQR flies on,
unaware; then the controller switches to the LQR designed about the hover trim without rotor K
(docs/conventions.md "Trim with N rotors"), whose linearisation has B's column of rotor K zero.

A hexacopter or an octocopter has such a trim: it recovers, at a new set of rotor speeds (for
the PPNNPN hexa preset the five others all turn; with alternating spins the rotor opposite the
failed one stops too).  The LQR is redesigned only where some feedback can stabilise the
linearisation about that trim (:func:`quadgen.codegen.linearize.not_stabilizable_reason`): a
trim that stops another rotor (the tilted hexa without rotor 1 stops rotor 4) gives that
rotor's column of B a zero, 2 b Omega = 0, and leaves attitude modes at 0 that no rotor
reaches; the study then says so and the healthy LQR flies on.  A quadrotor has no trim: three
rotors cannot balance thrust and the three moments with a constant yaw (Mueller and D'Andrea, ICRA 2014, fly it spinning about a tilted axis instead),
so no controller is redesigned, the healthy LQR flies on with three rotors and the vehicle is
lost.  A run ends at a non-finite state, or once it is ``lost_altitude`` below the start.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from quadgen.codegen.compiled import compile_functions
from quadgen.codegen.functions import build_functions, euler_function
from quadgen.codegen.linearize import linearize, state_error_function
from quadgen.codegen.trim import InfeasibleHover, TrimResult, solve_hover
from quadgen.model.errors import QuadgenError
from quadgen.model.quadrotor import build_model
from quadgen.model.signals import SignalKind
from quadgen.sims import figures_io
from quadgen.sims.closed_loop import END_OF_RUN, ClippedLqr, run_closed_loop
from quadgen.sims.lqr_hover import (
    _flight_params,
    actuator_limits,
    design,
    integration_step,
    no_lqr_reason,
    require_lqr,
    weights,
)
from quadgen.sims.progress import bar as progress_bar
from quadgen.sims.study_configs import FailureConfig

# A recovered run ends within these of the hover it was redesigned for.
RECOVERED_POSITION = 0.05  # [m]
RECOVERED_ANGLE_DEG = 1.0  # [deg], roll and pitch


@dataclass(frozen=True)
class FailureResult:
    config: FailureConfig
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    input_unit: str
    t: np.ndarray
    x: np.ndarray
    u: np.ndarray  # (len(t) - 1 or len(t), nu) the input of each control period flown
    euler: np.ndarray  # (len(t), 3) ZYX angles [rad]
    position_error: np.ndarray  # (len(t), 3) [m] from the hover position
    healthy_trim: TrimResult
    failed_trim: TrimResult | None  # the hover without the rotor, None where none exists
    no_trim_reason: str | None  # why not, in one line
    detected_at: float  # [s]
    # why the LQR was not redesigned about failed_trim (no feedback stabilises its linearisation), or None
    unstabilizable_reason: str | None
    ended: str  # "end of the run", "non-finite state" or "lost altitude"
    step: float  # [s] RK4 step

    @property
    def recovered(self) -> bool:
        """The run reached its end within RECOVERED_POSITION and RECOVERED_ANGLE_DEG of a hover."""
        if self.failed_trim is None or self.unstabilizable_reason is not None or self.ended != END_OF_RUN:
            return False
        tilt = np.degrees(np.abs(self.euler[-1, :2] - np.array(self.failed_trim.euler_angles[:2])))
        return bool(np.max(np.abs(self.position_error[-1])) < RECOVERED_POSITION and np.max(tilt) < RECOVERED_ANGLE_DEG)

    @property
    def altitude_loss(self) -> float:
        """The largest drop below the hover altitude [m]."""
        return float(max(0.0, -np.min(self.position_error[:, 2])))

    def as_dict(self) -> dict:
        return {
            "failed_rotor": self.config.rotor,
            "fail_time_s": self.config.fail_time,
            "detected_at_s": self.detected_at,
            "recovered": self.recovered,
            "ended": self.ended,
            "end_time_s": float(self.t[-1]),
            "altitude_loss_m": self.altitude_loss,
            "final_position_error_m": self.position_error[-1].tolist(),
            # wrapped to [-180, 180): the Euler states of a tumbling vehicle wind up
            "final_euler_deg": ((np.degrees(self.euler[-1]) + 180.0) % 360.0 - 180.0).tolist(),
            "healthy_trim_u": self.healthy_trim.u.tolist(),
            "failed_trim_u": None if self.failed_trim is None else self.failed_trim.u.tolist(),
            "no_trim_reason": self.no_trim_reason,
            "redesigned": self.failed_trim is not None and self.unstabilizable_reason is None,
            "unstabilizable_reason": self.unstabilizable_reason,
            "input_names": list(self.input_names),
        }


def run(config: FailureConfig, progress=lambda msg: None) -> FailureResult:
    params = _flight_params(config.params)
    fns = build_functions(build_model(params))
    model = fns.model
    rotor = config.rotor
    if not 1 <= rotor <= params.n_rotors:
        raise QuadgenError(f"--fail-rotor {rotor}: the airframe has rotors 1 to {params.n_rotors}")
    if config.detection_delay < 0:
        raise QuadgenError(f"--detection-delay {config.detection_delay:g} s: must be >= 0")
    if config.fail_time >= config.duration:
        raise QuadgenError(
            f"--fail-time {config.fail_time:g} s: at or after the end of the run (--duration {config.duration:g} s)"
        )
    healthy = solve_hover(fns)
    period = config.control_period
    lin = linearize(fns, healthy, dt=period)
    try:
        failed = solve_hover(fns, failed_rotors=(rotor,))
        reason = None
    except InfeasibleHover as exc:
        failed, reason = None, str(exc).removeprefix(f"{params.source}: ")
    step, n_sub = integration_step(config, lin.max_stable_dt)
    Q, R = weights(model, config)
    u_min, u_max = actuator_limits(params, model)
    error, euler = state_error_function(model), euler_function(model)
    require_lqr(lin, healthy, params.source)  # the healthy hover's LQR, before the failure
    laws = [ClippedLqr(design(lin.Ad, lin.Bd, Q, R), healthy.x, healthy.u, u_min, u_max, error)]
    uncontrollable = None
    if failed is not None:
        lin_f = linearize(fns, failed, dt=period)
        uncontrollable = no_lqr_reason(lin_f, failed, (rotor,))
        if uncontrollable is None:
            laws.append(ClippedLqr(design(lin_f.Ad, lin_f.Bd, Q, R), failed.x, failed.u, u_min, u_max, error))
    progress("failure: generating and compiling the C model")
    cmodel = compile_functions(fns, healthy, lin)
    dead = [k for k, s in enumerate(model.inputs) if s.rotor == rotor]
    positions = list(model.state_indices(SignalKind.POSITION))

    n = int(round(config.duration / period))
    k_fail = int(round(config.fail_time / period))
    k_detect = k_fail + int(math.ceil(config.detection_delay / period - 1e-12))
    progress(f"failure: rotor {rotor} fails at {config.fail_time:g} s")
    floor = healthy.x[positions[2]] - config.lost_altitude
    with progress_bar(progress, n, "failure", "periods") as advance:
        flown = run_closed_loop(
            cmodel,
            lambda k: laws[-1] if k >= k_detect else laws[0],
            healthy.x,
            n,
            n_sub,
            step,
            dead=lambda k: dead if k >= k_fail else (),
            stop=lambda k, x: "lost altitude" if x[positions[2]] < floor else None,
            on_period=lambda k: advance(),
        )
    xs, us, ended = flown.states, flown.inputs, flown.ended
    t = np.arange(len(xs)) * period
    return FailureResult(
        config,
        model.state_names,
        model.input_names,
        model.inputs[0].unit,
        t,
        xs,
        us,
        np.array(euler.map(len(xs))(xs.T)).T,
        xs[:, positions] - healthy.x[positions],
        healthy,
        failed,
        reason,
        k_detect * period,
        uncontrollable,
        ended,
        step,
    )


def summary_table(result: FailureResult) -> str:
    c, d = result.config, result.as_dict()
    unit = result.input_unit
    lines = [
        f"Rotor {c.rotor} fails at t = {c.fail_time:g} s in hover ({c.params.source}, "
        f"{c.params.n_rotors} rotors); detection after {c.detection_delay:g} s (RK4 step {result.step:.4g} s)",
        "  healthy hover: " + ", ".join(f"{n} = {v:.5g}" for n, v in zip(result.input_names, result.healthy_trim.u)),
    ]
    if result.failed_trim is not None and result.unstabilizable_reason is not None:
        lines.append(
            f"  hover without rotor {c.rotor}: "
            + ", ".join(f"{n} = {v:.5g}" for n, v in zip(result.input_names, result.failed_trim.u))
            + f" {unit}; {result.unstabilizable_reason}. No LQR about it: the healthy LQR flies on"
        )
    elif result.failed_trim is not None:
        lines.append(
            f"  hover without rotor {c.rotor}: "
            + ", ".join(f"{n} = {v:.5g}" for n, v in zip(result.input_names, result.failed_trim.u))
            + f" {unit}; the LQR is redesigned about it at t = {result.detected_at:g} s"
        )
    else:
        lines.append(f"  no hover without rotor {c.rotor}: {result.no_trim_reason}; the healthy LQR flies on")
    if result.recovered:
        lines.append(
            f"  RECOVERED: after {c.duration:g} s, max |position error| "
            f"{np.max(np.abs(result.position_error[-1])):.3g} m; largest altitude loss {d['altitude_loss_m']:.3g} m"
        )
    else:
        lines.append(
            f"  LOST: the run ended at t = {result.t[-1]:.3g} s ({result.ended}); "
            f"largest altitude loss {d['altitude_loss_m']:.3g} m, final roll, pitch "
            f"{d['final_euler_deg'][0]:.3g}, {d['final_euler_deg'][1]:.3g} deg"
        )
    return "\n".join(lines)


def plot(result: FailureResult, folder) -> list[str]:
    c = result.config
    verdict = "recovered" if result.recovered else "lost"
    fig, ax = figures_io.new_figure(3, 1, width=8.0, title=f"Rotor {c.rotor} fails at {c.fail_time:g} s: {verdict}")
    for k, name in enumerate("xyz"):
        ax[0][0].plot(result.t, result.position_error[:, k], label=f"{name} - {name}*")
    figures_io.label(ax[0][0], "time [s]", "position error [m]")
    for k, name in enumerate(("phi", "theta", "psi")):
        ax[1][0].plot(result.t, np.degrees(result.euler[:, k]), label=name)
    figures_io.label(ax[1][0], "time [s]", "angle [deg]")
    t_u = result.t[: len(result.u)]
    for j, name in enumerate(result.input_names):
        ax[2][0].plot(t_u, result.u[:, j], label=name)
    figures_io.label(ax[2][0], "time [s]", f"input [{result.input_unit}]")
    for row in ax:
        row[0].axvline(c.fail_time, color="r", ls=":", lw=0.8)
        row[0].axvline(result.detected_at, color="k", ls=":", lw=0.8)
    return [figures_io.save(fig, folder, "rotor_failure")]
