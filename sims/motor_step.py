"""Motor step response: a voltage step on one motor from hover, speed and current against time,
checked against the linearisation.

The motor's states depend only on its own voltage, speed and current, so the body's motion
does not feed back.  Linearised at hover, the motor is first order without inductance,
1/tau = 2 d Omega_h / J + Kt Ke / (R J), and second order with it (the electrical and the
mechanical mode).  The time constants are read off the eigenvalues of A; the nonlinear
response is compared with the linear model's exact step response, which it must follow up to
the neglected quadratic drag term.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from quadgen.codegen.functions import build_functions
from quadgen.codegen.linearize import linearize, zoh_discretize
from quadgen.codegen.trim import solve_hover
from quadgen.model.errors import QuadgenError
from quadgen.model.input_modes import VoltageMode
from quadgen.model.quadrotor import build_model
from quadgen.model.signals import SignalKind
from quadgen.sims import figures_io
from quadgen.sims.simulate import Segment, SimulationResult, simulate
from quadgen.sims.study_configs import MotorStepConfig


@dataclass(frozen=True)
class MotorStepResult:
    config: MotorStepConfig
    run: SimulationResult
    hover_voltage: float
    time_constants: tuple[float, ...]  # [s] of this motor's modes, from the eigenvalues of A
    closed_form_tau: float | None  # [s] first-order formula (no inductance)
    linear_speed: np.ndarray  # [rad/s] Omega_i of the linear model's step response
    linear_current: np.ndarray  # [A]
    speed: np.ndarray
    current: np.ndarray

    @property
    def final_speed_change(self) -> float:
        return float(self.linear_speed[-1] - self.linear_speed[0])

    def as_dict(self) -> dict:
        return {
            "motor": self.config.motor,
            "step_volts": self.config.step_volts,
            "hover_voltage": self.hover_voltage,
            "time_constants": list(self.time_constants),
            "closed_form_tau": self.closed_form_tau,
            "speed_change": float(self.speed[-1] - self.speed[0]),
            "linear_speed_change": self.final_speed_change,
            "max_speed_deviation_from_linear": float(np.max(np.abs(self.speed - self.linear_speed))),
            "max_current_deviation_from_linear": float(np.max(np.abs(self.current - self.linear_current))),
        }


def run(config: MotorStepConfig, progress=lambda msg: None) -> MotorStepResult:
    p = config.params.replace(**VoltageMode(config.params.options.inductance).options())
    fns = build_functions(build_model(p))
    model = fns.model
    trim = solve_hover(fns)
    lin = linearize(fns, trim)
    k = config.motor
    rotors = sorted({s.rotor for s in model.inputs})
    if k not in rotors:
        raise QuadgenError(f"--motor {k}: must be " + ", ".join(map(str, rotors[:-1])) + f" or {rotors[-1]}")
    iv = model.input_index_of(SignalKind.VOLTAGE, rotor=k)
    iw = model.state_index_of(SignalKind.ROTOR_SPEED, rotor=k)
    ii = model.state_indices(SignalKind.CURRENT, rotor=k)  # (index,) with the inductance, else ()
    hover_volts = float(trim.u[iv])
    if config.step_volts < -hover_volts:
        raise QuadgenError(
            f"--step {config.step_volts:g} V: would take motor {k} from {hover_volts:.4g} V at hover to "
            f"{hover_volts + config.step_volts:.4g} V and drive its rotor below zero speed; the rotor of this model "
            f"does not reverse (thrust b Omega^2), so the largest step down is {-hover_volts:.4g} V"
        )
    # The motor's rows of A (in the error state, whose motor entries keep their state names).
    rows = [lin.state_names.index(model.state_names[i]) for i in (iw, *ii)]
    block = lin.A[np.ix_(rows, rows)]
    taus = tuple(sorted(float(-1.0 / e.real) for e in np.linalg.eigvals(block)))
    omega_h = next(r.speed for r in trim.rotors if r.index == k)
    closed = None
    if not ii:
        own = p.rotor(k)  # motor k's propeller: its own d and J where its [[rotor]] table gives them
        closed = 1.0 / (2 * own.d * omega_h / own.J_rot + p["Kt"] * p["Ke"] / (p["R"] * own.J_rot))
    duration = config.duration or 8 * max(taus)
    u = trim.u.copy()
    u[iv] += config.step_volts
    progress(f"motor step: motor {k}, {config.step_volts:+g} V for {duration * 1e3:.3g} ms")
    sim = simulate(
        fns, trim.x, [Segment(0.0, tuple(u))], duration, dt=duration / config.samples, rtol=1e-11, atol=1e-11
    )
    # Linear step response on the same grid (exact ZOH: the input is constant).
    du = u - trim.u
    Ad, Bd = zoh_discretize(lin.A, lin.B, float(sim.t[1] - sim.t[0]))
    de = np.zeros((len(sim.t), len(lin.state_names)))
    for j in range(1, len(sim.t)):
        de[j] = Ad @ de[j - 1] + Bd @ du
    speed = sim.x[:, iw]
    d_speed = de[:, rows[0]]
    if ii:
        current = sim.x[:, ii[0]]
        lin_current = trim.x[ii[0]] + de[:, rows[1]]
    else:
        current = (sim.u[:, iv] - p["Ke"] * speed) / p["R"]
        i_h = (trim.u[iv] - p["Ke"] * omega_h) / p["R"]
        lin_current = i_h + (du[iv] - p["Ke"] * d_speed) / p["R"]
        lin_current[0] = i_h  # before the step
        current = current.copy()
        current[0] = i_h
    lin_speed = omega_h + d_speed
    return MotorStepResult(config, sim, float(trim.u[iv]), taus, closed, lin_speed, lin_current, speed, current)


def summary_table(result: MotorStepResult) -> str:
    d = result.as_dict()
    c = result.config
    lines = [
        f"Motor {c.motor}: voltage step {result.hover_voltage:.4f} V -> {result.hover_voltage + c.step_volts:.4f} V from hover",
        "  time constants from the eigenvalues of A: " + ", ".join(f"{t * 1e3:.4f} ms" for t in d["time_constants"]),
    ]
    if result.closed_form_tau is not None:
        lines.append(f"  closed form 1/(2 d Omega_h / J + Kt Ke / (R J)) = {result.closed_form_tau * 1e3:.4f} ms")
    lines.append(
        f"  speed change {d['speed_change']:.4f} rad/s (linear model {d['linear_speed_change']:.4f}); "
        f"largest departure from the linear response: speed {d['max_speed_deviation_from_linear']:.3g} rad/s, "
        f"current {d['max_current_deviation_from_linear']:.3g} A"
    )
    return "\n".join(lines)


def plot(result: MotorStepResult, folder) -> list[str]:
    fig, ax = figures_io.new_figure(
        2, title=f"Motor {result.config.motor} voltage step ({result.config.step_volts:+g} V at hover)"
    )
    t_ms = result.run.t * 1e3
    ax[0][0].plot(t_ms, result.speed, label="nonlinear model")
    ax[0][0].plot(t_ms, result.linear_speed, "--", label="linearisation")
    tau = max(result.time_constants)
    target = result.linear_speed[0] + (1 - np.exp(-1)) * result.final_speed_change
    ax[0][0].axvline(tau * 1e3, color="gray", lw=0.8, label=f"slowest tau = {tau * 1e3:.3f} ms")
    ax[0][0].axhline(target, color="gray", lw=0.8, ls=":", label="63.2 % of the change")
    figures_io.label(ax[0][0], "time [ms]", "rotor speed [rad/s]")
    ax[1][0].plot(t_ms, result.current, label="nonlinear model")
    ax[1][0].plot(t_ms, result.linear_current, "--", label="linearisation")
    figures_io.label(ax[1][0], "time [ms]", "winding current [A]")
    return [figures_io.save(fig, folder, "motor_step")]
