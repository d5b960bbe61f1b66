"""A flip through +-90 degrees of pitch: where the three rotational formulations part.

The manoeuvre is a prescribed bang-bang body torque, flown with wrench inputs (thrust U1 [N],
body moments U2..U4 [N m], docs/conventions.md "Input modes"), whatever the parameter file's
input mode: a torque profile is a wrench, and the study compares the rotational
formulations, not the actuators.  The file's vehicle and frame are kept; the rotor speeds the
wrench needs (inverted mixer) are checked to be real and reported against Omega_max(V_nom).

**The torque profile.** About a horizontal body axis n = (sin beta, cos beta, 0) (beta = 0: the
pitch axis y_B; beta = 45 deg: the diagonal through rotors 1 and 3 of the 'x' frame), the
moment +M n for t1 = T/2, then -M n for t1, with the thrust U1 held constant (default m g).
With I_n = n' I n = Ix sin^2 beta + Iy cos^2 beta [kg m^2] and a = M / I_n [rad/s^2]::

    alpha(t) = a t^2 / 2                    0 <= t <= t1
             = 2 pi - a (T - t)^2 / 2       t1 <= t <= T,     M = 2 pi I_n / t1^2

so the rotation angle reaches 360 deg at T with zero rate: a full flip.

**Closed form.** When n is a principal axis (beta = 0 or 90 deg, or any beta when Ix = Iy, as
in the paper's Table I) omega = alpha_dot n gives omega x I omega = 0, so Euler's equations
I omega_dot = tau - omega x I omega (docs/conventions.md "The rotational formulations")
leave the body turning about the fixed axis n: q(t) = (cos(alpha/2), sin(alpha/2) n), which
ends at q = -1, the identity rotation.  The rotors' gyroscopic torque -omega x (J_rot Omega_r
z_B) is not in it: the unequal rotor speeds of the wrench give Omega_r != 0 and a small torque
about the axis n x z_B; on the paper's vehicle (J_rot = 2.82e-7 kg m^2) it moves the end
attitude by a fraction of a degree.  With J_rot = 0 the quaternion form must follow the closed
form to its RK4 error (tests/test_flip.py).

**Comparing attitudes.** Euler angles wrap and are not unique near theta = +-90 deg, so two
attitudes are compared by the angle of R_a^T R_b [rad], the rotation that takes one to the other
(scipy's ``Rotation.magnitude``).

**The exact Euler form at the singularity.** Its Euler-angle accelerations are
eta_ddot = W^-1 (omega_dot - W_dot eta_dot), and det W(phi, theta) = cos theta: at theta = +-90
deg W loses rank and roll and yaw are no longer separately defined.  A fixed-step RK4 run is
stopped (cut: nothing after it is reported) at the first sample k where

* a state is not finite, or
* the singular set is within one step: |cos theta_k| <= h |omega_k|.  Along any motion
  |d(cos theta)/dt| <= |theta_dot| <= |omega| (theta_dot = q cos phi - r sin phi), so above this
  bound no RK4 stage of the next step reaches theta = +-90 deg (to first order in h: |omega| is
  taken at the sample, not over the step); at or below it a stage may
  land on or across the pole of W^-1, where the step's error bound (a smooth right-hand side
  over the step) no longer holds.  The bound has no tuning constant: it is the step h [s] and
  the body rate |omega| = |W eta_dot| [rad/s] of the state, or
* cos theta changes sign within the next step (the step crossed the singular set).

The last test matters: with exactly zero roll and yaw (J_rot = 0) the singular terms are
0 / cos theta and the exact form passes 90 deg without a visible blow-up, although its
representation is singular there.  On the file's vehicle the gyroscopic roll gives sin(phi) /
cos(theta) terms and the unchecked run ends in NaN.  The report names the time, the pitch, cos
theta = det W and the condition number of W at the last trusted sample.

**The paper form** takes the Euler-angle rates for the body rates (eqs. 12-14): with Ix = Iy it
integrates phi_ddot = tau_x / Ix, theta_ddot = tau_y / Iy, so it ends at
Ry(alpha cos beta) Rx(alpha sin beta) instead of the rotation about n.  In the pitch flip
(beta = 0) the two coincide and the paper form completes it; in the diagonal flip it drifts
away, by about alpha^2 sin(beta) cos(beta) / 2 at small angles (the commutator of the two
elementary rotations), growing with the angle.  The study reports that error against the
quaternion form as a function of alpha.

Integration: the model's CasADi RK4 ``step`` (:func:`quadgen.sims.simulate.simulate`,
``integrator="rk4"``) with the fixed step ``dt`` [s]; the quaternion form renormalises q after
every step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from quadgen.codegen.functions import attitude_function, build_functions
from quadgen.model.errors import QuadgenError
from quadgen.model.input_modes import WrenchMode
from quadgen.model.motor import steady_speed
from quadgen.model.parameters import ROTATIONS, WIND_KEYS
from quadgen.model.quadrotor import build_model
from quadgen.model.signals import SignalKind
from quadgen.sims import figures_io
from quadgen.sims.simulate import Segment, SimulationResult, simulate
from quadgen.sims.study_configs import FlipConfig

# Rotation angles [deg] at which the paper form's divergence is tabulated.
DIVERGENCE_ANGLES_DEG = (10.0, 45.0, 90.0, 180.0, 270.0, 360.0)


@dataclass(frozen=True)
class FlipProfile:
    """The bang-bang torque about the body axis n = (sin beta, cos beta, 0): +M n for
    ``half_time`` [s], then -M n; ``thrust`` [N] throughout."""

    name: str
    beta: float  # [rad]
    moment: float  # M [N m]
    half_time: float  # t1 [s]
    thrust: float  # [N]
    inertia: float  # I_n = n' I n [kg m^2]

    @property
    def axis(self) -> np.ndarray:
        return np.array([math.sin(self.beta), math.cos(self.beta), 0.0])

    @property
    def duration(self) -> float:
        return 2 * self.half_time

    @property
    def peak_rate(self) -> float:
        """alpha_dot at t1 [rad/s]."""
        return self.moment / self.inertia * self.half_time

    def angle(self, t) -> np.ndarray:
        """alpha(t) [rad] of the rigid body about n (module docstring)."""
        t = np.asarray(t, dtype=float)
        a, t1, T = self.moment / self.inertia, self.half_time, self.duration
        return np.where(t <= t1, 0.5 * a * t**2, 2 * math.pi - 0.5 * a * (T - t) ** 2)

    def rate(self, t) -> np.ndarray:
        """alpha_dot(t) [rad/s]."""
        t = np.asarray(t, dtype=float)
        a, t1, T = self.moment / self.inertia, self.half_time, self.duration
        return np.where(t <= t1, a * t, a * (T - t))

    def attitude(self, t) -> Rotation:
        """The closed form q(t) = (cos(alpha/2), sin(alpha/2) n) as rotations, one per time."""
        return Rotation.from_rotvec(self.angle(t)[:, None] * self.axis[None, :])

    def segments(self, model) -> list[Segment]:
        return [
            Segment(0.0, wrench_input(model, self.thrust, self.moment * self.axis)),
            Segment(self.half_time, wrench_input(model, self.thrust, -self.moment * self.axis)),
        ]


def wrench_input(model, thrust: float, moment) -> tuple[float, ...]:
    """Wrench inputs: total thrust [N] and the body moment vector [N m]."""
    u = [0.0] * model.nu
    u[model.input_index_of(SignalKind.THRUST)] = thrust
    for axis, value in zip("xyz", moment):
        u[model.input_index_of(SignalKind.MOMENT, axis=axis)] = float(value)
    return tuple(u)


@dataclass(frozen=True)
class Singularity:
    """Where the exact Euler form's run was stopped (module docstring)."""

    t: float  # [s] of the last trusted sample
    theta: float  # [rad] there
    cos_theta: float  # = det W(phi, theta)
    condition: float  # 2-norm condition number of W there
    body_rate: float  # |omega| [rad/s] there
    reason: str

    def as_dict(self) -> dict:
        return {
            "t": self.t,
            "theta_deg": math.degrees(self.theta),
            "cos_theta": self.cos_theta,
            "condition_W": self.condition,
            "body_rate_rad_s": self.body_rate,
            "reason": self.reason,
        }


@dataclass(frozen=True)
class FlipRun:
    """One formulation flying one profile; arrays per sample (cut at a singularity)."""

    rotation: str
    run: SimulationResult
    attitude: Rotation  # body to inertial, per sample
    euler: np.ndarray  # (n, 3) ZYX angles [rad] (the quaternion form's read off R(q))
    body_rate: np.ndarray  # (n, 3) omega [rad/s], body axes
    closed_form_error: np.ndarray  # angle of R_closed^T R [rad], per sample
    singularity: Singularity | None

    @property
    def completed(self) -> bool:
        return self.singularity is None

    @property
    def final_error(self) -> float:
        """Angle [rad] between the end attitude and the intended one (the identity)."""
        return float(self.attitude[-1].magnitude())


@dataclass(frozen=True)
class FlipManoeuvre:
    profile: FlipProfile
    runs: tuple[FlipRun, ...]  # in ROTATIONS order
    max_rotor_speed: float  # [rad/s], largest speed the wrench needs
    omega_max: float  # [rad/s], the steady speed at V_nom

    def by_rotation(self, rotation: str) -> FlipRun:
        return next(r for r in self.runs if r.rotation == rotation)

    def error_against(self, rotation: str, reference: str = "quaternion") -> np.ndarray:
        """Angle of R_reference^T R_rotation [rad] over the samples both runs have."""
        a, b = self.by_rotation(reference), self.by_rotation(rotation)
        n = min(len(a.run.t), len(b.run.t))
        return (a.attitude[:n].inv() * b.attitude[:n]).magnitude()

    def divergence(self, rotation: str = "paper") -> list[tuple[float, float]]:
        """(alpha [deg], error against the quaternion form [deg]) at DIVERGENCE_ANGLES_DEG, each at
        the sample whose closed-form alpha is nearest."""
        t = self.by_rotation("quaternion").run.t
        alpha = np.degrees(self.profile.angle(t))
        err = np.degrees(self.error_against(rotation))
        rows = []
        for target in DIVERGENCE_ANGLES_DEG:
            k = int(np.argmin(np.abs(alpha - target)))
            if k < len(err):
                rows.append((float(alpha[k]), float(err[k])))
        return rows


@dataclass(frozen=True)
class FlipResult:
    config: FlipConfig
    manoeuvres: tuple[FlipManoeuvre, ...]
    notes: tuple[str, ...]  # what the study changed in the parameter file, and why

    def as_dict(self) -> dict:
        out = {"flip_time": self.config.flip_time, "dt": self.config.dt, "notes": list(self.notes), "manoeuvres": []}
        for m in self.manoeuvres:
            p = m.profile
            runs = []
            for r in m.runs:
                runs.append(
                    {
                        "rotation": r.rotation,
                        "completed": r.completed,
                        "t_end": float(r.run.t[-1]),
                        "final_attitude_error_deg": math.degrees(r.final_error) if r.completed else None,
                        "max_closed_form_error_deg": float(np.degrees(np.max(r.closed_form_error))),
                        "final_body_rate_rad_s": float(np.linalg.norm(r.body_rate[-1])) if r.completed else None,
                        "final_position_m": [float(r.run.state(n)[-1]) for n in ("x", "y", "z")],
                        "singularity": r.singularity.as_dict() if r.singularity else None,
                    }
                )
            out["manoeuvres"].append(
                {
                    "name": p.name,
                    "axis_deg": math.degrees(p.beta),
                    "moment_Nm": p.moment,
                    "thrust_N": p.thrust,
                    "duration_s": p.duration,
                    "peak_rate_rad_s": p.peak_rate,
                    "max_rotor_speed_rad_s": m.max_rotor_speed,
                    "omega_max_rad_s": m.omega_max,
                    "runs": runs,
                    "paper_divergence_deg": [list(row) for row in m.divergence()],
                }
            )
        return out


# --- the run ---------------------------------------------------------------------------------
def flip_parameters(params) -> tuple[object, tuple[str, ...]]:
    """The file's vehicle with wrench inputs and without [aero] terms; notes saying what changed."""
    notes = []
    if type(params.options.mode) is not WrenchMode:  # the 4-D wrench [T, tau] (not body_wrench)
        notes.append(
            f'inputs = "{params.options.inputs}" of the file replaced by wrench inputs (a torque '
            "profile is a wrench; the rotor speeds it needs are reported)"
        )
    if params.aero or any(params[k] != 0.0 for k in WIND_KEYS):
        notes.append(
            "[aero] coefficients and wind set to 0: the paper form has no aerodynamic terms, and the closed "
            "form is that of the rigid body in still air"
        )
    return params.without_aero(**WrenchMode().options()), tuple(notes)


def make_profile(params, name: str, beta_deg: float, flip_time: float, thrust: float | None) -> FlipProfile:
    beta = math.radians(beta_deg)
    n = np.array([math.sin(beta), math.cos(beta), 0.0])
    inertia = float(params["Ix"] * n[0] ** 2 + params["Iy"] * n[1] ** 2)
    t1 = flip_time / 2
    return FlipProfile(
        name, beta, 2 * math.pi * inertia / t1**2, t1, params["m"] * params["g"] if thrust is None else thrust, inertia
    )


def rotor_speed_squares(model, profile: FlipProfile) -> np.ndarray:
    """Omega_i^2 [(rad/s)^2] of the two halves of the profile, (2, 4), from the inverted mixer."""
    mixer = np.array(model.mixer.subs(model.parameter_values), dtype=float)
    wrenches = np.array([[profile.thrust, *(s * profile.moment * profile.axis)] for s in (1, -1)])
    return np.linalg.solve(mixer, wrenches.T).T


def check_realisable(model, profile: FlipProfile, config: FlipConfig) -> float:
    """The largest rotor speed [rad/s] of the profile; QuadgenError when a rotor would need a
    negative Omega^2 (thrust b Omega^2 cannot pull), naming the shortest realisable flip time."""
    squares = rotor_speed_squares(model, profile)
    if np.all(squares >= 0):
        return float(np.sqrt(squares.max()))
    mixer = np.array(model.mixer.subs(model.parameter_values), dtype=float)
    inv = np.linalg.inv(mixer)
    per_moment = np.abs(inv[:, 1:] @ profile.axis)  # d Omega_i^2 / dM
    base = inv[:, 0] * profile.thrust  # Omega_i^2 of the thrust alone
    moment_max = float(np.min(base[per_moment > 0] / per_moment[per_moment > 0]))
    if moment_max <= 0:
        raise QuadgenError(f"flip: thrust {profile.thrust:g} N gives no rotor thrust to pitch with")
    shortest = 2 * math.sqrt(2 * math.pi * profile.inertia / moment_max)
    rotor = int(np.argmin(squares.min(axis=0))) + 1
    raise QuadgenError(
        f"--flip-time {config.flip_time:g}: the {profile.name} flip needs {profile.moment:.4g} N m, "
        f"more than the rotors give at thrust {profile.thrust:.4g} N (rotor {rotor} would need a "
        f"negative thrust); the shortest flip at this thrust takes {shortest:.4g} s"
    )


def euler_rate_matrix(phi: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """W(phi, theta) per sample, (n, 3, 3), omega = W eta_dot (docs/conventions.md; numeric twin
    of :func:`quadgen.model.frames.euler_rate_matrix`)."""
    s, c, st, ct = np.sin(phi), np.cos(phi), np.sin(theta), np.cos(theta)
    one, zero = np.ones_like(phi), np.zeros_like(phi)
    return np.stack(
        [np.stack([one, zero, -st], -1), np.stack([zero, c, s * ct], -1), np.stack([zero, -s, c * ct], -1)], -2
    )


def _attitude_and_rates(fns, run: SimulationResult) -> tuple[Rotation, np.ndarray, np.ndarray]:
    """(R per sample, ZYX angles (n, 3) [rad], body rates (n, 3) [rad/s]) of a run, as the
    model's rotational form defines them (:func:`quadgen.codegen.functions.attitude_function`)."""
    n = len(run.t)
    matrices, euler, rates = attitude_function(fns.model).map(n)(run.x.T)
    # CasADi stacks the n 3 x 3 matrices side by side (column-major): sample k is columns 3k..3k+2.
    stacked = np.asarray(matrices).reshape(3, n, 3).transpose(1, 0, 2)
    return Rotation.from_matrix(stacked), np.asarray(euler).T, np.asarray(rates).T


def find_singularity(run: SimulationResult, h: float) -> tuple[int, str] | None:
    """(index of the last trusted sample, reason) of an exact-form run, or None (module docstring)."""
    theta = run.state("theta")
    eta_dot = np.column_stack([run.state(n) for n in ("phi_dot", "theta_dot", "psi_dot")])
    finite = np.all(np.isfinite(run.x), axis=1)
    with np.errstate(invalid="ignore", over="ignore"):
        omega = np.einsum("nij,nj->ni", euler_rate_matrix(run.state("phi"), theta), eta_dot)
        rate = np.linalg.norm(omega, axis=1)
        cos = np.cos(theta)
        near = np.abs(cos) <= h * rate
        crossed = np.zeros_like(near)
        crossed[:-1] = np.sign(cos[1:]) != np.sign(cos[:-1])
    for k in range(len(theta)):
        if not finite[k]:
            return max(k - 1, 0), "a state became non-finite"
        if near[k]:
            return k, (
                f"|cos theta| = {abs(cos[k]):.3g} <= h |omega| = "
                f"{h * rate[k]:.3g}, the singular set theta = +-90 deg is within one RK4 step"
            )
        if crossed[k]:
            return k, f"the next step crosses theta = {'+' if theta[k] > 0 else '-'}90 deg"
    return None


def _cut(run: SimulationResult, k: int) -> SimulationResult:
    return SimulationResult(
        run.t[: k + 1],
        run.x[: k + 1],
        run.u[: k + 1],
        run.state_names,
        run.input_names,
        run.integrator,
        run.events,
        None if run.euler is None else run.euler[: k + 1],
    )


def fly(fns, profile: FlipProfile, dt: float) -> FlipRun:
    """One formulation (``fns``) flying ``profile`` from level rest at the origin."""
    model = fns.model
    rotation = model.params.options.rotation
    x0 = model.with_attitude(np.zeros(model.nx), 0.0, 0.0, 0.0)
    with np.errstate(invalid="ignore", over="ignore"):
        run = simulate(fns, x0, profile.segments(model), profile.duration, integrator="rk4", dt=dt)
    found = find_singularity(run, dt) if model.form.inverts_euler_rates else None
    if found is not None:
        run = _cut(run, found[0])
    attitude, euler, rates = _attitude_and_rates(fns, run)
    singularity = None
    if found is not None:
        phi, theta = euler[-1, 0], euler[-1, 1]
        w = euler_rate_matrix(np.array([phi]), np.array([theta]))[0]
        singularity = Singularity(
            float(run.t[-1]),
            float(theta),
            math.cos(theta),
            float(np.linalg.cond(w)),
            float(np.linalg.norm(rates[-1])),
            found[1],
        )
    closed = (profile.attitude(run.t).inv() * attitude).magnitude()
    return FlipRun(rotation, run, attitude, euler, rates, closed, singularity)


MAX_STEPS = 1_000_000  # RK4 steps per run: --flip-time / dt beyond this is refused (minutes of work)


def run(config: FlipConfig, progress=lambda msg: None) -> FlipResult:
    if not -90.0 <= config.axis_deg <= 90.0:
        raise QuadgenError(
            f"--flip-axis {config.axis_deg:g}: must lie in [-90, 90] deg from y_B towards x_B "
            "(the axes beyond are these, reversed)"
        )
    if config.flip_time / config.dt > MAX_STEPS:
        raise QuadgenError(
            f"--flip-time {config.flip_time:g}: {config.flip_time / config.dt:.3g} RK4 steps of "
            f"{config.dt:g} s; at most {MAX_STEPS * config.dt:g} s"
        )
    params, notes = flip_parameters(config.params)
    profiles = [
        make_profile(params, "pitch", 0.0, config.flip_time, config.thrust),
        make_profile(params, "diagonal", config.axis_deg, config.flip_time, config.thrust),
    ]
    if params.J_rot > 0:
        notes = (
            *notes,
            f"J_rot = {params.J_rot:.3g} kg m^2: the rotors' gyroscopic torque, which the rigid-body "
            "closed form leaves out, acts where the wrench makes Omega_r != 0",
        )
    if params["Ix"] != params["Iy"] and math.sin(2 * math.radians(config.axis_deg)) != 0:
        notes = (
            *notes,
            f"Ix != Iy: the axis at {config.axis_deg:g} deg is not principal, so the diagonal flip "
            "does not keep a fixed axis and the closed form is not its motion",
        )
    functions = {r: build_functions(build_model(params.replace(rotation=r))) for r in ROTATIONS}
    omega_max = steady_speed(params, params["V_nom"])
    manoeuvres = []
    for profile in profiles:
        top = check_realisable(functions["paper"].model, profile, config)
        runs = []
        for rotation in ROTATIONS:
            progress(f"flip: {profile.name} flip, {rotation} form")
            runs.append(fly(functions[rotation], profile, config.dt))
        manoeuvres.append(FlipManoeuvre(profile, tuple(runs), top, omega_max))
    return FlipResult(config, tuple(manoeuvres), notes)


# --- report ----------------------------------------------------------------------------------
def summary_table(result: FlipResult) -> str:
    c = result.config
    lines = [
        f"Flip: bang-bang body torque, 360 deg in {c.flip_time:g} s about n = (sin beta, cos beta, 0); "
        f"RK4 step {c.dt:g} s; wrench inputs"
    ]
    lines += [f"  note: {n}" for n in result.notes]
    for m in result.manoeuvres:
        p = m.profile
        lines.append(
            f"  {p.name} flip, beta = {math.degrees(p.beta):g} deg: M = {p.moment:.4g} N m, thrust "
            f"{p.thrust:.4g} N, peak rate {math.degrees(p.peak_rate):.4g} deg/s; rotor speeds up to "
            f"{m.max_rotor_speed:.4g} rad/s (Omega_max at V_nom {m.omega_max:.4g} rad/s"
            + (", EXCEEDED" if m.max_rotor_speed > m.omega_max else "")
            + ")"
        )
        for r in m.runs:
            worst = math.degrees(float(np.max(r.closed_form_error)))
            if r.completed:
                lines.append(
                    f"    {r.rotation:<10} completed: end attitude {math.degrees(r.final_error):.3g} deg from "
                    f"level, |omega| {np.linalg.norm(r.body_rate[-1]):.3g} rad/s; largest deviation from the "
                    f"rigid-body closed form {worst:.3g} deg"
                )
            else:
                s = r.singularity
                lines.append(
                    f"    {r.rotation:<10} STOPPED at t = {s.t:.4f} s, "
                    f"theta = {math.degrees(s.theta):.4f} deg "
                    f"(cos theta = det W = {s.cos_theta:.3g}, cond W = {s.condition:.3g}): {s.reason}; "
                    f"deviation from the closed form until then {worst:.3g} deg"
                )
        rows = m.divergence()
        if rows:
            lines.append(
                "    paper form against the quaternion form: "
                + ", ".join(f"{e:.3g} deg at alpha = {a:.0f}" for a, e in rows)
            )
    return "\n".join(lines)


def plot(result: FlipResult, folder) -> list[str]:
    cols = len(result.manoeuvres)
    styles = {"paper": "-", "exact": "--", "quaternion": ":"}

    def titled(m):
        return f"{m.profile.name} flip, beta = {math.degrees(m.profile.beta):g} deg"

    fig, ax = figures_io.new_figure(3, cols, width=12.0, title="Flip: attitude of the three formulations")
    for j, m in enumerate(result.manoeuvres):
        for r in m.runs:
            for i, name in enumerate(("phi", "theta", "psi")):
                ax[0][j].plot(
                    r.run.t, np.degrees(r.euler[:, i]), styles[r.rotation], color=f"C{i}", label=f"{name}, {r.rotation}"
                )
            ax[1][j].semilogy(
                r.run.t, np.maximum(np.degrees(r.closed_form_error), 1e-14), styles[r.rotation], label=r.rotation
            )
            if r.singularity:
                for row in (0, 1):
                    ax[row][j].axvline(r.singularity.t, color="r", linewidth=0.8)
                ax[0][j].plot(
                    [],
                    [],
                    "r-",
                    linewidth=0.8,
                    label=f"exact form stopped, theta = {math.degrees(r.singularity.theta):.2f} deg",
                )
        figures_io.label(ax[0][j], "time [s]", "ZYX angle [deg]", titled(m), legend=False)
        ax[0][j].legend(fontsize="x-small", ncol=2)
        figures_io.label(
            ax[1][j], "time [s]", "attitude error [deg]", "angle of R_closed^T R (closed form: rotation about n)"
        )
        t = m.by_rotation("quaternion").run.t
        alpha = np.degrees(m.profile.angle(t))
        for rotation in ("paper", "exact"):
            err = np.degrees(m.error_against(rotation))
            ax[2][j].plot(alpha[: len(err)], err, styles[rotation], label=f"{rotation} form")
        figures_io.label(
            ax[2][j], "rotation angle alpha [deg]", "error vs quaternion [deg]", "angle of R_quaternion^T R"
        )
    paths = [figures_io.save(fig, folder, "flip_attitude")]

    fig, ax = figures_io.new_figure(3, cols, width=12.0, title="Flip: body rates omega = W(phi, theta) eta_dot")
    for j, m in enumerate(result.manoeuvres):
        t = m.by_rotation("quaternion").run.t
        reference = m.profile.rate(t)[:, None] * m.profile.axis[None, :]
        for i, axis in enumerate("xyz"):
            for r in m.runs:
                ax[i][j].plot(r.run.t, r.body_rate[:, i], styles[r.rotation], label=f"{r.rotation}")
            ax[i][j].plot(t, reference[:, i], "k", linewidth=0.6, label="closed form alpha_dot n")
            figures_io.label(ax[i][j], "time [s]", f"omega_{axis} [rad/s]", titled(m) if i == 0 else "")
    paths.append(figures_io.save(fig, folder, "flip_rates"))

    fig, ax = figures_io.new_figure(2, cols, width=12.0, title="Flip: path (thrust held constant)")
    for j, m in enumerate(result.manoeuvres):
        for r in m.runs:
            ax[0][j].plot(r.run.state("x"), r.run.state("z"), styles[r.rotation], label=r.rotation)
            ax[1][j].plot(r.run.state("y"), r.run.state("z"), styles[r.rotation], label=r.rotation)
        figures_io.label(ax[0][j], "x [m]", "z [m]", titled(m))
        figures_io.label(ax[1][j], "y [m]", "z [m]")
    paths.append(figures_io.save(fig, folder, "flip_path"))
    return paths
