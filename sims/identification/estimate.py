"""Equation-error identification of a vehicle's coefficients from a flight log
(docs/how-to/identify.md "Method").

For each fitted sample the model predicts, from the logged body rates and the rotor speeds
(the commands through the lag tau), the two things the IMU measures:

- the specific force f = R^T (v_dot + g e_z) [m/s^2], body axes: what the accelerometer reads;
- the angular acceleration omega_dot [rad/s^2], body axes: the gyro's derivative.

Both come from quadgen's own model (``build_model`` in the quaternion form with speed inputs,
its CasADi ``dynamics_p`` and its exact parameter Jacobian), so any airframe the model describes
is identified by the same code.  Where the file has ``[aero]`` terms the model's drag needs the
air velocity: the log's velocity and attitude are the states (:attr:`Problem.x_all`), and the
drag coefficients (:data:`AERO`) are estimable like any other parameter of f, by name.  The
residuals are

    r_f = S a_meas - S f(x, Omega(tau), p)     r_w = D omega_meas - D integral(omega_dot(x, Omega(tau), p) dt)

with S and D the same zero-phase Savitzky-Golay smoother and differentiator (the differentiated
gyro is the dependent variable: its noise does not bias the coefficients), weighted by each
channel's residual standard deviation, and minimised over the coefficients p and ln tau jointly
(Gauss-Newton: SciPy's least_squares, with the model's exact Jacobian S df/dp and central
differences for the command map's ln tau and f), from the best of a coarse scan of tau.  The
model is evaluated only where the fitted samples' filters read it (:func:`_filter_support`).
The covariance of all estimates, tau included, is the sandwich H^-1 G H^-1 with G summing the
residuals' autocovariance over lags, flat over the filters' reach and tapering beyond
(:func:`_sandwich`): the filters and unmodelled dynamics correlate neighbouring residuals, and
the plain (J^T J)^-1 would be too narrow.  Each estimate's effective sample size,
n Var_white / Var (n samples, Var_white the variance were the residuals white), states how many
independent samples its interval is worth.
"""

from __future__ import annotations

import functools
import math
import re
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
from scipy import optimize, signal, stats

from quadgen.model.errors import QuadgenError
from quadgen.model.motor import normalized_thrust
from quadgen.model.parameters import AERO_COEFFICIENTS, Parameters
from quadgen.model.signals import SignalKind
from quadgen.sims.identification import filters
from quadgen.sims.identification.logs import FlightLog

CHANNELS = ("f_x", "f_y", "f_z", "omega_dot_x", "omega_dot_y", "omega_dot_z")
CHANNEL_UNITS = ("m/s^2",) * 3 + ("rad/s^2",) * 3
# What each coefficient needs the log to do, for the message when it does not.
EXCITED_BY = {
    "b": "the thrust to vary (climbs and descents)",
    "d": "yaw moments (yaw turns)",
    "Ix": "roll moments (roll manoeuvres)",
    "Iy": "pitch moments (pitch manoeuvres)",
    "Iz": "yaw moments (yaw turns)",
    "tau": "the commands to change quickly",
    "thrust_model_factor": "the commands to sweep a wide range (the thrust curve's shape), with normalised commands",
    "b_i": "rotor i's thrust to vary against the others'",
    "d_i": "yaw moments (yaw turns)",
    "bias_x": "nothing: it is an offset",
    "bias_y": "nothing: it is an offset",
    "bias_z": "the thrust to vary, apart from its mean",
    # the [aero] coefficients (docs/conventions.md "Aerodynamic effects"): each needs airspeed
    # that varies over the log, so that its force is not a constant offset
    "c_Dx": "airspeed along x_B that varies (forward and backward flight at a few m/s)",
    "c_Dy": "airspeed along y_B that varies (sideways flight at a few m/s)",
    "c_Dz": "airspeed along z_B that varies (climbs and descents at speed, or fast flight tilted)",
    "k_d": "horizontal flight at speed (airspeed in the rotor plane), varying",
    "k_z": "climbs and descents at speed (airspeed along the rotor axes)",
    "k_flap": "horizontal flight at speed (the flapping moment rolls and pitches with the airspeed)",
    "k_h": "horizontal flight whose speed varies (translational lift), apart from the thrust's changes",
}
AERO = AERO_COEFFICIENTS  # estimable where the file has [aero] terms and the log velocity and attitude
# The command map's parameters: they shape the rotor speeds the model sees (the lag tau, the
# thrust curve f of normalised commands), so their Jacobian columns are central differences of
# the lag filter's output, the model's parameters' exact (CasADi's).
COMMAND_MAP = ("tau", "thrust_model_factor")
ESTIMABLE = ("b", "d", "Ix", "Iy", "Iz", *COMMAND_MAP, *AERO)
BIASES = ("bias_x", "bias_y", "bias_z")  # accelerometer offsets [m/s^2], nuisance parameters
DEFAULT_ESTIMATE = ("b", "d", "Ix", "Iy", "tau")
TAU_BOUNDS = (1e-3, 0.5)  # [s] the range of the lag's start scan
TAU_SCAN_POINTS = 9
SETTLE = 0.5  # [s] not fitted after a log's start or a gap with turning rotors: 5 tau for tau up to 0.1 s
NOT_IDENTIFIABLE_REL_SE = 0.5  # a standard error above half the estimate: not determined by the log
FRACTIONS = ("thrust_model_factor",)  # in [0, 1]: the standard error against the range, not the value
CONFIDENCE = 0.95
Z95 = float(stats.norm.ppf(0.5 + CONFIDENCE / 2))
UNITS = {
    "b": "N*s^2",
    "d": "N*m*s^2",
    "Ix": "kg*m^2",
    "Iy": "kg*m^2",
    "Iz": "kg*m^2",
    "tau": "s",
    "thrust_model_factor": "",
    "bias_x": "m/s^2",
    "bias_y": "m/s^2",
    "bias_z": "m/s^2",
    # as the parameter file reference gives them (rad is 1: N/((m/s)*(rad/s)) is N*s^2/m)
    "c_Dx": "N/(m/s)^2",
    "c_Dy": "N/(m/s)^2",
    "c_Dz": "N/(m/s)^2",
    "k_d": "N/((m/s)*(rad/s))",
    "k_z": "N/((m/s)*(rad/s))",
    "k_flap": "N*m/((m/s)*(rad/s))",
    "k_h": "N/(m/s)^2",
}


@dataclass(frozen=True)
class Settings:
    """How to identify.

    estimate : the coefficients to fit (:data:`ESTIMABLE`); the others keep the file's values.
    full_speed : rotor speed [rad/s] at a normalised command of 1 (1 for speed commands).
    inertia_ratio : with it, Iz = inertia_ratio (Ix + Iy) / 2 (the yaw equation alone fixes only d / Iz).
    accel_bias : fit a constant accelerometer offset on each axis.
    filter_window : the Savitzky-Golay window [s]; filter_order its polynomial order.
    tau : a fixed lag [s] instead of the search (when ``tau`` is not estimated; default the file's).
    """

    estimate: tuple[str, ...] = DEFAULT_ESTIMATE
    full_speed: float = 1.0
    inertia_ratio: float | None = None
    accel_bias: bool = False
    filter_window: float = 0.04
    filter_order: int = 3
    tau: float | None = None


@dataclass(frozen=True)
class Estimate:
    """One coefficient: value, standard error and 95 % interval, SI units."""

    name: str
    value: float
    se: float
    unit: str
    start: float  # the file's value it started from
    derived: bool = False  # computed from others (Iz with an inertia ratio)
    effective_samples: float = math.nan  # n Var_white / Var: the independent samples the interval is worth

    @property
    def interval(self) -> tuple[float, float]:
        return (self.value - Z95 * self.se, self.value + Z95 * self.se)


@dataclass(frozen=True)
class ChannelFit:
    name: str
    unit: str
    rmse: float
    r2: float
    samples: int


@dataclass
class Identification:
    """The result: estimates, covariance (names order), fit per channel, and what the figures need."""

    estimates: dict[str, Estimate]
    names: tuple[str, ...]
    covariance: np.ndarray
    channels: tuple[ChannelFit, ...]
    lags: int
    tau_scan: tuple[np.ndarray, np.ndarray]  # tau [s], cost
    measured: np.ndarray  # (n, 6) filtered measurements of the fitted samples
    predicted: np.ndarray  # (n, 6)
    t: np.ndarray
    condition_number: float
    params: Parameters
    settings: Settings
    notes: list[str] = field(default_factory=list)
    normalized: bool = False  # the logs' commands were normalised (Omega_full sqrt(f u^2 + (1 - f) u))
    method: str = "equation error"  # or "output error" (:mod:`quadgen.sims.identification.output_error`)

    @property
    def correlation(self) -> np.ndarray:
        s = np.sqrt(np.diag(self.covariance))
        return self.covariance / np.outer(s, s)


@dataclass(frozen=True)
class Selection:
    """A log and the windows [s] (its own clock) of it to fit; no windows: all of it."""

    log: FlightLog
    windows: tuple[tuple[float, float], ...] = ()

    def mask(self) -> np.ndarray:
        t = self.log.t
        if not self.windows:
            return np.ones(len(t), dtype=bool)
        keep = np.zeros(len(t), dtype=bool)
        for t0, t1 in self.windows:
            if not t0 < t1:
                raise QuadgenError(f"--window {t0:g}:{t1:g}: the start must come before the end")
            if t0 < t[0] - 1e-9 or t1 > t[-1] + 1e-9:
                raise QuadgenError(
                    f"--window {t0:g}:{t1:g} is outside {self.log.name}, which runs from {t[0]:.3f} to {t[-1]:.3f} s"
                )
            keep |= (t >= t0) & (t <= t1)
        return keep


# a starting value to suggest for an [aero] coefficient (of the order of the aero preset's)
_AERO_START = {"c_Dx": 0.01, "c_Dy": 0.01, "c_Dz": 0.01, "k_d": 1e-4, "k_z": 1e-4, "k_flap": 1e-6, "k_h": 1e-3}
PER_ROTOR = re.compile(r"^(b|d)_(\d+)$")  # rotor i's own b or d


def _excited_by(name: str) -> str:
    match = PER_ROTOR.match(name)
    if match:
        return EXCITED_BY[f"{match[1]}_i"].replace("rotor i", f"rotor {match[2]}")
    return EXCITED_BY[name]


def with_own_coefficients(params: Parameters) -> Parameters:
    """The same vehicle with every rotor's b and d written into its own table, so that each is a
    parameter of f (``rotor<i>_b``, ``rotor<i>_d``): what estimating them one by one needs."""
    from quadgen.model.parameters import _as_table, parse_parameters

    table = _as_table(params)
    rotors = []
    for geometry, coefficients in zip(params.geometry, params.rotor_coefficients):
        rotor = {"position": list(geometry.position), "axis": list(geometry.axis), "spin": geometry.spin}
        rotor.update(b=coefficients.b, d=coefficients.d)
        if coefficients.J_rot != params.J_rot:
            rotor["J"] = coefficients.J_rot - params["Jr"]
        rotors.append(rotor)
    table["rotor"] = rotors
    table["model"].pop("frame", None)
    table["body"].pop("l", None)
    return parse_parameters(table, params.source, params.sha256)


class Vehicle:
    """What a fit needs of the vehicle, built once (about a second: the derivation): the model in
    the quaternion form with speed inputs, its CasADi functions, the parametrisation
    p = offset + mapping theta of the estimated coefficients, and the IMU function.

    ``inputs="speed_command"`` builds the model whose rotor speeds are states behind the lag tau,
    for output error (:mod:`quadgen.sims.identification.output_error`): tau is then one of its
    parameters, estimated through the mapping like the others, and there is no IMU function."""

    def __init__(self, params: Parameters, settings: Settings, inputs: str = "speed"):
        from quadgen.codegen.functions import attitude_function, build_functions
        from quadgen.model import build_model

        self.settings = settings
        model_params = params.replace(inputs=inputs, rotation="quaternion")
        if any(PER_ROTOR.match(name) for name in settings.estimate):
            model_params = with_own_coefficients(model_params)
        self.model = build_model(model_params)
        self.fns = build_functions(self.model)
        self.names = self.fns.parameter_names
        self.p0 = self.fns.default_parameters
        # the command map's parameters that are not the model's own (tau is, with lagged inputs)
        self.outside = tuple(n for n in COMMAND_MAP if n not in self.names)
        self.theta_names, self.mapping, self.offset = self._parametrisation()
        self.imu = (
            _ImuFunction(self.model, self.fns, attitude_function(self.model), self.offset, self.mapping)
            if inputs == "speed"
            else None
        )

    # --- the parametrisation p = offset + map theta ---------------------------------------------------
    def _parametrisation(self):
        s = self.settings
        estimate = [e for e in s.estimate if e not in self.outside]
        for name in estimate:
            per_rotor = PER_ROTOR.match(name)
            if name not in ESTIMABLE and not (per_rotor and 1 <= int(per_rotor[2]) <= len(self.model.params.geometry)):
                raise QuadgenError(
                    f"--estimate {name}: one of {', '.join(ESTIMABLE)}, or b_i, d_i for rotor i's own (1 to "
                    f"{len(self.model.params.geometry)})"
                )
            if per_rotor and per_rotor[1] in estimate:
                raise QuadgenError(f"--estimate {per_rotor[1]} and {name}: the shared and a rotor's own; choose one")
        aero = [name for name in estimate if name in AERO]
        if aero and not self.model.params.aero:
            raise QuadgenError(
                f"--estimate {aero[0]}: the file has no [aero] terms, so its model has no {aero[0]}; add to the file "
                f"an [aero] table with a non-zero starting value (e.g. {aero[0]} = {_AERO_START[aero[0]]}) so that the model has the term"
            )
        if "Iz" in estimate and s.inertia_ratio is not None:
            raise QuadgenError("--estimate Iz with --inertia-ratio: the ratio sets Iz from Ix and Iy; drop one")
        if "d" in estimate and "Iz" in estimate:
            raise QuadgenError(
                "--estimate d and Iz: the yaw equation of a flight log fixes only d / Iz; give Iz (estimate d only, "
                "Iz from the file, e.g. a torsion-pendulum value) or an inertia ratio (--inertia-ratio R: "
                "Iz = R (Ix + Iy) / 2)"
            )
        names = [*estimate, *(BIASES if s.accel_bias else ())]
        n_p = len(self.names)
        mapping = np.zeros((n_p, len(names)))
        fixed = self.p0.copy()
        for j, name in enumerate(names):
            if name in BIASES:
                continue
            per_rotor = PER_ROTOR.match(name)
            if per_rotor:
                rows = [self.names.index(f"rotor{per_rotor[2]}_{per_rotor[1]}")]
            else:
                rows = [i for i, pn in enumerate(self.names) if pn == name or re.fullmatch(rf"rotor\d+_{name}", pn)]
            if not rows:
                raise QuadgenError(f"--estimate {name}: not a parameter of this vehicle's model")
            for i in rows:
                mapping[i, j] = 1.0
                fixed[i] = 0.0
        if s.inertia_ratio is not None:
            iz = self.names.index("Iz")
            fixed[iz] = 0.0
            for axis in ("Ix", "Iy"):
                k = self.names.index(axis)
                if axis in names:
                    mapping[iz, names.index(axis)] = s.inertia_ratio / 2
                else:
                    fixed[iz] += s.inertia_ratio / 2 * self.p0[k]
        return tuple(names), mapping, fixed


class Problem:
    """The model and the log's samples, ready to evaluate residuals for coefficients p(theta)."""

    def __init__(self, params: Parameters, selections: list, settings: Settings, vehicle: Vehicle | None = None):
        self.settings = settings
        self.params = params
        self.selections = [s if isinstance(s, Selection) else Selection(s) for s in selections]
        logs = [s.log for s in self.selections]
        n_rotors = params.n_rotors
        for log in logs:
            if log.n_rotors != n_rotors:
                raise QuadgenError(f"{log.name}: {log.n_rotors} rotor commands, the vehicle has {n_rotors} rotors")
        vehicle = vehicle if vehicle is not None else Vehicle(params, settings)
        self.vehicle = vehicle
        self.model, self.fns, self.names, self.p0 = vehicle.model, vehicle.fns, vehicle.names, vehicle.p0
        self.theta_names, self._map, self._offset = vehicle.theta_names, vehicle.mapping, vehicle.offset
        self._imu = vehicle.imu
        self.dt = _common_dt(logs)
        self.window = filters.savgol_window(settings.filter_window, self.dt, settings.filter_order)
        # one long array of the logs' samples, segments kept apart; the rotor-speed lag runs over
        # whole logs (a window does not restart it), the windows choose what is fitted, and the
        # model is evaluated where the fitted samples' filters read it (_filter_support)
        self.segments, self.continues, offset = [], [], 0
        chosen = []
        for sel in self.selections:
            log = sel.log
            self.segments += [(a + offset, b + offset) for a, b in log.segments]
            self.continues += [j > 0 for j in range(len(log.segments))]
            chosen.append(sel.mask())
            offset += len(log.t)
        cat = lambda key: np.concatenate([getattr(lg, key) for lg in logs])  # noqa: E731
        self.t = cat("t")
        self.normalized = logs[0].command_kind == "normalized"
        if "thrust_model_factor" in settings.estimate and not self.normalized:
            raise QuadgenError(
                "--estimate thrust_model_factor: it shapes normalised commands (thrust f u^2 + (1 - f) u); "
                f"the commands of {logs[0].name} are rotor speeds"
            )
        self.commands = cat("commands")  # as logged: rotor speeds [rad/s] or normalised commands
        self.gyro = cat("gyro")
        self.accel = cat("accel")
        self.valid = cat("valid")
        self.attitude = None if any(lg.attitude is None for lg in logs) else cat("attitude")
        self.velocity = None if any(lg.velocity is None for lg in logs) else cat("velocity")
        if params.aero and (self.velocity is None or self.attitude is None):
            raise QuadgenError(
                "the vehicle has [aero] terms, which need the velocity and attitude: the log has no vx, vy, vz or qw..qz"
            )
        inner = filters.usable(self.segments, self.window)
        mask = np.zeros(len(self.t), dtype=bool)
        for a, b in inner:
            mask[a:b] = True
        # a log, or a stretch after a gap, that starts with the rotors turning starts from a
        # speed that is not known (the commands in a gap are not): its first SETTLE seconds are
        # not fitted (the lag forgets the start by then)
        settle = np.zeros(len(self.t), dtype=bool)
        for a, b in self.segments:
            if np.any(self.commands[a] > 0):
                settle[a : a + int(np.searchsorted(self.t[a:b], self.t[a] + SETTLE))] = True
        # every motor off for SETTLE seconds (the rotors have stopped) and the accelerometer still
        # above g / 2: the vehicle stands on the ground (or in a hand), held up by a force the
        # model does not have; not fitted.  A drop with the motors cut is flight: the rotors run
        # down through the lag, then the specific force falls towards 0.
        off = _stopped_for(np.all(self.commands == 0, axis=1), self.t, SETTLE)
        off &= np.linalg.norm(self.accel, axis=1) > params["g"] / 2
        chosen_all = np.concatenate(chosen)
        self.notes = []
        if np.any(off & chosen_all):
            self.notes.append(
                f"{int(np.sum(off & chosen_all))} samples with every motor off and the vehicle held up (on the ground) "
                "are not fitted; "
                "choose windows of free flight"
            )
        self.fit = mask & self.valid & chosen_all & ~settle & ~off
        if self.fit.sum() < 4 * self.window:
            raise QuadgenError(
                f"too few samples to fit ({int(self.fit.sum())}): the windows hold no stretch without gaps longer "
                f"than two filter windows ({2 * self.window * self.dt:.3f} s); choose longer windows"
            )
        self.fit_segments = _runs(self.fit)
        self._support, self._support_runs, self._fit_in_support = _filter_support(
            self.fit, self.segments, self.window // 2
        )
        order = settings.filter_order
        measured = np.column_stack(
            [
                filters.smooth(self.accel, self.window, order, self.segments, self.dt),
                filters.smooth(self.gyro, self.window, order, self.segments, self.dt, deriv=1),
            ]
        )
        self.measured = measured[self.fit]

    def start(self) -> np.ndarray:
        """theta of the file's values (offsets 0)."""
        out = []
        for j, name in enumerate(self.theta_names):
            if name in BIASES:
                out.append(0.0)
            else:
                rows = np.flatnonzero(self._map[:, j])
                rows = [r for r in rows if self.names[r] != "Iz" or name == "Iz"]
                out.append(float(np.mean(self.p0[rows])))
        return np.array(out)

    def p_of(self, theta: np.ndarray) -> np.ndarray:
        return self._offset + self._map @ theta[: self._map.shape[1]]

    # --- the samples ----------------------------------------------------------------------------------
    def commanded_speeds(self, factor: float) -> np.ndarray:
        """The rotor speeds [rad/s] the commands ask for in steady state: the logged speeds, or of
        normalised commands u Omega_full sqrt(f u^2 + (1 - f) u), f = ``factor`` (PX4's thrust
        model, docs/conventions.md "Motor commands"; f = 1 is Omega_full u exactly).  The root is of
        a value clipped at 0, which only an f above 1 (a central difference at f = 1) makes negative."""
        if not self.normalized:
            return self.commands
        return self.settings.full_speed * np.sqrt(np.maximum(normalized_thrust(self.commands, factor), 0.0))

    def rotor_speeds(self, tau: float, factor: float) -> np.ndarray:
        return filters.rotor_speed_lag(self.commanded_speeds(factor), self.t, tau, self.segments, self.continues)

    def predict(self, theta: np.ndarray, tau: float, factor: float, jacobian: bool = False):
        """The filtered model outputs (n, 6) of the fitted samples, in the rows of ``measured``,
        with the lag ``tau`` [s] and the thrust model factor ``factor`` of normalised commands,
        and with ``jacobian`` their derivative with respect to theta (n, 6, n_theta)."""
        speeds = self.rotor_speeds(tau, factor)[self._support]  # the lag over the whole logs
        k = self._map.shape[1]
        y, d = self._imu(self._x_support, speeds, theta[:k], jacobian)
        smoothed = self._filtered(y)[self._fit_in_support]
        smoothed = self._add_bias(smoothed, theta)
        if not jacobian:
            return smoothed
        d = self._filtered(d)[self._fit_in_support]
        full = np.zeros((d.shape[0], 6, len(self.theta_names)))
        full[:, :, :k] = d
        for j, name in enumerate(self.theta_names):
            if name in BIASES:
                full[:, BIASES.index(name), j] = 1.0
        return smoothed, full

    def _filtered(self, y: np.ndarray) -> np.ndarray:
        """The filters of the measurements applied to model outputs (n, 6, ...) of the filters'
        support (:func:`_filter_support`): S on the specific force, D of the integral on the
        angular acceleration (filters.differentiated_integral)."""
        order = self.settings.filter_order
        segments = self._support_runs
        out = np.empty_like(y)
        out[:, :3] = filters.smooth(y[:, :3], self.window, order, segments, self.dt)
        out[:, 3:] = filters.differentiated_integral(y[:, 3:], self.window, order, segments, self.dt)
        return out

    def _add_bias(self, y: np.ndarray, theta: np.ndarray) -> np.ndarray:
        for j, name in enumerate(self.theta_names):
            if name in BIASES:
                y[:, BIASES.index(name)] += theta[j]
        return y

    @functools.cached_property
    def _x_support(self) -> np.ndarray:
        return self.x_all[self._support]

    @functools.cached_property
    def x_all(self) -> np.ndarray:
        """x (n_all, nx) of every sample (predict reads those of the filters' support): the logged body
        rates, attitude and velocity; identity attitude and zero velocity where the log has none
        (without [aero] the specific force and the angular acceleration do not depend on them)."""
        m = self.model
        x = np.zeros((len(self.t), m.nx))
        q = m.state_indices(SignalKind.ATTITUDE_QUATERNION)
        x[:, q[0]] = 1.0
        if self.attitude is not None:
            x[:, list(q)] = self.attitude
        x[:, list(m.state_indices(SignalKind.BODY_RATE))] = self.gyro
        if self.velocity is not None:
            x[:, list(m.state_indices(SignalKind.VELOCITY))] = self.velocity
        return x


def _compiled(name: str, inputs, outputs) -> ca.Function:
    """A CasADi function compiled by CasADi's JIT through the system's C compiler (about 0.2 s;
    it then evaluates about six times faster than CasADi's virtual machine), or the virtual
    machine's where no compiler works: the same numbers either way."""
    try:
        return ca.Function(name, inputs, outputs, {"jit": True, "compiler": "shell", "jit_options": {"flags": ["-O2"]}})
    except RuntimeError:
        return ca.Function(name, inputs, outputs)


class _ImuFunction:
    """(x (n, nx), Omega (n, N), theta) -> y (n, 6) and dy/dtheta (n, 6, k): the specific force
    R^T (v_dot + g e_z) and the body angular acceleration of the model at p = offset + map theta,
    mapped over the samples.  Arrays pass through CasADi's buffers without a copy (a C-ordered
    (n, nx) array is CasADi's column-major (nx, n))."""

    def __init__(self, model, fns, attitude: ca.Function, offset: np.ndarray, mapping: np.ndarray):
        x = ca.SX.sym("x", model.nx)
        u = ca.SX.sym("u", model.nu)
        theta = ca.SX.sym("theta", mapping.shape[1])
        p = ca.DM(offset) + ca.DM(mapping) @ theta
        xdot = fns.dynamics_p(x, u, p)
        rot, _, _ = attitude(x)
        g = p[fns.parameter_names.index("g")]
        v_dot = ca.vertcat(*[xdot[i] for i in model.state_indices(SignalKind.VELOCITY)])
        f = rot.T @ (v_dot + ca.vertcat(0, 0, g))
        w_dot = ca.vertcat(*[xdot[i] for i in model.state_indices(SignalKind.BODY_RATE)])  # body rates
        y = ca.vertcat(f, w_dot)
        self.k = mapping.shape[1]
        self._value = _compiled("imu", [x, u, theta], [y])
        self._jacobian = _compiled("imu_jacobian", [x, u, theta], [y, ca.densify(ca.jacobian(y, theta))])
        self._maps: dict = {}

    def __call__(self, x: np.ndarray, u: np.ndarray, theta: np.ndarray, jacobian: bool):
        n = len(x)
        key = (n, jacobian)
        if key not in self._maps:
            f = self._jacobian if jacobian else self._value
            mapped = f.map("imu_map", "serial", n, [2], [])  # theta shared by every sample
            self._maps[key] = mapped.buffer()
        buf, run = self._maps[key]
        x = np.ascontiguousarray(x, dtype=float)
        u = np.ascontiguousarray(u, dtype=float)
        theta = np.ascontiguousarray(theta, dtype=float)
        y = np.zeros((n, 6))
        buf.set_arg(0, memoryview(x))
        buf.set_arg(1, memoryview(u))
        buf.set_arg(2, memoryview(theta))
        buf.set_res(0, memoryview(y))
        if jacobian:
            d = np.zeros((n * self.k, 6))
            buf.set_res(1, memoryview(d))
        run()
        if not jacobian:
            return y, None
        return y, d.reshape(n, self.k, 6).transpose(0, 2, 1)


def _stopped_for(zero: np.ndarray, t: np.ndarray, duration: float) -> np.ndarray:
    """Where ``zero`` has held for at least ``duration`` [s] (since the last sample it was False)."""
    out = np.zeros(len(zero), dtype=bool)
    since = None
    for i, z in enumerate(zero):
        if not z:
            since = None
            continue
        since = t[i] if since is None else since
        out[i] = t[i] - since >= duration
    return out


def _common_dt(logs) -> float:
    rates = [lg.rate for lg in logs]
    if max(rates) / min(rates) > 1.01:
        raise QuadgenError(
            "the logs have different sample rates ("
            + ", ".join(f"{r:.1f} Hz" for r in rates)
            + "); identify them one by one"
        )
    return 1.0 / float(np.mean(rates))


def _filter_support(fit: np.ndarray, segments, half: int):
    """The samples whose model outputs the fitted ones' filters read: each run of fitted samples
    with ``half`` [samples] (half the Savitzky-Golay window) on either side.  That stays inside
    the run's segment, as every fitted sample is at least half a window inside it
    (filters.usable).  Returns (their indices, in the logs' order; their runs within each
    segment, as [start, stop) into those indices; the fitted samples' positions in them, in the
    order of ``fit``'s, which is that of Problem.measured).  The filters' fitted outputs on these runs are those on
    the whole segments (the Savitzky-Golay sums read the same samples; the running integral
    starts elsewhere, a constant that D ignores), and the model is evaluated on fewer samples:
    60 % fewer on the three Crazyflie logs in their windows."""
    needed = np.zeros(len(fit), dtype=bool)
    for a, b in _mask_runs(fit):
        needed[max(a - half, 0) : b + half] = True
    parts, runs, n = [], [], 0
    for a, b in segments:
        for start, stop in _mask_runs(needed[a:b]):
            parts.append(np.arange(a + start, a + stop))
            runs.append((n, n + stop - start))
            n += stop - start
    support = np.concatenate(parts)
    positions = np.flatnonzero(fit[support])
    if len(positions) != int(fit.sum()):
        raise AssertionError("a fitted sample outside the segments")  # filters.usable rules it out
    return support, runs, positions


def _mask_runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) ranges of True in ``mask``, as indices into ``mask`` itself (:func:`_runs`:
    into mask[mask])."""
    edges = np.flatnonzero(np.diff(np.concatenate([[False], mask, [False]]).astype(np.int8)))
    return list(zip(edges[::2].tolist(), edges[1::2].tolist()))


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) ranges of True in ``mask``, as indices into mask[mask] (the fitted samples)."""
    idx = np.flatnonzero(mask)
    if len(idx) == 0:
        return []
    breaks = np.flatnonzero(np.diff(idx) > 1) + 1
    bounds = [0, *breaks.tolist(), len(idx)]
    return list(zip(bounds[:-1], bounds[1:]))


# --- the fit -------------------------------------------------------------------------------------------
def identify(
    params: Parameters, logs: list, settings: Settings = Settings(), vehicle: Vehicle | None = None
) -> Identification:
    """Fit ``settings.estimate`` of the vehicle ``params`` to ``logs`` (each a :class:`Selection`
    or a whole :class:`FlightLog`; see the module docstring).

    Raises
    ------
    QuadgenError
        For coefficients the logs cannot determine: a structural pair (d with Iz), a
        coefficient the log does not excite, a standard error above half the estimate.
    """
    return solve(Problem(params, logs, settings, vehicle))


def solve(problem: Problem) -> Identification:
    s = problem.settings
    theta0 = problem.start()
    estimate_tau = "tau" in s.estimate
    tau0 = s.tau if s.tau is not None else problem.params["tau"]
    if estimate_tau and s.tau is not None:
        raise QuadgenError("--estimate tau with --tau: a fixed lag is not estimated; drop one")
    estimate_factor = "thrust_model_factor" in s.estimate
    factor0 = problem.params["thrust_model_factor"]
    scale = np.where(theta0 != 0, np.abs(theta0), 1.0)
    predicted0, d0 = problem.predict(theta0, tau0, factor0, jacobian=True)
    sigma = _channel_sigma(problem.measured - predicted0)
    _scale_zero_starts(problem.theta_names, theta0, d0, sigma, scale)
    _check_excitation(problem.theta_names, d0, sigma, scale)
    k = len(theta0)

    # z = (theta / scale, ln tau, f): the command map's parameters join the Gauss-Newton iteration
    # (their columns by central differences of the lag filter, step h in ln tau and in f; the
    # model's columns are exact, CasADi's)
    i_factor = k + estimate_tau  # where f is in z

    def unpack(z):
        return (
            z[:k] * scale,
            math.exp(z[k]) if estimate_tau else tau0,
            z[i_factor] if estimate_factor else factor0,
        )

    def weighted(z, sigma):
        theta, tau, factor = unpack(z)
        return (problem.measured - problem.predict(theta, tau, factor)) / sigma

    def jacobian(z, sigma, model_only=False):
        """The weighted Jacobian of the model's outputs in z; ``model_only``: theta's columns alone
        (the tau scan's Gauss-Newton step, which holds the command map's parameters)."""
        theta, tau, factor = unpack(z)
        _, d = problem.predict(theta, tau, factor, jacobian=True)
        cols = [d * scale[None, None, :]]
        h = 1e-3
        for i in range(k, k if model_only else len(z)):
            up, down = z.copy(), z.copy()
            up[i] += h
            down[i] -= h
            diff = problem.predict(*unpack(up)) - problem.predict(*unpack(down))
            cols.append((diff / (2 * h))[:, :, None])
        return np.concatenate(cols, axis=2) / sigma[None, :, None]  # the model's: the residual's is minus it

    def fit(z, sigma):
        sol = optimize.least_squares(
            lambda v: weighted(v, sigma).ravel(),
            z,
            jac=lambda v: -jacobian(v, sigma).reshape(-1, len(v)),
            method="lm",
            xtol=1e-8,
            ftol=1e-10,
        )
        return sol.x

    def one_step(z, sigma, jac=None):
        """The cost after one Gauss-Newton step in theta from z at z's tau (the tau scan), with
        ``jac`` the Jacobian in theta to use (default: at z)."""
        r = weighted(z, sigma).ravel()
        if jac is None:
            jac = jacobian(z, sigma, model_only=True).reshape(-1, k)
        step = np.linalg.lstsq(jac, r, rcond=None)[0]
        return 0.5 * float(np.sum((r - jac @ step) ** 2))

    z = theta0 / scale
    taus = np.geomspace(*TAU_BOUNDS, TAU_SCAN_POINTS) if estimate_tau else np.array([tau0])
    tail = [factor0] if estimate_factor else []
    if estimate_tau:  # start the iteration at the best of a coarse scan of tau
        costs = [one_step(np.concatenate([z, [math.log(t)], tail]), sigma) for t in taus]
        z = np.append(z, math.log(taus[int(np.argmin(costs))]))
    z = np.concatenate([z, tail])
    z = fit(z, sigma)
    sigma = _channel_sigma(weighted(z, sigma) * sigma)  # the weights of the residuals (per-channel ML)
    z = fit(z, sigma)
    theta, tau, factor = unpack(z)
    residual = weighted(z, sigma)
    predicted = problem.measured - residual * sigma
    jac = jacobian(z, sigma)
    if estimate_tau:  # the profile: each tau's cost after a step from the optimum's theta
        at_optimum = jac[:, :, :k].reshape(-1, k)
        costs = np.array(
            [one_step(np.concatenate([z[:k], [math.log(t)], z[i_factor:]]), sigma, at_optimum) for t in taus]
        )
    else:
        costs = np.array([0.5 * float(np.sum(residual**2))])
    jac[:, :, :k] /= scale[None, None, :]
    names = list(problem.theta_names)
    values = list(theta)
    if estimate_tau:
        jac[:, :, k] /= tau  # d/d tau = d/d ln tau / tau
        names.append("tau")
        values.append(tau)
    if estimate_factor:
        names.append("thrust_model_factor")
        values.append(factor)
    _check_resolved(names, values, jac, problem.dt)
    covariance, lags, white = _sandwich(jac, residual, problem.fit_segments, problem.window)
    starts = dict(zip(problem.theta_names, problem.start()))
    starts["tau"] = tau0
    starts["thrust_model_factor"] = factor0
    n_fit = len(residual)
    estimates = {
        n: Estimate(
            n,
            float(v),
            float(math.sqrt(covariance[i, i])),
            UNITS[PER_ROTOR.sub(r"\1", n)],
            float(starts[n]),
            effective_samples=float(n_fit * white[i, i] / covariance[i, i]) if covariance[i, i] > 0 else math.inf,
        )
        for i, (n, v) in enumerate(zip(names, values))
    }
    if s.inertia_ratio is not None:
        iz = problem.names.index("Iz")
        grad = np.zeros(len(names))
        for axis in ("Ix", "Iy"):
            if axis in names:
                grad[names.index(axis)] = s.inertia_ratio / 2
        value = float(problem.p_of(np.array(values[: len(problem.theta_names)]))[iz])
        estimates["Iz"] = Estimate(
            "Iz", value, float(math.sqrt(grad @ covariance @ grad)), UNITS["Iz"], problem.p0[iz], True
        )
    _check_fraction(estimates)
    _check_identified(estimates, problem, covariance, names)
    scaled = jac.reshape(-1, len(names)) * np.array([abs(v) if v else 1.0 for v in values])
    sv = np.linalg.svd(scaled, compute_uv=False)
    raw = problem.measured
    channels = channel_fits(raw, predicted, CHANNELS, CHANNEL_UNITS)
    scan = (taus, costs)
    return Identification(
        estimates=estimates,
        names=tuple(names),
        covariance=covariance,
        channels=channels,
        lags=lags,
        tau_scan=scan,
        measured=raw,
        predicted=predicted,
        t=problem.t[problem.fit],
        condition_number=float(sv[0] / sv[-1]),
        params=problem.params,
        settings=s,
        notes=list(problem.notes),
        normalized=problem.normalized,
    )


def channel_fits(measured: np.ndarray, predicted: np.ndarray, names, units) -> tuple[ChannelFit, ...]:
    """RMSE and R^2 of each channel (the columns of (n, c) arrays), in ``names`` and ``units``."""
    out = []
    for c, (name, unit) in enumerate(zip(names, units, strict=True)):
        error = measured[:, c] - predicted[:, c]
        spread = max(float(np.sum((measured[:, c] - measured[:, c].mean()) ** 2)), 1e-300)
        out.append(
            ChannelFit(
                name, unit, float(np.sqrt(np.mean(error**2))), float(1 - np.sum(error**2) / spread), len(measured)
            )
        )
    return tuple(out)


def _check_fraction(estimates) -> None:
    """Refuse a thrust model factor outside [0, 1], PX4's range, in one line."""
    e = estimates.get("thrust_model_factor")
    if e is not None and not 0.0 <= e.value <= 1.0:
        bound = "1" if e.value > 1 else "0"
        raise QuadgenError(
            f"thrust_model_factor = {e.value:.4g} +- {e.se:.2g}: outside [0, 1], the range of PX4's thrust model "
            f"f u^2 + (1 - f) u; the log's thrust is not of that form, or f is {bound} within its error: leave "
            f"thrust_model_factor out of --estimate (and set [motor] thrust_model_factor = {bound})"
        )


def _scale_zero_starts(names, theta0, d: np.ndarray, sigma: np.ndarray, scale: np.ndarray) -> None:
    """An [aero] coefficient that starts from 0 (the file gives another one) has no magnitude of
    its own to scale by: scale it so that its weighted Jacobian column has the median norm of the
    others' (in place), so that the iteration's tolerances mean the same for it."""
    zero = [j for j, n in enumerate(names) if n in AERO and theta0[j] == 0]
    if not zero:
        return
    norms = np.linalg.norm((d / sigma[None, :, None]).reshape(-1, len(scale)), axis=0)
    others = [norms[j] * scale[j] for j in range(len(scale)) if j not in zero and names[j] not in BIASES]
    reference = float(np.median(others)) if others and np.median(others) > 0 else 1.0
    for j in zero:
        if norms[j] > 0 and np.isfinite(norms[j]):
            scale[j] = reference / norms[j]


def _check_resolved(names, values, jac: np.ndarray, dt: float) -> None:
    """Refuse, in one line, a fit whose covariance does not exist: tau driven below a tenth of the
    sample interval (a lag the log's rate cannot resolve: its column of the Jacobian vanishes),
    or estimates whose Jacobian columns are dependent (rank below their number)."""
    if "tau" in names:
        tau = values[names.index("tau")]
        if tau < 0.1 * dt:
            raise QuadgenError(
                f"tau: the fit drives the rotor lag to {tau:.3g} s, far below the log's sample interval "
                f"{dt:.3g} s, which cannot resolve it; give a measured lag instead (--estimate "
                f"{','.join(n for n in names if n != 'tau' and n not in BIASES)} --tau SECONDS) or a log sampled "
                "faster than the lag"
            )
    flat = jac.reshape(-1, len(names))
    if not np.all(np.isfinite(flat)) or np.linalg.matrix_rank(flat) < len(names):
        raise QuadgenError(
            f"{', '.join(names)}: not identifiable together from this log (their effects on the measurements are "
            "linearly dependent); estimate fewer, or give the others in the file"
        )


def _channel_sigma(residual: np.ndarray) -> np.ndarray:
    """Each channel's residual standard deviation, with a floor so that a channel the model
    fits exactly (none does on data) cannot divide by zero."""
    sd = residual.std(axis=0)
    return np.maximum(sd, 1e-12 * max(float(sd.max()), 1e-300))


def _sandwich(jac: np.ndarray, residual: np.ndarray, segments, window: int) -> tuple[np.ndarray, int, np.ndarray]:
    """Cov = H^-1 G H^-1: H = sum J^T J, G = sum_c sum_|k|<=K w_k gamma_c(k) sum_i J_c,i J_c,i+k^T
    (within segments; gamma_c the residual autocovariance of channel c).

    The weights are flat, w_k = 1, over the filter's own reach (|k| < ``window``: there the
    Savitzky-Golay filters correlate the residuals exactly, with the negative lobes of a
    differentiator that a taper would cut and so overstate the variance), then fall linearly to
    0 at K = 2 window + L, L twice the largest lag at which a fitted channel's residual
    autocorrelation is still outside the 2 / sqrt(n) band (unmodelled dynamics).  Returns the
    covariance (G projected onto the positive semidefinite matrices, as flat-top kernels need),
    K, and the covariance were the residuals white, (J^T J)^-1 times the residuals' variance."""
    n, n_ch, k = jac.shape
    flat = jac.reshape(-1, k)
    h = flat.T @ flat
    max_lag = min(n // 10, window + 2000)
    band = 2.0 / math.sqrt(n)
    lags_needed = 1
    acf = []
    for c in range(n_ch):
        r = residual[:, c]
        full = _autocovariance(r, segments, max_lag)
        acf.append(full)
        if not np.any(jac[:, c, :]):  # a channel no estimate moves adds nothing to G
            continue
        a = full / full[0]
        first_inside = next((j for j in range(window, max_lag + 1) if abs(a[j]) < band), max_lag)
        lags_needed = max(lags_needed, first_inside - window)
    lag_k = min(2 * window + 2 * lags_needed, max_lag)
    lags = np.arange(lag_k + 1)
    w = np.clip((lag_k + 1 - lags) / (lag_k + 1 - window), 0.0, 1.0)  # flat to the window, then a taper
    g = np.zeros((k, k))
    for c in range(n_ch):
        gamma = acf[c][: lag_k + 1]
        kernel = np.concatenate([(w * gamma)[:0:-1], w * gamma])  # lags -K..K, symmetric
        jc = jac[:, c, :]
        for start, stop in segments:
            seg = jc[start:stop]
            # (Gamma J)_i = sum_k w_k gamma(k) J_i+k, within the segment
            smoothed = (
                signal.fftconvolve(seg, kernel[:, None], mode="same", axes=0)
                if len(seg) >= len(kernel)
                else _direct(seg, kernel)
            )
            g += seg.T @ smoothed
    # a flat-top kernel's G may have small negative eigenvalues: project onto the PSD matrices
    values, vectors = np.linalg.eigh(0.5 * (g + g.T))
    g = (vectors * np.maximum(values, 0.0)) @ vectors.T
    h_inv = np.linalg.inv(h)
    return h_inv @ g @ h_inv, lag_k, h_inv * float(np.mean(residual**2))


def _direct(seg: np.ndarray, kernel: np.ndarray) -> np.ndarray:
    """The convolution of a segment shorter than the kernel, centred (as fftconvolve "same")."""
    half = len(kernel) // 2
    out = np.zeros_like(seg)
    for i in range(len(seg)):
        lo, hi = max(0, i - half), min(len(seg), i + half + 1)
        out[i] = kernel[lo - i + half : hi - i + half] @ seg[lo:hi]
    return out


def _autocovariance(r: np.ndarray, segments, max_lag: int) -> np.ndarray:
    """gamma(k) = sum_i r_i r_i+k / n within segments, k = 0..max_lag (by FFT per segment)."""
    out = np.zeros(max_lag + 1)
    n = len(r)
    for start, stop in segments:
        seg = r[start:stop]
        m = len(seg)
        size = 1 << (2 * m - 1).bit_length()
        spec = np.fft.rfft(seg, size)
        ac = np.fft.irfft(spec * np.conj(spec), size)[: min(max_lag + 1, m)]
        out[: len(ac)] += ac
    return out / n


def _check_excitation(names, d: np.ndarray, sigma: np.ndarray, scale: np.ndarray) -> None:
    """Refuse coefficients the log does not move (a column of the weighted, scaled Jacobian
    ``d`` (n, 6, k) at the start that is zero against the others), naming what would excite them."""
    jac = (d / sigma[None, :, None]).reshape(-1, len(scale)) * scale
    norms = np.linalg.norm(jac - jac.mean(axis=0), axis=0)
    for j, name in enumerate(names):
        if name in BIASES:
            continue
        if norms[j] <= 1e-6 * max(norms.max(), 1e-300) or not np.isfinite(norms[j]):
            raise QuadgenError(f"the log does not excite {name}: its fit needs {_excited_by(name)}")


def _check_identified(estimates, problem, covariance, names) -> None:
    """Refuse estimates whose standard error is above half the estimate, or for a fraction in
    [0, 1] (:data:`FRACTIONS`, where 0 is a value like any other) above half its range."""
    bad = [
        e
        for e in estimates.values()
        if e.name not in BIASES
        and not e.derived
        and (not np.isfinite(e.se) or e.se > NOT_IDENTIFIABLE_REL_SE * (1.0 if e.name in FRACTIONS else abs(e.value)))
    ]
    if bad:
        shown = "; ".join(f"{e.name} = {e.value:.4g} +- {e.se:.2g} {e.unit} (needs {_excited_by(e.name)})" for e in bad)
        raise QuadgenError(
            f"not identifiable from this log (standard error above {NOT_IDENTIFIABLE_REL_SE:.0%} of the estimate, of "
            "the range [0, 1] for a fraction): "
            f"{shown}; leave it out of --estimate or fly what it needs"
        )


def replay(params: Parameters, selections: list, settings: Settings) -> tuple[dict[str, float], int]:
    """RMSE of each channel of the file's own model (nothing fitted, its tau) on ``selections``:
    how well the vehicle ``params`` predicts the IMU of a held-out window."""
    fixed = Settings(
        estimate=(),
        full_speed=settings.full_speed,
        accel_bias=False,
        filter_window=settings.filter_window,
        filter_order=settings.filter_order,
    )
    problem = Problem(params, selections, fixed)
    residual = problem.measured - problem.predict(problem.start(), params["tau"], params["thrust_model_factor"])
    return {c: float(np.sqrt(np.mean(residual[:, i] ** 2))) for i, c in enumerate(CHANNELS)}, len(residual)


def replay_comparison(base: Parameters, identified: Parameters, selections: list, settings: Settings) -> dict:
    """The held-out RMSE per channel of the base file's model and of the identified file's."""
    before, n = replay(base, selections, settings)
    after, _ = replay(identified, selections, settings)
    return {"samples": n, "base": before, "identified": after}
