"""PX4 ULog flight logs through pyulog (docs/how-to/identify.md "PX4 ULog").

Topics, in order of preference:

- rotor commands: ``actuator_motors`` ``control[i]`` (normalised, 0..1; NaN, a stopped motor, is
  read as 0), rotor i + 1 of the parameter file in PX4's motor order (``CA_ROTOR{i}``).  That
  topic is PX4's relative thrust: its mixer turns it into the ESC's command x by solving
  ``THR_MDL_FAC`` x^2 + (1 - ``THR_MDL_FAC``) x = control, and the log's commands are that x
  (:func:`quadgen.model.motor.command_for_thrust`, with the log's own ``THR_MDL_FAC``; x = control
  at PX4's default 0), the u of quadgen's motor commands (docs/conventions.md "Motor commands");
- body rates and specific force: ``sensor_combined`` (``gyro_rad``, ``accelerometer_m_s2``,
  the accelerometer at ``timestamp + accelerometer_timestamp_relative``) or
  ``vehicle_angular_velocity`` and ``vehicle_acceleration`` (``xyz`` at ``timestamp_sample``),
  whichever pair has more samples.

PX4's body frame is FRD: quadgen's FLU has y and z negated, so both vectors are multiplied by
(1, -1, -1).  Times are the log's microseconds from its start, in seconds.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from quadgen.model.errors import QuadgenError
from quadgen.model.extras import require
from quadgen.model.motor import command_for_thrust
from quadgen.sims.identification.logs import Channel

FRD_TO_FLU = np.array([1.0, -1.0, -1.0])
TOPICS = ("actuator_motors", "sensor_combined", "vehicle_angular_velocity", "vehicle_acceleration")


def ulog_channels(path: Path, source: str) -> tuple[dict[str, Channel], list[str]]:
    """The commands, gyro and accelerometer of a ULog as :class:`Channel` (see the module docstring)."""
    pyulog = require("pyulog", "identify --format ulog")
    try:
        log = pyulog.ULog(str(path), list(TOPICS))
    except Exception as exc:  # pyulog raises bare exceptions for a file that is not a ULog
        raise QuadgenError(f"{source}: not a readable PX4 ULog ({type(exc).__name__}: {exc})") from None
    data = {d.name: d.data for d in log.data_list if d.multi_id == 0}
    start = int(log.start_timestamp)

    def seconds(stamps) -> np.ndarray:
        return (np.asarray(stamps, dtype=np.int64) - start) * 1e-6

    if "actuator_motors" not in data:
        raise QuadgenError(f"{source}: the log has no actuator_motors topic (the rotor commands)")
    motors = data["actuator_motors"]
    columns = []
    while f"control[{len(columns)}]" in motors:
        columns.append(motors[f"control[{len(columns)}]"])
    used = [i for i, c in enumerate(columns) if np.any(np.isfinite(c) & (c != 0))]
    if not used:
        raise QuadgenError(f"{source}: actuator_motors commands no motor (every control[i] is 0 or NaN)")
    n_rotors = max(used) + 1
    commands = np.clip(np.nan_to_num(np.column_stack(columns[:n_rotors]), nan=0.0), 0.0, 1.0)
    factor = float(log.initial_parameters.get("THR_MDL_FAC", 0.0))
    esc = command_for_thrust(commands, factor)  # the ESC's command of PX4's relative thrust
    channels = {"commands": Channel(seconds(motors["timestamp"]), esc, hold=True)}
    pairs = []
    if "sensor_combined" in data:
        s = data["sensor_combined"]
        accel_t = s["timestamp"].astype(np.int64) + s["accelerometer_timestamp_relative"].astype(np.int64)
        pairs.append(
            (
                len(s["timestamp"]),
                "sensor_combined",
                Channel(seconds(s["timestamp"]), np.column_stack([s[f"gyro_rad[{i}]"] for i in range(3)]) * FRD_TO_FLU),
                Channel(
                    seconds(accel_t), np.column_stack([s[f"accelerometer_m_s2[{i}]"] for i in range(3)]) * FRD_TO_FLU
                ),
            )
        )
    if "vehicle_angular_velocity" in data and "vehicle_acceleration" in data:
        g, a = data["vehicle_angular_velocity"], data["vehicle_acceleration"]
        pairs.append(
            (
                len(g["timestamp_sample"]),
                "vehicle_angular_velocity and vehicle_acceleration",
                Channel(
                    seconds(g["timestamp_sample"]), np.column_stack([g[f"xyz[{i}]"] for i in range(3)]) * FRD_TO_FLU
                ),
                Channel(
                    seconds(a["timestamp_sample"]), np.column_stack([a[f"xyz[{i}]"] for i in range(3)]) * FRD_TO_FLU
                ),
            )
        )
    if not pairs:
        raise QuadgenError(
            f"{source}: the log has neither sensor_combined nor vehicle_angular_velocity with vehicle_acceleration"
        )
    _, topic, gyro, accel = max(pairs, key=lambda p: p[0])
    channels["gyro"], channels["accel"] = gyro, accel
    notes = [
        f"body rates and specific force from {topic}; FRD turned into FLU (y and z negated)",
        f"commands: actuator_motors (relative thrust) through THR_MDL_FAC = {factor:g}, the ESC's command",
    ]
    return channels, notes


def parameter_lines(path) -> str:
    """The parameters a ULog was flown with (its initial parameters) as ``param set-default NAME
    VALUE`` lines, the form ``quadgen import px4`` reads."""
    pyulog = require("pyulog", "import px4 of a ULog")
    try:
        log = pyulog.ULog(str(path), [])
    except Exception as exc:
        raise QuadgenError(f"{path}: not a readable PX4 ULog ({type(exc).__name__}: {exc})") from None
    return "".join(f"param set-default {name} {value!r}\n" for name, value in sorted(log.initial_parameters.items()))
