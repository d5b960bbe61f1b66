"""Synthetic flight logs of a known vehicle, to test identification against the truth
(docs/how-to/identify.md "A first run, on a synthetic log").

The vehicle is quadgen's own model of the parameter file (quaternion form, ``speed_command``
inputs: the rotor speeds follow the commands through the lag tau), stepped with its CasADi RK4
``step`` at the log's rate with the commands held over each step.  A rate controller with a
weak attitude hold keeps it near hover while a multisine on each body rate and on the thrust
excites every axis.  The IMU reads the model's own specific force R^T (v_dot + g e_z) and body
rates, plus a constant bias and white noise of the given standard deviations; ``gaps`` drops that
many 5 ms stretches of samples.  The log's commands are normalised: u with Omega_c =
``full_speed`` sqrt(f u^2 + (1 - f) u), f the file's ``[motor] thrust_model_factor`` (Omega_c /
``full_speed`` at the default f = 1).

With a speed excitation (``Excitation.speed_amplitude``) the vehicle also flies: a velocity loop
tracks a slow multisine of inertial velocity by tilting the thrust (the rate multisine rides on
top), giving airspeeds of a few m/s, what the ``[aero]`` coefficients need.  ``motion_capture``
adds the attitude, position and velocity channels a motion-capture system logs, with white noise
(:class:`MotionCapture`).  Without either, every number is what it was without these options.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from quadgen.model.motor import command_for_thrust, normalized_thrust
from quadgen.model.parameters import Parameters
from quadgen.model.signals import SignalKind
from quadgen.sims.identification.logs import Channel, FlightLog, assemble

SETTLE = 1.0  # [s] flown before the log starts, so that the rotors' lag has forgotten the start


@dataclass(frozen=True)
class SensorModel:
    """IMU errors: white-noise standard deviations and constant biases, body axes."""

    gyro_noise: float = 0.005  # [rad/s] per sample (a MEMS gyro's 0.014 deg/s/sqrt(Hz) at 1 kHz, about)
    accel_noise: float = 0.3  # [m/s^2] per sample (with propeller vibration)
    gyro_bias: tuple[float, float, float] = (0.01, -0.02, 0.005)  # [rad/s]
    accel_bias: tuple[float, float, float] = (0.05, -0.04, 0.0)  # [m/s^2]


@dataclass(frozen=True)
class Excitation:
    """Multisine amplitudes: body-rate set-points [rad/s] per axis and thrust [fraction of m g]."""

    rate_amplitude: tuple[float, float, float] = (2.0, 2.0, 1.5)
    thrust_amplitude: float = 0.25
    frequencies: tuple[float, ...] = (0.3, 0.7, 1.3, 2.1, 3.4, 5.5)  # [Hz]
    # a velocity set-point multisine [m/s] on inertial x, y, z (peak of the sum; 0: hover)
    speed_amplitude: tuple[float, float, float] = (0.0, 0.0, 0.0)
    speed_frequencies: tuple[float, ...] = (0.07, 0.13, 0.23, 0.37)  # [Hz]


@dataclass(frozen=True)
class MotionCapture:
    """A motion-capture system's errors, white noise per sample: position [m], velocity [m/s]
    (a mocap velocity is the filtered derivative of the position) and attitude [rad, a small
    rotation about each body axis]."""

    position_noise: float = 0.001
    velocity_noise: float = 0.02
    attitude_noise: float = 0.002


def synthesize(
    params: Parameters,
    duration: float = 30.0,
    rate: float = 1000.0,
    seed: int = 0,
    *,
    full_speed: float | None = None,
    sensors: SensorModel = SensorModel(),
    excitation: Excitation = Excitation(),
    gaps: int = 2,
    trajectory: tuple | None = None,
    motion_capture: MotionCapture | None = None,
) -> FlightLog:
    """A log of ``duration`` [s] at ``rate`` [Hz] of the vehicle ``params`` (see the module
    docstring).  ``full_speed`` [rad/s] is the speed of a command of 1 (default: 1.25 times the
    hover speed).  ``trajectory`` is the noise-free flight of :func:`fly`, to draw many noise
    realisations of one flight; ``seed`` draws the noise, the gaps and the multisine's phases.
    ``motion_capture`` adds the attitude, position and velocity channels (the trajectory then
    needs them: ``fly(..., motion=True)``), their noise drawn after everything else."""
    rng = np.random.default_rng(seed)
    motion = motion_capture is not None
    if trajectory is not None:
        flight = trajectory
        if motion and len(flight) != 7:
            raise ValueError("synthesize: motion_capture needs a trajectory of fly(..., motion=True)")
    else:
        flight = fly(params, duration, rate, seed, full_speed, excitation, motion=motion)
    t, commands, rates, specific_force = flight[:4]
    n = len(t)
    gyro = rates + np.array(sensors.gyro_bias) + sensors.gyro_noise * rng.standard_normal((n, 3))
    accel = specific_force + np.array(sensors.accel_bias) + sensors.accel_noise * rng.standard_normal((n, 3))
    keep = np.ones(n, dtype=bool)
    # 5 ms, and at least 3 samples: dropping k samples leaves an interval of k + 1 median intervals,
    # a gap only beyond logs.GAP_FACTOR (3) of them (2 samples at 400-500 Hz were not)
    width = max(int(round(0.005 * rate)), 3)
    for start in rng.integers(int(0.1 * n), int(0.9 * n), size=gaps):
        keep[start : start + width] = False
    channels = {
        "commands": Channel(t[keep], commands[keep], hold=True),
        "gyro": Channel(t[keep], gyro[keep]),
        "accel": Channel(t[keep], accel[keep]),
    }
    if motion:
        attitude, position, velocity = flight[4:]
        mc = motion_capture
        half = 0.5 * mc.attitude_noise * rng.standard_normal((n, 3))
        noisy = _quaternion_product(attitude, np.column_stack([np.ones(n), half]))
        noisy /= np.linalg.norm(noisy, axis=1, keepdims=True)
        position = position + mc.position_noise * rng.standard_normal((n, 3))
        velocity = velocity + mc.velocity_noise * rng.standard_normal((n, 3))
        channels.update(
            attitude=Channel(t[keep], noisy[keep]),
            position=Channel(t[keep], position[keep]),
            velocity=Channel(t[keep], velocity[keep]),
        )
    return assemble(
        channels, name=f"synthetic-{seed}", sha256="", fmt="synthetic", command_kind="normalized", source="synthetic"
    )


def commanded_speed(command: np.ndarray, full: float, factor: float) -> np.ndarray:
    """The steady rotor speed [rad/s] of normalised commands: Omega_full sqrt(f u^2 + (1 - f) u)
    (docs/conventions.md "Motor commands"), Omega_full u where f = 1."""
    if factor == 1.0:
        return command * full
    return full * np.sqrt(normalized_thrust(command, factor))


def command_of(ratio: np.ndarray, factor: float) -> np.ndarray:
    """The normalised commands whose steady speeds are ``ratio`` Omega_full, ratio in [0, 1]: those
    of the thrust fraction ratio^2 (:func:`quadgen.model.motor.command_for_thrust`); the ratio
    itself where f = 1 (the same number, without the square and its root)."""
    return ratio if factor == 1.0 else command_for_thrust(ratio**2, factor)


def default_full_speed(params: Parameters) -> float:
    """The speed of a full command [rad/s]: the file's ``[motor] full_speed`` (by default Omega_max
    at V_nom), which quadgen identify takes by default too."""
    return params["full_speed"]


def _quaternion_product(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """p q for (n, 4) arrays of quaternions w, x, y, z."""
    pw, pv = p[:, :1], p[:, 1:]
    qw, qv = q[:, :1], q[:, 1:]
    w = pw * qw - np.sum(pv * qv, axis=1, keepdims=True)
    return np.column_stack([w, pw * qv + qw * pv + np.cross(pv, qv)])


def _rotation(q: np.ndarray) -> np.ndarray:
    """R (3, 3), body to inertial, of the unit quaternion q = (w, x, y, z)."""
    w, x, y, z = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def fly(
    params: Parameters,
    duration: float,
    rate: float,
    seed: int = 0,
    full_speed=None,
    excitation=Excitation(),
    motion: bool = False,
):
    """The noise-free flight: (t (n,), normalised commands (n, N), body rates (n, 3), specific
    force (n, 3)), each sample's command held until the next; with ``motion`` also the attitude
    (n, 4) (w, x, y, z, body to inertial), the position and the velocity (n, 3), inertial.

    With ``excitation.speed_amplitude`` non-zero a velocity loop (1 /s) tracks a multisine of
    inertial velocity (ramped in over the settling second) by tilting the thrust towards the
    acceleration it asks for (tilt loop 4 /s; at most half g sideways) and scaling it by 1 / cos
    of the tilt; the yaw hold and the rate and thrust multisines are as without it."""
    from quadgen.codegen.functions import attitude_function, build_functions
    from quadgen.model import build_model

    rng = np.random.default_rng(seed)
    vehicle = params.replace(inputs="speed_command", rotation="quaternion")
    model = build_model(vehicle)
    fns = build_functions(model)
    attitude = attitude_function(model)
    full = full_speed if full_speed is not None else default_full_speed(params)
    factor = params["thrust_model_factor"]
    dt = 1.0 / rate
    n = int(round((duration + SETTLE) * rate))
    t = np.arange(n) * dt
    coeffs = params.rotor_coefficients
    b = np.array([c.b for c in coeffs])
    effect = params.effectiveness()[2:6]  # rows F_z, M_x, M_y, M_z per newton of rotor thrust
    allocation = np.linalg.pinv(effect)
    inertia = params.inertia_tensor()
    weight = params["m"] * params["g"]
    phases = rng.uniform(0, 2 * math.pi, size=(4, len(excitation.frequencies)))
    freqs = 2 * math.pi * np.array(excitation.frequencies)
    norm = 1.0 / len(freqs)
    moving = any(a != 0 for a in excitation.speed_amplitude)
    if moving:  # drawn after the phases above, which stay those of the hover
        speed_phases = rng.uniform(0, 2 * math.pi, size=(3, len(excitation.speed_frequencies)))
        speed_freqs = 2 * math.pi * np.array(excitation.speed_frequencies)
        speed_amplitude = np.array(excitation.speed_amplitude) / len(speed_freqs)
        v_idx = list(model.state_indices(SignalKind.VELOCITY))
        g = params["g"]
        k_vel, k_tilt = 1.0, 4.0  # [1/s] velocity loop, tilt loop (inside the 8 rad/s rate loop)

    def multisine(axis, time):
        return norm * float(np.sum(np.sin(freqs * time + phases[axis])))

    q_idx = list(model.state_indices(SignalKind.ATTITUDE_QUATERNION))
    w_idx = list(model.state_indices(SignalKind.BODY_RATE))
    s_idx = list(model.state_indices(SignalKind.ROTOR_SPEED))
    hover_speed = np.sqrt(weight / (params.n_rotors * b))
    x = np.zeros(model.nx)
    x[q_idx[0]] = 1.0
    x[s_idx] = hover_speed
    step = fns.step
    xs = np.zeros((n, model.nx))
    us = np.zeros((n, params.n_rotors))
    k_rate = 8.0 * np.diag(inertia)  # [N m s]: a rate loop of 8 rad/s
    k_att = 2.0  # [1/s]: the attitude hold, slower than the excitation
    for i in range(n):
        q = x[q_idx]
        w = x[w_idx]
        # attitude error of the small angles (vector part of q, times 2), back towards level
        w_ref = np.array([excitation.rate_amplitude[a] * multisine(a, t[i]) for a in range(3)]) - k_att * 2 * q[
            1:
        ] * np.sign(q[0])
        thrust = weight * (1.0 + excitation.thrust_amplitude * multisine(3, t[i]))
        if moving:
            ramp = min(t[i] / SETTLE, 1.0)
            v_ref = ramp * speed_amplitude * np.sum(np.sin(speed_freqs * t[i] + speed_phases), axis=1)
            a_ref = k_vel * (v_ref - x[v_idx])
            a_ref[:2] = np.clip(a_ref[:2], -g / 2, g / 2)
            a_ref[2] = np.clip(a_ref[2], -g / 2, g / 2)
            rot = _rotation(q)
            z_ref = rot.T @ (
                np.array([a_ref[0], a_ref[1], g + a_ref[2]]) / np.hypot(np.hypot(*a_ref[:2]), g + a_ref[2])
            )
            # the tilt from z_B to z_ref (e_z x z_ref, body axes) in place of the hold towards level
            w_ref[:2] += k_att * 2 * q[1:3] * np.sign(q[0]) + k_tilt * np.array([-z_ref[1], z_ref[0]])
            thrust *= (1.0 + a_ref[2] / g) / max(rot[2, 2], 0.5)
        moments = k_rate * (w_ref - w) + np.cross(w, inertia @ w)
        rotor_thrust = np.maximum(allocation @ np.concatenate([[thrust], moments]), 0.0)
        command = command_of(np.clip(np.sqrt(rotor_thrust / b) / full, 0.0, 1.0), factor)
        xs[i] = x
        us[i] = command
        x = np.asarray(step(x, commanded_speed(command, full, factor), dt)).ravel()
    xdot = np.asarray(fns.dynamics.map(n)(xs.T, commanded_speed(us, full, factor).T).full()).T
    vel = list(model.state_indices(SignalKind.VELOCITY))
    rot = attitude.map(n)(xs.T)[0].full()  # (3, 3n)
    rot = rot.reshape(3, n, 3).transpose(1, 0, 2)  # (n, 3, 3), R body -> inertial per sample
    specific = np.einsum("nji,nj->ni", rot, xdot[:, vel] + np.array([0.0, 0.0, params["g"]]))
    keep = t >= SETTLE  # the start from an assumed hover is not part of the log
    out = (t[keep], us[keep], xs[keep][:, w_idx], specific[keep])
    if motion:
        pos = list(model.state_indices(SignalKind.POSITION))
        out += (xs[keep][:, q_idx], xs[keep][:, pos], xs[keep][:, vel])
    return out


def csv_text(log: FlightLog) -> str:
    """The log as a csv of docs/how-to/identify.md's columns (t, u1..uN, gx..gz, ax..az, and
    qw..qz, x, y, z, vx..vz where the log has them)."""
    import io

    from quadgen.sims.identification.logs import CSV_ATTITUDE, CSV_POSITION, CSV_VELOCITY

    header = ["t", *[f"u{i + 1}" for i in range(log.n_rotors)], "gx", "gy", "gz", "ax", "ay", "az"]
    columns = [log.t, log.commands, log.gyro, log.accel]
    for values, names in ((log.attitude, CSV_ATTITUDE), (log.position, CSV_POSITION), (log.velocity, CSV_VELOCITY)):
        if values is not None:
            header += list(names)
            columns.append(values)
    table = np.column_stack(columns)
    buffer = io.StringIO()
    np.savetxt(buffer, table, delimiter=",", header=",".join(header), comments="", fmt="%.10g")
    return buffer.getvalue()
