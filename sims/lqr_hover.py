"""LQR hover: a discrete LQR from the zero-order-hold A, B, closed on the nonlinear model
through the generated C.

The gain comes from scipy's discrete Riccati solver, u = u* - K e, e = x (-) x* the error state
of the linearisation (x - x* in the Euler forms; position, velocity, the rotation vector
delta and the body rates in the quaternion form), evaluated every
control period; between updates the compiled ``P_simulate`` integrates the nonlinear model in
equal RK4 steps within the model's stability limit (:func:`integration_step`); the loop is
:func:`quadgen.sims.closed_loop.run_closed_loop`'s.  The vehicle starts tilted and displaced.  A second run clips
the inputs to the actuator limits: rotor speeds in [0, Omega_max(V_nom)], or voltages in
[0, V_nom].  Wrench inputs are flown as rotor speeds, whose limits are physical.

From a large enough upset (e.g. 30 deg roll and a 3 m offset) the unclipped law commands
negative rotor speeds; since thrust is b Omega^2 the sign of the command is lost and that run
diverges, while the clipped run recovers.  A diverging run ends at the first non-finite state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

from quadgen.codegen.compiled import compile_functions
from quadgen.codegen.functions import build_functions, euler_function
from quadgen.codegen.linearize import error_states, state_error_function
from quadgen.codegen.trim import solve_hover
from quadgen.model.errors import QuadgenError
from quadgen.model.parameters import Parameters
from quadgen.model.quadrotor import build_model
from quadgen.model.signals import SignalKind
from quadgen.sims import figures_io
from quadgen.sims.closed_loop import ClippedLqr, run_closed_loop
from quadgen.sims.progress import bar as progress_bar
from quadgen.sims.study_configs import LqrConfig


@dataclass(frozen=True)
class LqrRun:
    label: str
    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    saturated_steps: int
    diverged_at: float | None = None  # [s] of the first non-finite state, if there was one
    error: np.ndarray | None = None  # (len(t), ne) the error state x (-) x* (x - x* in the Euler forms)
    euler: np.ndarray | None = None  # (len(t), 3) ZYX angles phi, theta, psi [rad], in every form
    # u holds the input of every control period that was flown, the last one included when the
    # run diverged (then len(u) == len(t)); x holds the finite states.


@dataclass(frozen=True)
class LqrResult:
    config: LqrConfig
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    input_unit: str  # of every input: "rad/s" or "V"
    step: float  # [s] RK4 step of the simulation
    x_trim: np.ndarray
    u_trim: np.ndarray
    K: np.ndarray
    closed_loop_eigenvalues: np.ndarray  # of Ad - Bd K
    u_min: np.ndarray
    u_max: np.ndarray
    runs: tuple[LqrRun, ...] = field(default=())
    positions: tuple[int, ...] = ()  # indices of the position states x, y, z (for the figure)
    error_names: tuple[str, ...] = ()  # the entries of the error state K acts on (the columns of K)
    trim_euler: tuple[float, float, float] = (0.0, 0.0, 0.0)  # [rad] ZYX angles of the trim
    live_inputs: tuple[int, ...] | None = None  # the inputs not held at 0 by --failed-rotor (None: all)

    def flown_inputs(self, run: LqrRun) -> np.ndarray:
        """The run's inputs of the rotors that work (a failed rotor's, held at 0, left out)."""
        return run.u if self.live_inputs is None else run.u[:, list(self.live_inputs)]

    def final_error(self, run: LqrRun) -> float | None:
        """max |x (-) x*| (the error state) at the end of the run; None if it diverged."""
        if run.diverged_at is not None:
            return None
        return float(np.max(np.abs(run.error[-1])))

    def as_dict(self) -> dict:
        return {
            "velocity_m_s": list(self.config.velocity),
            "trim_euler_deg": [math.degrees(a) for a in self.trim_euler],
            "state_names": list(self.state_names),
            "error_names": list(self.error_names),
            "input_names": list(self.input_names),
            "K": self.K.tolist(),
            "spectral_radius": float(np.max(np.abs(self.closed_loop_eigenvalues))),
            "u_min": self.u_min.tolist(),
            "u_max": self.u_max.tolist(),
            "runs": [
                {
                    "label": r.label,
                    "final_max_error": self.final_error(r),
                    "saturated_steps": r.saturated_steps,
                    "diverged_at": r.diverged_at,
                    "peak_input": float(np.max(self.flown_inputs(r))),
                    "lowest_input": float(np.min(self.flown_inputs(r))),
                }
                for r in self.runs
            ],
        }


def _flight_params(params: Parameters) -> Parameters:
    """The set flown: inputs with box limits (wrench inputs flown as rotor speeds), in double."""
    return params.replace(**params.options.mode.with_box_limits().options(), real="double")


def no_lqr_reason(lin, trim, failed_rotors=()) -> str | None:
    """Why no LQR can be designed about ``trim`` (its linearisation ``lin`` cannot be stabilised:
    :func:`~quadgen.codegen.linearize.not_stabilizable_reason`), naming the rotors other than
    ``failed_rotors`` that the trim stops; or None.  The tilted hexa without rotor 1 stops rotor 4,
    whose column of B is then 0, and its attitude has two modes at 0 that no rotor reaches."""
    from quadgen.codegen.linearize import not_stabilizable_reason

    why = not_stabilizable_reason(lin.A, lin.B)
    if why is None:
        return None
    stopped = [r.index for r in trim.rotors if r.index not in failed_rotors and r.speed == 0.0]
    if stopped:
        why += (
            f"; the trim stops rotor{'s' if len(stopped) > 1 else ''} {', '.join(map(str, stopped))}, and a "
            "stopped rotor has no linear effect (its column of B is 2 b Omega = 0)"
        )
    return why


def require_lqr(lin, trim, source: str, failed_rotors=()) -> None:
    """Refuse, in one line, an LQR about ``trim`` that no feedback can stabilise (:func:`no_lqr_reason`):
    every study that designs one calls it first (lqr, failure, mpc, the Monte Carlo, the gym)."""
    why = no_lqr_reason(lin, trim, failed_rotors)
    if why is not None:
        raise QuadgenError(f"{source}: no LQR about this trim: {why}")


def design(A_d: np.ndarray, B_d: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Discrete LQR gain K = (R + B'PB)^-1 B'PA, P from the discrete algebraic Riccati equation."""
    P = scipy.linalg.solve_discrete_are(A_d, B_d, Q, R)
    return np.linalg.solve(R + B_d.T @ P @ B_d, B_d.T @ P @ A_d)


def weights(model, config: LqrConfig) -> tuple[np.ndarray, np.ndarray]:
    """(Q, R) of the LQR on the error state (:func:`quadgen.codegen.linearize.error_states`):
    diagonal, per entry and input unit squared, from the config's weights.

    Positions and attitude (the Euler angles, or the rotation vector delta of the quaternion form)
    get ``position_weight`` and ``angle_weight``, the velocities and rates ``velocity_weight``;
    motor speeds and currents (1e-6) are regulated only through the body states.  A normalised
    motor command u weighs as the rotor speed Omega_full u it asks for at f = 1 (``input_weight``
    times Omega_full^2), so that the same vehicle gets the same law whether its inputs are speed
    commands or motor commands.
    """
    weight_of = {
        SignalKind.POSITION: config.position_weight,
        SignalKind.ANGLE: config.angle_weight,
        SignalKind.VELOCITY: config.velocity_weight,
        SignalKind.ANGLE_RATE: config.velocity_weight,
        SignalKind.BODY_RATE: config.velocity_weight,
    }
    kinds = [SignalKind.ANGLE if i is None else model.states[i].kind for _, _, i in error_states(model)]
    w = np.array([weight_of.get(kind, 1e-6) for kind in kinds])
    unit = [model.params["full_speed"] if s.kind is SignalKind.MOTOR_COMMAND else 1.0 for s in model.inputs]
    return np.diag(w), config.input_weight * np.diag(np.square(unit))


def actuator_limits(params: Parameters, model) -> tuple[np.ndarray, np.ndarray]:
    """(u_min, u_max) of the mode: rotor speeds in [0, Omega_max(V_nom)] [rad/s], or voltages in
    [0, V_nom] [V] (:meth:`quadgen.model.input_modes.InputMode.actuator_limits`)."""
    limits = model.mode.actuator_limits(params)
    return np.array(limits.u_min), np.array(limits.u_max)


def integration_step(config: LqrConfig, max_stable_dt: float, flag: str = "--dt") -> tuple[float, int]:
    """(RK4 step [s], steps per control period) for ``config``.

    A step (``flag``, the option that set it) beyond the model's largest stable RK4 step, or
    longer than the control period that the steps divide, is refused: the run would not use it.
    The default is half of the stable step, rounded down to one significant digit: the limit
    holds at hover, and the motor poles are faster at higher rotor speeds (1/tau grows with
    2 d Omega / J_rot).  The control period is split into equal steps no longer than that.
    """
    if config.dt is not None and config.dt > max_stable_dt:
        raise QuadgenError(
            f"{flag} {config.dt:g} s: beyond this model's largest stable RK4 step at hover, "
            f"{max_stable_dt:.4g} s; choose {flag} <= {max_stable_dt:.4g}"
        )
    if config.dt is not None and config.dt > config.control_period * (1 + 1e-12):
        raise QuadgenError(
            f"{flag} {config.dt:g} s: longer than the control period {config.control_period:g} s, which the "
            f"RK4 steps divide; choose {flag} <= {config.control_period:g}"
        )
    if config.dt is not None:
        dt = config.dt
    elif math.isfinite(max_stable_dt):
        half = 0.5 * max_stable_dt
        dt = math.floor(half / 10 ** math.floor(math.log10(half))) * 10 ** math.floor(math.log10(half))
    else:
        dt = config.control_period
    n_sub = max(1, math.ceil(config.control_period / dt * (1 - 1e-12)))
    return config.control_period / n_sub, n_sub


def run(config: LqrConfig, progress=lambda msg: None) -> LqrResult:
    from quadgen.codegen.linearize import linearize

    params = _flight_params(config.params)
    fns = build_functions(build_model(params))
    model = fns.model
    velocity = np.array(config.velocity, dtype=float)
    failed = tuple(config.failed_rotor)
    # hover, or the steady flight at that velocity; at a held attitude, without the failed rotors
    trim = solve_hover(fns, velocity=tuple(velocity), attitude=config.held_attitude, failed_rotors=failed)
    dead = [k for k, s in enumerate(model.inputs) if s.rotor in failed]  # held at 0 in flight
    lin = linearize(fns, trim, dt=config.control_period)
    require_lqr(lin, trim, params.source, failed)
    step, n_sub = integration_step(config, lin.max_stable_dt)
    positions = list(model.state_indices(SignalKind.POSITION))

    def reference(t: np.ndarray) -> np.ndarray:
        """x*(t) (rows): the trim with its positions moved by v t [m] (the steady flight's own path)."""
        refs = np.tile(trim.x, (len(t), 1))
        refs[:, positions] += np.outer(t, velocity)
        return refs

    progress("lqr: generating and compiling the C model")
    cmodel = compile_functions(fns, trim, lin)
    Q, R = weights(model, config)
    K = design(lin.Ad, lin.Bd, Q, R)
    eig = np.linalg.eigvals(lin.Ad - lin.Bd @ K)

    u_min, u_max = actuator_limits(params, model)
    error, euler = state_error_function(model), euler_function(model)
    phi, theta, psi = np.array(euler(trim.x)).ravel()  # the trim's attitude; the upset is relative to it
    x0 = model.with_attitude(trim.x, phi + math.radians(config.roll_deg), theta + math.radians(config.pitch_deg), psi)
    for axis, off in zip("xyz", config.offset):
        x0[model.state_index_of(SignalKind.POSITION, axis=axis)] += off
    law = ClippedLqr(K, trim.x, trim.u, u_min, u_max, error)
    runs = []
    for label, clip in (("unsaturated", False), ("saturated at the actuator limits", True)):
        progress(f"lqr: closed loop, {label}")
        periods = int(round(config.duration / config.control_period))
        with progress_bar(progress, periods, f"lqr, {label}", "periods") as advance:
            flown = run_closed_loop(
                cmodel,
                law,
                x0,
                periods,
                n_sub,
                step,
                reference=lambda k: reference(np.array([k * config.control_period]))[0],
                clip=clip,
                dead=dead,
                on_period=lambda k: advance(),
            )
        xs, us, saturated = flown.states, flown.inputs, flown.saturated
        diverged = None
        if flown.nonfinite is not None:  # the C stopped at the first non-finite state
            k, sub = flown.nonfinite
            diverged = k * config.control_period + (sub + 1) * step
        t = np.arange(len(xs)) * config.control_period
        runs.append(
            LqrRun(
                label,
                t,
                xs,
                us,
                saturated,
                diverged,
                np.array(error.map(len(xs))(xs.T, reference(t).T)).T,
                np.array(euler.map(len(xs))(xs.T)).T,
            )
        )
    return LqrResult(
        config,
        model.state_names,
        model.input_names,
        model.inputs[0].unit,
        step,
        trim.x,
        trim.u,
        K,
        eig,
        u_min,
        u_max,
        tuple(runs),
        model.state_indices(SignalKind.POSITION),
        lin.state_names,
        tuple(float(a) for a in euler(trim.x).full().ravel()),
        tuple(k for k in range(model.nu) if k not in dead) if dead else None,
    )


def limits_text(u_min: np.ndarray, u_max: np.ndarray, unit: str) -> str:
    """The inputs' box, "[0, 491.4] rad/s", with each bound's range where the inputs differ (rotors
    with their own propellers have their own top speeds): "[0, 491.4 to 551.5] rad/s"."""
    from quadgen.codegen.build import span_text

    return f"[{span_text(u_min, '.4g')}, {span_text(u_max, '.4g')}] {unit}"


def _divergence_reason(result: LqrResult, run: LqrRun) -> str:
    """Why a run diverged, in the inputs' own quantity and unit."""
    flown = result.flown_inputs(run)
    u, lo, hi = result.input_unit, float(np.min(flown)), float(np.max(flown))
    effect = _flight_params(result.config.params).options.mode.negative_input_effect()
    if lo < 0 and effect is not None:
        return f"the law asked for {lo:.4g} {u}; {effect}"
    return f"inputs in [{lo:.4g}, {hi:.4g}] {u}, far beyond the actuator limits {limits_text(result.u_min, result.u_max, u)}"


def summary_table(result: LqrResult) -> str:
    d = result.as_dict()
    c = result.config
    unit = result.input_unit
    where = (
        "hover"
        if not any(c.velocity)
        else (
            "steady flight at v = ("
            + ", ".join(f"{v:g}" for v in c.velocity)
            + ") m/s, trim attitude ("
            + ", ".join(f"{round(a, 9) + 0.0:.4g}" for a in d["trim_euler_deg"])
            + ") deg"
        )
    )
    lines = [
        f"LQR at {where} (discrete, control period {c.control_period:g} s, RK4 step {result.step:.4g} s): "
        f"spectral radius of Ad - Bd K = {d['spectral_radius']:.6f}",
        *(
            [
                "  (no aerodynamic effects in this parameter file: the trim at every velocity is the hover's, "
                "flown along the moving reference)"
            ]
            if any(c.velocity) and not c.params.aero
            else []
        ),
        f"  start: roll {c.roll_deg:g} deg, pitch {c.pitch_deg:g} deg from the trim attitude, position "
        f"offset {c.offset} m",
        "  gain K (rows: inputs; columns: " + ", ".join(result.error_names) + f"; {unit} per state unit):",
    ]
    for name, row in zip(result.input_names, result.K):
        lines.append(f"    {name:<8}" + " ".join(f"{v:>9.3g}" for v in row))
    for run, r in zip(result.runs, d["runs"]):
        if r["diverged_at"] is not None:
            lines.append(f"  {r['label']}: DIVERGED at t = {r['diverged_at']:g} s ({_divergence_reason(result, run)})")
            continue
        lines.append(
            f"  {r['label']}: max |x (-) x*| after {c.duration:g} s = {r['final_max_error']:.3g}; "
            f"inputs in [{r['lowest_input']:.4g}, {r['peak_input']:.4g}] {unit}, saturated in "
            f"{r['saturated_steps']} steps (limits {limits_text(result.u_min, result.u_max, unit)})"
        )
    return "\n".join(lines)


def plot(result: LqrResult, folder) -> list[str]:
    where = "hover" if not any(result.config.velocity) else "steady flight"
    fig, ax = figures_io.new_figure(
        3, 2, width=11.0, title=f"LQR recovery at {where} on the nonlinear model (generated C)"
    )
    for col, r in enumerate(result.runs):
        for i in result.positions:  # the error state keeps the positions' names and places
            k = result.error_names.index(result.state_names[i])
            ax[0][col].plot(r.t, r.error[:, k], label=f"{result.state_names[i]} - {result.state_names[i]}*(t)")
        figures_io.label(ax[0][col], "time [s]", "position error [m]", r.label)
        for k, name in enumerate(("phi", "theta", "psi")):
            ax[1][col].plot(r.t, np.degrees(r.euler[:, k]), label=name)
        figures_io.label(ax[1][col], "time [s]", "angle [deg]")
        t_u = r.t[: len(r.u)]
        for j, name in enumerate(result.input_names):
            ax[2][col].plot(t_u, r.u[:, j], label=name)
        for bound in sorted({*result.u_min.tolist(), *result.u_max.tolist()}):  # every rotor's own
            ax[2][col].axhline(bound, color="k", ls=":", lw=0.8, label="limit" if bound == result.u_max.max() else None)
        figures_io.label(ax[2][col], "time [s]", f"input [{result.input_unit}]")
    # lqr_hover.png about the hover, lqr_flight.png about a steady flight (it was lqr_hover.png too)
    return [figures_io.save(fig, folder, "lqr_hover" if not any(result.config.velocity) else "lqr_flight")]
