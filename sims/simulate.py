"""Simulation under a piecewise-constant input schedule, with CVODES or the fixed-step RK4.

Both integrators stop exactly at every switch time of the schedule: CVODES integrates each
segment separately (re-initialised at the switch), RK4 divides each segment into whole steps.
An optional ground plane stops the run, or holds the vehicle on the ground, when z reaches 0
while descending; the contact is reported as an event.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
from scipy.optimize import brentq

from quadgen.codegen.functions import ModelFunctions, euler_function
from quadgen.model.errors import QuadgenError
from quadgen.model.signals import SignalKind

INTEGRATORS = ("cvodes", "rk4")
GROUND_MODES = (None, "stop", "clamp")


@dataclass(frozen=True)
class Segment:
    """Input ``u`` held from ``t_start`` [s] until the next segment starts (or the end)."""

    t_start: float
    u: tuple[float, ...]


@dataclass(frozen=True)
class Event:
    """Something that happened during a run, e.g. ground contact at time t [s]."""

    kind: str
    t: float
    detail: str


@dataclass(frozen=True)
class SimulationResult:
    """Times [s], states and inputs of one run; states can be looked up by name."""

    t: np.ndarray
    x: np.ndarray  # (len(t), nx)
    u: np.ndarray  # (len(t), nu), the input held from each sample onward
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    integrator: str
    events: tuple[Event, ...] = field(default=())
    euler: np.ndarray | None = None  # (len(t), 3) ZYX angles phi, theta, psi [rad], in every form

    def angle(self, name: str) -> np.ndarray:
        """The ZYX Euler angle ``"phi"``, ``"theta"`` or ``"psi"`` [rad] over the run: the state
        itself in the Euler forms, read off q in the quaternion form
        (:func:`quadgen.codegen.functions.euler_function`)."""
        names = ("phi", "theta", "psi")
        if name not in names or self.euler is None:
            raise KeyError(f"no Euler angle '{name}'; the angles are {', '.join(names)}")
        return self.euler[:, names.index(name)]

    def state(self, name: str) -> np.ndarray:
        """The trajectory of one state, by name (``"z"``, ``"z_dot"``, ...)."""
        try:
            return self.x[:, self.state_names.index(name)]
        except ValueError:
            raise KeyError(f"no state '{name}'; states are {', '.join(self.state_names)}") from None

    def input(self, name: str) -> np.ndarray:
        return self.u[:, self.input_names.index(name)]


def thrust_schedule(functions: ModelFunctions, pulses, t_end: float) -> list[Segment]:
    """Segments that produce the total thrust of ``pulses`` (ThrustPulse), split over the rotors
    with no moment, in the model's input mode; zero thrust between pulses (:func:`thrust_to_input`).
    """
    p = functions.model.params
    late = [q for q in pulses if q.t_start >= t_end]
    if late:
        raise QuadgenError(
            f"thrust pulse on [{late[0].t_start:g}, {late[0].t_end:g}) s starts at or after the horizon "
            f"{t_end:g} s: it would never act"
        )
    times = sorted({0.0, *(q.t_start for q in pulses), *(q.t_end for q in pulses)} - {t_end})
    segments = []
    for t0 in (t for t in times if 0.0 <= t < t_end):
        thrust = sum(q.thrust for q in pulses if q.t_start <= t0 < q.t_end)
        segments.append(Segment(t0, tuple(thrust_to_input(p, thrust))))
    return segments


def thrust_to_input(p, thrust: float) -> list[float]:
    """Input vector for a total thrust [N] upwards with no moment, in the input mode of the
    parameters ``p`` (:meth:`quadgen.model.input_modes.InputMode.thrust_to_input`).

    wrench: U1 = T, no moments; speed: Omega_i = sqrt(T / (4 b)) [rad/s] on the paper's vehicle
    (rotors that balance at equal speeds), else sqrt(T s_i / b_i) with the balanced shares s_i
    (:func:`quadgen.model.motor.speeds_for_thrust`); voltage: the steady-state voltage of each
    speed, V = R d Omega^2 / Kt + Ke Omega [V] (reached after the motor's lag).
    """
    return list(p.options.mode.thrust_to_input(p, thrust))


def _validate(functions, x0, segments, t_end, integrator, ground, dt):
    model = functions.model
    if integrator not in INTEGRATORS:
        raise QuadgenError(f"integrator {integrator!r}: must be one of {', '.join(INTEGRATORS)}")
    if ground not in GROUND_MODES:
        raise QuadgenError(f"ground {ground!r}: must be one of None, 'stop', 'clamp'")
    if np.shape(x0) != (model.nx,):
        raise QuadgenError(f"x0 has shape {np.shape(x0)}; the model has {model.nx} states")
    quaternion = list(model.state_indices(SignalKind.ATTITUDE_QUATERNION))
    if quaternion and not abs(np.linalg.norm(np.asarray(x0, float)[quaternion]) - 1.0) <= 1e-9:
        raise QuadgenError(
            f"x0: the attitude quaternion has norm {np.linalg.norm(np.asarray(x0, float)[quaternion]):.6g}, "
            "not 1 (set an attitude with model.with_attitude(x, phi, theta, psi))"
        )
    if not segments or segments[0].t_start != 0.0:
        raise QuadgenError("the input schedule must start at t = 0")
    starts = [s.t_start for s in segments]
    if any(b <= a for a, b in zip(starts, starts[1:])) or starts[-1] >= t_end:
        raise QuadgenError("segment start times must increase and lie before t_end")
    if any(len(s.u) != model.nu for s in segments):
        raise QuadgenError(f"every segment needs {model.nu} inputs ({', '.join(model.input_names)})")
    if not (math.isfinite(dt) and dt > 0):
        raise QuadgenError(f"dt {dt!r}: must be finite and > 0 [s]")


def simulate(
    functions: ModelFunctions,
    x0,
    segments,
    t_end: float,
    *,
    integrator: str = "cvodes",
    dt: float = 0.01,
    rtol: float = 1e-12,
    atol: float = 1e-12,
    ground: str | None = None,
) -> SimulationResult:
    """Integrate from x0 [model state order] over [0, t_end] [s] under ``segments``.

    Parameters
    ----------
    dt : float
        Output spacing [s] (CVODES) or step [s] (RK4); each segment is divided into the
        smallest whole number of intervals no longer than dt, so switches fall on samples.
    rtol, atol : float
        CVODES tolerances.
    ground : None | "stop" | "clamp"
        Ground plane at z = 0: stop at contact, or hold on the ground (velocities zeroed)
        until a later segment's thrust lifts the vehicle.
    """
    _validate(functions, np.asarray(x0, float), segments, t_end, integrator, ground, dt)
    model = functions.model
    iz = model.state_index_of(SignalKind.POSITION, axis="z")
    ivz = model.state_index_of(SignalKind.VELOCITY, axis="z")
    rates = list(model.state_indices(SignalKind.VELOCITY, SignalKind.ANGLE_RATE, SignalKind.BODY_RATE))
    stepper = _CvodesStepper(functions, rtol, atol) if integrator == "cvodes" else _Rk4Stepper(functions)
    ts, xs, us, events = [np.array([0.0])], [np.asarray(x0, float)[None, :].copy()], [], []
    bounds = [s.t_start for s in segments] + [t_end]
    resting = False
    for seg, t0, t1 in zip(segments, bounds[:-1], bounds[1:]):
        u = np.array(seg.u, float)
        n = max(1, math.ceil((t1 - t0) / dt - 1e-9))
        times = t0 + (t1 - t0) * np.arange(1, n + 1) / n
        times[-1] = t1
        x_start = xs[-1][-1]
        if resting:
            if float(functions.dynamics(x_start, u)[ivz]) <= 0:
                ts.append(times)
                xs.append(np.repeat(x_start[None, :], n, axis=0))
                us.append(np.repeat(u[None, :], n, axis=0))
                continue
            resting = False
            events.append(Event("liftoff", t0, "thrust exceeds weight"))
        states = stepper.grid(x_start, u, (t1 - t0) / n, n)
        below = np.nonzero((states[:, iz] < 0.0) & (states[:, ivz] < 0.0))[0] if ground else []
        if len(below) == 0:
            ts.append(times)
            xs.append(states)
            us.append(np.repeat(u[None, :], n, axis=0))
            continue
        k = int(below[0])
        t_prev = t0 if k == 0 else times[k - 1]
        x_prev = x_start if k == 0 else states[k - 1]
        if x_prev[iz] < 0.0:  # started below ground: contact at the segment start
            s_hit = 0.0
        else:
            s_hit = brentq(
                lambda sd, x_prev=x_prev, u=u: stepper.single(x_prev, u, sd)[iz] if sd > 0 else x_prev[iz],
                0.0,
                times[k] - t_prev,
                xtol=1e-13,
                rtol=4 * np.finfo(float).eps,
            )
        x_hit = stepper.single(x_prev, u, s_hit) if s_hit > 0 else x_prev.copy()
        t_hit = t_prev + s_hit
        events.append(Event("ground", t_hit, f"ground contact at {x_hit[ivz]:.6g} m/s"))
        ts.append(np.append(times[:k], t_hit))
        xs.append(np.vstack([states[:k], x_hit[None, :]]))
        us.append(np.repeat(u[None, :], k + 1, axis=0))
        if ground == "stop":
            break
        x_rest = x_hit.copy()
        x_rest[iz] = 0.0
        x_rest[rates] = 0.0  # at rest on the ground: velocities and attitude rates (not the rotors)
        xs[-1][-1] = x_rest
        resting = True
        rest_times = times[k:][times[k:] > t_hit]
        ts.append(rest_times)
        xs.append(np.repeat(x_rest[None, :], len(rest_times), axis=0))
        us.append(np.repeat(u[None, :], len(rest_times), axis=0))
    u_all = np.vstack(us + [us[-1][-1:]]) if us else np.zeros((1, model.nu))
    x_all = np.vstack(xs)
    euler = np.array(euler_function(model).map(len(x_all))(x_all.T)).T
    return SimulationResult(
        np.concatenate(ts), x_all, u_all, model.state_names, model.input_names, integrator, tuple(events), euler
    )


class _Rk4Stepper:
    """The model's RK4 step function, batched over a segment with ``mapaccum``."""

    def __init__(self, functions: ModelFunctions):
        self._step = functions.step
        self._batched: dict[int, ca.Function] = {}

    def grid(self, x0, u, h, n) -> np.ndarray:
        if n not in self._batched:
            self._batched[n] = self._step.mapaccum(n)
        out = self._batched[n](x0, np.repeat(u[:, None], n, axis=1), np.full((1, n), h))
        return np.array(out).T

    def single(self, x0, u, h) -> np.ndarray:
        return np.array(self._step(x0, u, h)).ravel()


class _CvodesStepper:
    """CVODES over one segment of constant u, output on an evenly spaced grid.

    Time is scaled, tau = (t - t0)/S in [0, 1] with S the segment's duration, so that one
    integrator per grid size serves every segment: dx/dtau = S f(x, u).  CVODES restarts only
    at the segment start, that is at the input switches.
    """

    def __init__(self, functions: ModelFunctions, rtol: float, atol: float):
        model = functions.model
        x = ca.SX.sym("x", model.nx)
        u = ca.SX.sym("u", model.nu)
        s = ca.SX.sym("s")
        self._dae = {"x": x, "p": ca.vertcat(u, s), "ode": s * functions.dynamics(x, u)}
        self._opts = {"abstol": atol, "reltol": rtol, "max_num_steps": 1000000}
        self._solvers: dict[int, ca.Function] = {}

    def _solver(self, n: int) -> ca.Function:
        if n not in self._solvers:
            grid = [k / n for k in range(1, n + 1)]
            self._solvers[n] = ca.integrator(f"segment_{n}", "cvodes", self._dae, 0.0, grid, self._opts)
        return self._solvers[n]

    def grid(self, x0, u, h, n) -> np.ndarray:
        try:
            out = self._solver(n)(x0=x0, p=np.concatenate([u, [h * n]]))["xf"]
        except RuntimeError as exc:  # CVODES gave up: one line, not CasADi's traceback
            why = next((line for line in reversed(str(exc).splitlines()) if "CVode" in line), str(exc).splitlines()[-1])
            raise QuadgenError(
                f"CVODES failed on a segment of {h * n:g} s ({why.split(': ', 1)[-1].strip()}): the state leaves "
                "what the integrator can follow (a vehicle that tumbles, or diverges)"
            ) from None
        return np.array(out).T

    def single(self, x0, u, h) -> np.ndarray:
        return self.grid(x0, u, h, 1)[0]
