"""Forward flight: the steady-flight trim across a range of speeds, and the power curve.

For each speed v along inertial x (0 to ``max_speed``), the trim in steady flight
(:func:`quadgen.codegen.trim.solve_trim`, docs/conventions.md "Trim in steady flight"): the
pitch angle, the rotor speeds, the motor voltages and the total electrical power.  Each trim
starts from the one before (continuation in speed).  The first speed whose trim needs more
than the motors give (a voltage above V_nom or a speed above the no-load speed) is marked;
beyond it the trims are still solved and drawn, as what the vehicle would need.

The drag coefficients are the parameter file's.  A file without aerodynamic effects (every
``[aero]`` coefficient 0, as the paper's preset) would give the hover trim at every speed, so
the study then takes the ``[aero]`` coefficients of the ``aero`` preset, with
``rotation = "exact"``, on the file's vehicle, and says so (``ForwardResult.aero_source``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from quadgen.codegen.functions import build_functions
from quadgen.codegen.trim import limit_violation, solve_trim
from quadgen.model.errors import QuadgenError
from quadgen.model.parameters import AERO_COEFFICIENTS, load_parameters
from quadgen.model.quadrotor import build_model
from quadgen.sims import figures_io
from quadgen.sims.study_configs import ForwardConfig


@dataclass(frozen=True)
class ForwardResult:
    """The trims of the sweep; arrays indexed by speed."""

    config: ForwardConfig
    aero_source: str  # where the [aero] coefficients come from
    speeds: np.ndarray  # [m/s]
    pitch_deg: np.ndarray
    rotor_speeds: np.ndarray  # (n, N) [rad/s]
    voltages: np.ndarray  # (n, N) [V], the motors' (steady) voltages
    power: np.ndarray  # [W], total electrical power
    limit_speed: float | None  # [m/s], the first speed beyond the actuators, or None
    limit_reason: str | None
    v_nom: float  # [V]
    # the front-most and the rear-most rotor (largest and smallest x_B; the first of equals), from 0
    front_rear: tuple[int, int] = (0, 2)
    # why the sweep ended before max_speed (the first speed whose trim did not converge), or None
    stopped: str | None = None

    @property
    def min_power_speed(self) -> float:
        """The speed of least electrical power [m/s] (the bottom of the power curve)."""
        return float(self.speeds[int(np.argmin(self.power))])

    def as_dict(self) -> dict:
        return {
            "aero_source": self.aero_source,
            "speeds_m_s": self.speeds.tolist(),
            "pitch_deg": self.pitch_deg.tolist(),
            "rotor_speeds_rad_s": self.rotor_speeds.tolist(),
            "voltages_V": self.voltages.tolist(),
            "power_W": self.power.tolist(),
            "min_power_speed_m_s": self.min_power_speed,
            "limit_speed_m_s": self.limit_speed,
            "limit_reason": self.limit_reason,
            "stopped": self.stopped,
        }


def aero_parameters(params):
    """(parameters with aerodynamic effects, where their coefficients come from)."""
    if params.aero:
        return params, params.source
    preset = load_parameters("aero")
    changes = {k: preset[k] for k in AERO_COEFFICIENTS}
    return params.replace(rotation="exact", **changes), "preset:aero [aero] coefficients (the file has none)"


def run(config: ForwardConfig, progress=lambda msg: None) -> ForwardResult:
    params, source = aero_parameters(config.params)
    progress(f"forward: trims from 0 to {config.max_speed:g} m/s with {source}")
    functions = build_functions(build_model(params))
    n = int(round(config.max_speed / config.step)) + 1
    speeds = np.linspace(0.0, config.step * (n - 1), n)
    pitch, rotors, volts, power = [], [], [], []
    limit_speed = limit_reason = None
    guess = None
    stopped = None
    for v in speeds:
        try:
            trim = solve_trim(functions, velocity=(float(v), 0.0, 0.0), initial_guess=guess)
        except QuadgenError as exc:  # report the sweep up to here, and why it ends
            if v == speeds[0]:
                raise
            stopped = f"no trim at {v:g} m/s: {exc}"
            speeds = speeds[: len(pitch)]
            break
        guess = (trim.x, trim.u)
        pitch.append(math.degrees(trim.euler_angles[1]))
        rotors.append([r.speed for r in trim.rotors])
        volts.append([r.voltage for r in trim.rotors])
        power.append(trim.electrical_power)
        reason = limit_violation(params, trim)
        if reason is not None and limit_speed is None:
            limit_speed, limit_reason = float(v), reason
    return ForwardResult(
        config,
        source,
        speeds,
        np.array(pitch),
        np.array(rotors),
        np.array(volts),
        np.array(power),
        limit_speed,
        limit_reason,
        params["V_nom"],
        _front_and_rear(params),
        stopped,
    )


def _front_and_rear(params) -> tuple[int, int]:
    x = [r.position[0] for r in params.geometry]
    return x.index(max(x)), x.index(min(x))


def summary_table(result: ForwardResult) -> str:
    front, rear = result.front_rear
    lines = [
        f"Forward flight along x, trims 0 to {result.speeds[-1]:g} m/s ({result.aero_source})",
        f"  {'v m/s':>6}{'pitch deg':>11}{f'Omega_{front + 1}':>9}{f'Omega_{rear + 1}':>9}{'max V':>8}{'P W':>9}"
        "   (the front-most and the rear-most rotor)",
    ]
    for k in range(len(result.speeds)):
        lines.append(
            f"  {result.speeds[k]:>6.3g}{result.pitch_deg[k]:>11.4g}{result.rotor_speeds[k, front]:>9.5g}"
            f"{result.rotor_speeds[k, rear]:>9.5g}{result.voltages[k].max():>8.4g}{result.power[k]:>9.5g}"
        )
    lines.append(
        f"  least power {result.power.min():.5g} W at {result.min_power_speed:g} m/s (hover {result.power[0]:.5g} W)"
    )
    lines.append(
        "  within the actuators over the whole range"
        if result.limit_speed is None
        else f"  beyond the actuators from {result.limit_speed:g} m/s: {result.limit_reason}"
    )
    if result.stopped is not None:
        lines.append(f"  the sweep ends early, before {result.config.max_speed:g} m/s: {result.stopped}")
    return "\n".join(lines)


def plot(result: ForwardResult, folder) -> list[str]:
    fig, ax = figures_io.new_figure(4, 1, width=7.5, title="Forward flight: trim against speed")
    v = result.speeds
    ax[0][0].plot(v, result.pitch_deg, label="pitch")
    figures_io.label(ax[0][0], "speed [m/s]", "pitch [deg]", result.aero_source)
    for i in range(result.rotor_speeds.shape[1]):
        ax[1][0].plot(v, result.rotor_speeds[:, i], label=f"rotor {i + 1}")
    figures_io.label(ax[1][0], "speed [m/s]", "rotor speed [rad/s]")
    ax[2][0].plot(v, result.power, label="electrical power (all motors)")
    figures_io.label(ax[2][0], "speed [m/s]", "power [W]")
    ax[3][0].plot(v, result.voltages.max(axis=1), label="largest motor voltage")
    ax[3][0].axhline(result.v_nom, color="k", linestyle=":", label=f"V_nom = {result.v_nom:g} V")
    if result.limit_speed is not None:
        for row in ax:
            row[0].axvline(result.limit_speed, color="r", linestyle="--")
        ax[3][0].plot([], [], "r--", label=f"beyond the actuators from {result.limit_speed:g} m/s")
    figures_io.label(ax[3][0], "speed [m/s]", "voltage [V]")
    return [figures_io.save(fig, folder, "forward")]
