"""Nonlinear MPC with CasADi and IPOPT: a point-to-point move from hover, closed on the
generated C and compared with the clipped LQR of the LQR study.

The optimal control problem, solved every control period ``T`` (default 0.05 s):

    minimise    T sum_k e_k' Q e_k + (u_k - u*)' R (u_k - u*)   k = 0..N-1
                + e_N' P e_N,    e_k = x_k (-) x_ref
    subject to  x_0 = x(t)  (the measured state),
                x_{k+1} = F(x_k, u_k)  (direct multiple shooting),
                u_min <= u_k <= u_max  (the actuator limits),

where F is ``n`` steps of the model's CasADi RK4 ``step(x, u, dt)`` with the input held, ``dt``
the RK4 step of the LQR study (:func:`quadgen.sims.lqr_hover.integration_step`: half the model's
largest stable RK4 step at hover, rounded down, so also within it where the rotors run faster),
so that the prediction model is the plant the C integrates.  With voltage inputs the MPC plans
rotor speeds on the speed-input model and applies the voltages that hold them in steady state
(:func:`_prediction_model`: the motors' millisecond lag is singularly perturbed away).  Q, R are the LQR study's weights
(:func:`quadgen.sims.lqr_hover.weights`); P solves the discrete Riccati equation of the ZOH
linearisation at period T with weights T Q, T R (the LQR's cost-to-go, a standard terminal cost).
u* is the hover trim and x_ref the trim moved by (dx, dy, dz).  The limits are rotor speeds in
[0, Omega_max(V_nom)] or voltages in [0, V_nom]; wrench inputs are flown as rotor speeds.
e = x (-) x_ref is the linearisation's error state (:func:`quadgen.codegen.linearize.state_error_function`):
x - x_ref in the Euler forms; in the quaternion form the rotation vector of q_ref* q in place of q,
so that Q, R and P are those of the tangent-space linearisation.

IPOPT options (:data:`IPOPT_OPTIONS`): exact Hessian (CasADi's AD of the expanded interval
function, mapped over the horizon), ``tol`` 1e-6, ``max_iter`` 100, ``bound_relax_factor`` 1e-8
(IPOPT's default, stated: IPOPT relaxes every bound by 1e-8 max(1, |bound|), which is therefore
the largest bound violation its solution can have), and a warm start every period:
``warm_start_init_point`` yes, ``mu_init`` 1e-5, bound and multiplier pushes 1e-6.  The warm
start shifts the previous solution by one interval, primal (states and inputs) and dual (the
multipliers of the shooting constraints and of the input bounds), repeating the last interval.

The first control of each solution is applied for one period.  Where IPOPT's relaxation leaves
it marginally outside the exact limits it is clipped to them; the study counts those periods and
reports the largest violation before clipping.  The solve time is the wall time of the solver
call, in seconds, on this machine.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

from quadgen.codegen.compiled import compile_functions
from quadgen.codegen.functions import build_functions
from quadgen.codegen.linearize import linearize, state_error_function
from quadgen.codegen.trim import solve_hover
from quadgen.model.errors import QuadgenError
from quadgen.model.quadrotor import build_model
from quadgen.model.signals import SignalKind
from quadgen.sims import figures_io, lqr_hover
from quadgen.sims.closed_loop import ClippedLqr, run_closed_loop
from quadgen.sims.progress import bar as progress_bar
from quadgen.sims.study_configs import LqrConfig, MpcConfig

IPOPT_OPTIONS = {
    "tol": 1e-6,
    "max_iter": 100,
    "bound_relax_factor": 1e-8,
    "warm_start_init_point": "yes",
    "mu_init": 1e-5,
    "warm_start_bound_push": 1e-6,
    "warm_start_slack_bound_push": 1e-6,
    "warm_start_mult_bound_push": 1e-6,
    "print_level": 0,
    "sb": "yes",
}
"""The options passed to ``casadi.nlpsol(..., "ipopt", {"ipopt": IPOPT_OPTIONS})``."""

ACTIVE_FRACTION = 1e-4
"""An input counts as at its bound when within this fraction of the input range (0.049 rad/s
or 1.2 mV on the default preset), far below any deliberate margin and far above IPOPT's 1e-8."""


@dataclass(frozen=True)
class ClosedLoop:
    """One closed-loop run on the generated C, sampled every ``output_period``."""

    label: str
    t: np.ndarray  # [s] (n + 1,)
    x: np.ndarray  # (n + 1, nx)
    u: np.ndarray  # (n, nu) input held over each output period (the plant's input)
    e: np.ndarray  # (n + 1, ne) the error state x (-) x_ref (x - x_ref in the Euler forms)


@dataclass(frozen=True)
class MpcResult:
    config: MpcConfig
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    input_unit: str
    step: float  # [s] RK4 step of the prediction model
    steps_per_interval: int  # RK4 steps in one shooting interval
    output_period: float  # [s] the LQR's control period: sampling of both runs
    x_ref: np.ndarray
    u_trim: np.ndarray
    u_min: np.ndarray
    u_max: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    mpc: ClosedLoop
    lqr: ClosedLoop
    lqr_saturated_periods: int
    mpc_u: np.ndarray  # (n_solves, nu) the first control of each solution, before clipping
    solve_time: np.ndarray  # [s] per solve
    iterations: np.ndarray  # IPOPT iterations per solve
    statuses: tuple[str, ...]
    build_time: float  # [s] nlpsol construction
    position_indices: tuple[int, int, int]  # of the positions x, y, z in the state
    bound_tolerance: np.ndarray = field(default_factory=lambda: np.zeros(0))  # per input, IPOPT's relaxation

    # --- measures -----------------------------------------------------------------------------
    def position_error(self, run: ClosedLoop) -> np.ndarray:
        """|(x, y, z) - target| [m] at every sample."""
        idx = list(self.position_indices)
        return np.linalg.norm(run.x[:, idx] - self.x_ref[idx], axis=1)

    def time_to_reach(self, run: ClosedLoop) -> float | None:
        """First time [s] after which the position error stays within ``settle_radius``; None if never."""
        outside = np.nonzero(self.position_error(run) > self.config.settle_radius)[0]
        if len(outside) == 0:
            return 0.0
        last = outside[-1]
        return None if last == len(run.t) - 1 else float(run.t[last + 1])

    def cost(self, run: ClosedLoop) -> float:
        """Closed-loop cost, the integral of e' Q e + (u - u*)' R (u - u*) dt, e = x (-) x_ref,
        by the rectangle rule on the output samples (the same Q, R for both controllers)."""
        e = run.e[:-1]
        du = run.u - self.u_trim
        stage = np.einsum("ij,jk,ik->i", e, self.Q, e) + np.einsum("ij,jk,ik->i", du, self.R, du)
        return float(np.sum(stage) * self.output_period)

    def bound_violation(self) -> float:
        """Largest amount [input unit] by which an MPC first control left [u_min, u_max], before clipping."""
        over = np.maximum(self.mpc_u - self.u_max, self.u_min - self.mpc_u)
        return float(max(0.0, np.max(over)))

    def clipped_periods(self) -> int:
        return int(np.sum(np.any((self.mpc_u > self.u_max) | (self.mpc_u < self.u_min), axis=1)))

    def active_periods(self) -> int:
        """Control periods in which some applied MPC input is at a bound (see ACTIVE_FRACTION)."""
        u = np.clip(self.mpc_u, self.u_min, self.u_max)
        margin = ACTIVE_FRACTION * (self.u_max - self.u_min)
        return int(np.sum(np.any((u <= self.u_min + margin) | (u >= self.u_max - margin), axis=1)))

    def as_dict(self) -> dict:
        c = self.config
        runs = {}
        for run in (self.mpc, self.lqr):
            err = self.position_error(run)
            runs[run.label] = {
                "final_position_error": float(err[-1]),
                "time_to_reach": self.time_to_reach(run),
                "cost": self.cost(run),
                "lowest_input": float(np.min(run.u)),
                "peak_input": float(np.max(run.u)),
            }
        return {
            "state_names": list(self.state_names),
            "input_names": list(self.input_names),
            "input_unit": self.input_unit,
            "target_offset": [c.dx, c.dy, c.dz],
            "horizon": c.horizon,
            "control_period": c.control_period,
            "rk4_step": self.step,
            "steps_per_interval": self.steps_per_interval,
            "settle_radius": c.settle_radius,
            "u_min": self.u_min.tolist(),
            "u_max": self.u_max.tolist(),
            "ipopt_options": {**IPOPT_OPTIONS, "tol": c.ipopt_tol, "max_iter": c.max_iter},
            "bound_tolerance": self.bound_tolerance.tolist(),
            "max_bound_violation": self.bound_violation(),
            "clipped_periods": self.clipped_periods(),
            "active_periods": self.active_periods(),
            "solves": len(self.solve_time),
            "lqr_saturated_periods": self.lqr_saturated_periods,
            "solve_time_median": float(np.median(self.solve_time)),
            "solve_time_max": float(np.max(self.solve_time)),
            "iterations_median": float(np.median(self.iterations)),
            "iterations_max": int(np.max(self.iterations)),
            "unsuccessful_solves": sum(
                s not in ("Solve_Succeeded", "Solved_To_Acceptable_Level") for s in self.statuses
            ),
            "statuses": sorted(set(self.statuses)),
            "build_time": self.build_time,
            "runs": runs,
        }


# --- the optimal control problem ------------------------------------------------------------
@dataclass(frozen=True)
class _Problem:
    solver: object  # casadi.Function (nlpsol)
    nx: int
    nu: int
    horizon: int
    lbw: np.ndarray
    ubw: np.ndarray


def _interval(fns, step: float, n_steps: int):
    """F(x, u): ``n_steps`` RK4 steps of ``step`` [s] with u held, as one expanded SX Function."""
    import casadi as ca

    x = ca.SX.sym("x", fns.model.nx)
    u = ca.SX.sym("u", fns.model.nu)
    xk = x
    for _ in range(n_steps):
        xk = fns.step(xk, u, step)
    return ca.Function("interval", [x, u], [xk], ["x", "u"], ["x_next"])


def build_problem(fns, interval, horizon: int, period: float, Q, R, P, u_trim, u_min, u_max, options) -> _Problem:
    """The multiple-shooting NLP; parameters p = (x measured, x_ref); w = (vec X, vec U)."""
    import casadi as ca

    nx, nu, N = fns.model.nx, fns.model.nu, horizon
    X = ca.MX.sym("X", nx, N + 1)
    U = ca.MX.sym("U", nu, N)
    p = ca.MX.sym("p", 2 * nx)
    x_meas, x_ref = p[:nx], p[nx:]
    defects = interval.map(N)(X[:, :N], U) - X[:, 1:]
    error = state_error_function(fns.model)  # e = x (-) x_ref, on which Q and P are defined
    E = error.map(N)(X[:, :N], ca.repmat(x_ref, 1, N))
    DU = U - ca.repmat(ca.DM(u_trim), 1, N)
    e_N = error(X[:, N], x_ref)
    J = period * (ca.sum1(ca.sum2(E * (ca.DM(Q) @ E))) + ca.sum1(ca.sum2(DU * (ca.DM(R) @ DU)))) + ca.bilin(
        ca.DM(P), e_N, e_N
    )
    nlp = {"x": ca.vertcat(ca.vec(X), ca.vec(U)), "p": p, "f": J, "g": ca.vertcat(X[:, 0] - x_meas, ca.vec(defects))}
    solver = ca.nlpsol("mpc", "ipopt", nlp, {"ipopt": dict(options), "print_time": False})
    lbw = np.concatenate([np.full(nx * (N + 1), -np.inf), np.tile(u_min, N)])
    ubw = np.concatenate([np.full(nx * (N + 1), np.inf), np.tile(u_max, N)])
    return _Problem(solver, nx, nu, N, lbw, ubw)


def _shift(v: np.ndarray, nx: int, nu: int, N: int) -> np.ndarray:
    """w = (X_0..X_N, U_0..U_{N-1}), or lam_x in the same layout, one interval later: every
    block moves one interval earlier and the last one is repeated."""
    X = v[: nx * (N + 1)].reshape(N + 1, nx)
    U = v[nx * (N + 1) :].reshape(N, nu)
    X = np.vstack([X[1:], X[-1:]])
    U = np.vstack([U[1:], U[-1:]])
    return np.concatenate([X.ravel(), U.ravel()])


def _shift_lam_g(lam_g: np.ndarray, nx: int, N: int) -> np.ndarray:
    """lam_g = (initial-state constraint, N shooting defects): the defects shift by one interval."""
    D = lam_g[nx:].reshape(N, nx)
    return np.concatenate([lam_g[:nx], D[1:].ravel(), D[-1].ravel()])


# --- the study ---------------------------------------------------------------------------------
PREDICTION_NOTE = " of the speed-input model (the plant's inputs hold the planned speeds in steady state)"


def _prediction_model(params):
    """The model the MPC predicts with: the plant itself where its inputs are rotor speeds.

    Where the rotor speeds are states (voltage inputs, and commanded speeds with their lag) the
    MPC plans on the mode's motor-free model (:meth:`InputMode.without_motor`, the speed inputs)
    and the plant gets the mode's inputs that hold the planned speeds in steady state
    (:meth:`InputMode.inputs_for_speeds`: the speeds themselves for commanded speeds).

    With voltage inputs the plant's motors add poles at -730 1/s and faster (with the
    inductance, -3750 1/s): an RK4 prediction would need 50 to 170 steps per 50 ms interval and
    IPOPT seconds per solve.  The MPC then plans rotor speeds on the speed-input model, the
    singular perturbation of the motors (their 1.4 ms lag is 3 % of a control period), and the
    plant gets the voltages that hold those speeds in steady state (Kt i = d Omega^2,
    V = R i + Ke Omega); [0, Omega_max(V_nom)] maps onto [0, V_nom], so the bounds agree.  With
    speed or motor commands the plant gets the commands of those speeds
    (:meth:`InputMode.inputs_for_speeds`), the planned speeds bounded by the mode's top speed (a
    full motor command's Omega_full where that is below Omega_max), so that the commands stay
    in their range.
    """
    mode = params.options.mode
    if mode.without_motor() == mode:
        return params, None
    speed_params = params.replace(**mode.without_motor().options())
    return speed_params, (lambda speeds: np.array(mode.inputs_for_speeds(params, speeds)))


def _plans_without_motor(params) -> bool:
    """Whether the MPC of ``params`` predicts with the speed-input model (:func:`_prediction_model`)."""
    return _prediction_model(lqr_hover._flight_params(params))[1] is not None


def run(config: MpcConfig, progress=lambda msg: None) -> MpcResult:
    params = lqr_hover._flight_params(config.params)
    fns = build_functions(build_model(params))  # the plant
    model = fns.model
    trim = solve_hover(fns)
    lqr_config = LqrConfig(params)
    lin_lqr = linearize(fns, trim, dt=lqr_config.control_period)
    lqr_hover.require_lqr(lin_lqr, trim, params.source)  # the terminal cost's Riccati and the LQR beside it
    step, lqr_sub = lqr_hover.integration_step(lqr_config, lin_lqr.max_stable_dt)
    ratio = config.control_period / lqr_config.control_period
    if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
        raise QuadgenError(
            f"MPC control period {config.control_period:g} s: must be a whole multiple of the "
            f"LQR's {lqr_config.control_period:g} s"
        )
    outputs_per_period = int(round(ratio))
    n_sub = outputs_per_period * lqr_sub
    n_periods = int(round(config.duration / config.control_period))
    if n_periods < 1:
        raise QuadgenError(
            f"--duration {config.duration:g} s: shorter than one MPC period, {config.control_period:g} s"
        )

    pred_params, to_plant = _prediction_model(params)
    pred = fns if to_plant is None else build_functions(build_model(pred_params))
    pred_trim = trim if to_plant is None else solve_hover(pred)
    body = [model.state_index(name) for name in pred.model.state_names]  # prediction states in the plant
    lin_pred = linearize(pred, pred_trim, dt=lqr_config.control_period)
    pred_step, pred_sub = lqr_hover.integration_step(lqr_config, lin_pred.max_stable_dt)
    pred_steps = outputs_per_period * pred_sub
    to_plant = to_plant or (lambda u: np.asarray(u, float))

    Q, R = lqr_hover.weights(model, lqr_config)
    Q_pred, R_pred = lqr_hover.weights(pred.model, lqr_config)
    R_mpc = config.input_weight_ratio * R_pred
    u_min, u_max = lqr_hover.actuator_limits(params, model)  # the plant's
    pred_min, pred_max = lqr_hover.actuator_limits(pred_params, pred.model)
    if pred is not fns:  # the speeds the plant's inputs reach (a full motor command: Omega_full)
        top = [params.options.mode.top_speed(params, i) for i in params.options.mode.rotor_numbers]
        pred_max = np.minimum(pred_max, top)
    x_ref = trim.x.copy()
    positions = tuple(model.state_index_of(SignalKind.POSITION, axis=a) for a in "xyz")
    x_ref[list(positions)] += (config.dx, config.dy, config.dz)
    pred_ref = x_ref[body]

    progress("mpc: generating and compiling the C model")
    cmodel = compile_functions(fns, trim, lin_lqr)

    progress(f"mpc: building the NLP ({config.horizon} intervals of {pred_steps} RK4 steps of {pred_step:.4g} s)")
    lin = linearize(pred, pred_trim, dt=config.control_period)
    P = scipy.linalg.solve_discrete_are(lin.Ad, lin.Bd, config.control_period * Q_pred, config.control_period * R_mpc)
    options = {**IPOPT_OPTIONS, "tol": config.ipopt_tol, "max_iter": config.max_iter}
    t0 = time.perf_counter()
    prob = build_problem(
        pred,
        _interval(pred, pred_step, pred_steps),
        config.horizon,
        config.control_period,
        Q_pred,
        R_mpc,
        P,
        pred_trim.u,
        pred_min,
        pred_max,
        options,
    )
    build_time = time.perf_counter() - t0

    nx, nu, N = pred.model.nx, pred.model.nu, config.horizon
    w = np.concatenate([np.tile(pred_trim.x, N + 1), np.tile(pred_trim.u, N)])
    lam_x = np.zeros_like(w)
    lam_g = np.zeros(nx * (N + 1))
    x = trim.x.copy()
    xs, us, first, times, iters, statuses = [x], [], [], [], [], []
    progress(f"mpc: closed loop, {n_periods} periods")
    with progress_bar(progress, n_periods, "mpc", "solves") as advance:
        for _ in range(n_periods):
            t0 = time.perf_counter()
            sol = prob.solver(
                x0=w,
                lam_x0=lam_x,
                lam_g0=lam_g,
                p=np.concatenate([x[body], pred_ref]),
                lbx=prob.lbw,
                ubx=prob.ubw,
                lbg=0.0,
                ubg=0.0,
            )
            times.append(time.perf_counter() - t0)
            stats = prob.solver.stats()
            iters.append(int(stats["iter_count"]))
            statuses.append(str(stats["return_status"]))
            w_opt = np.asarray(sol["x"]).ravel()
            u0 = w_opt[nx * (N + 1) : nx * (N + 1) + nu]
            if not np.all(np.isfinite(u0)):
                raise QuadgenError(f"mpc: IPOPT returned a non-finite control ({statuses[-1]})")
            first.append(to_plant(u0))
            u = np.clip(first[-1], u_min, u_max)
            traj = cmodel.simulate(x, np.tile(u, (n_sub, 1)), step)
            xs.extend(traj[lqr_sub::lqr_sub])
            us.extend([u] * outputs_per_period)
            x = traj[-1]
            if not np.all(np.isfinite(x)):
                raise QuadgenError("mpc: the plant state became non-finite")
            w = _shift(w_opt, nx, nu, N)
            lam_x = _shift(np.asarray(sol["lam_x"]).ravel(), nx, nu, N)
            lam_g = _shift_lam_g(np.asarray(sol["lam_g"]).ravel(), nx, N)
            advance()
    t_out = np.arange(len(xs)) * lqr_config.control_period
    error = state_error_function(model)
    errors = lambda states: np.array(error.map(len(states))(np.array(states).T, x_ref)).T  # noqa: E731
    mpc_run = ClosedLoop("MPC", t_out, np.array(xs), np.array(us), errors(xs))

    progress("mpc: the clipped LQR on the same move")
    K = lqr_hover.design(lin_lqr.Ad, lin_lqr.Bd, Q, R)
    flown = run_closed_loop(
        cmodel, ClippedLqr(K, x_ref, trim.u, u_min, u_max, error), trim.x, n_periods * outputs_per_period, lqr_sub, step
    )
    if flown.nonfinite is not None:
        k, sub = flown.nonfinite
        raise QuadgenError(
            f"mpc: the clipped LQR's state became non-finite (control period {k}, RK4 step {sub} of {lqr_sub})"
        )
    saturated = flown.saturated
    lqr_run = ClosedLoop("clipped LQR", t_out, flown.states, flown.inputs, errors(flown.states))

    # IPOPT relaxes each bound by bound_relax_factor max(1, |bound|); 4 ulps of the bound cover
    # the rounding of that relaxed bound.
    # Mapped to the plant's inputs (volts) where the MPC plans speeds: through the motor's steady
    # state, which is increasing, so the relaxed speed bounds map to the relaxed plant bounds.
    big = np.maximum(np.abs(pred_min), np.abs(pred_max))
    relax = IPOPT_OPTIONS["bound_relax_factor"] * np.maximum(1.0, big) + 4 * np.finfo(float).eps * big
    relax = np.maximum(to_plant(pred_max + relax) - to_plant(pred_max), to_plant(pred_min) - to_plant(pred_min - relax))
    relax = relax + 4 * np.finfo(float).eps * np.maximum(np.abs(u_min), np.abs(u_max))
    return MpcResult(
        config,
        model.state_names,
        model.input_names,
        model.inputs[0].unit,
        pred_step,
        pred_steps,
        lqr_config.control_period,
        x_ref,
        trim.u,
        u_min,
        u_max,
        Q,
        R,
        mpc_run,
        lqr_run,
        saturated,
        np.array(first),
        np.array(times),
        np.array(iters),
        tuple(statuses),
        build_time,
        positions,
        relax,
    )


def _fmt_time(t: float | None) -> str:
    return "never" if t is None else f"{t:.2f} s"


def summary_table(result: MpcResult) -> str:
    d = result.as_dict()
    c = result.config
    unit = result.input_unit
    lines = [
        f"Nonlinear MPC (IPOPT, multiple shooting): move ({c.dx:g}, {c.dy:g}, {c.dz:g}) m from hover; "
        f"horizon {c.horizon} x {c.control_period:g} s, each {result.steps_per_interval} RK4 steps of "
        f"{result.step:.4g} s{PREDICTION_NOTE if _plans_without_motor(c.params) else ''}; "
        f"NLP built in {result.build_time:.2f} s",
        f"  limits {lqr_hover.limits_text(result.u_min, result.u_max, unit)}; IPOPT tol {c.ipopt_tol:g}, "
        f"bound_relax_factor {IPOPT_OPTIONS['bound_relax_factor']:g} "
        f"-> bound tolerance {np.max(result.bound_tolerance):.3g} {unit}",
        f"  {'controller':<12} {'final |e| [m]':>14} {'within ' + format(c.settle_radius * 100, 'g') + ' cm':>14} "
        f"{'cost':>10} {'inputs [' + unit + ']':>22}",
    ]
    for label, r in d["runs"].items():
        lines.append(
            f"  {label:<12} {r['final_position_error']:>14.3g} {_fmt_time(r['time_to_reach']):>14} "
            f"{r['cost']:>10.4g} {r['lowest_input']:>10.4g} .. {r['peak_input']:<9.4g}"
        )
    lines += [
        f"  MPC: an input at a bound in {d['active_periods']} of {d['solves']} periods (the clipped LQR "
        f"saturated in {d['lqr_saturated_periods']} of its {len(result.lqr.u)}); largest bound violation "
        f"{d['max_bound_violation']:.3g} {unit}, clipped to the exact limits in {d['clipped_periods']} periods",
        f"  solve time per period: median {d['solve_time_median']:.4f} s, worst {d['solve_time_max']:.4f} s "
        f"(period {c.control_period:g} s); IPOPT iterations median {d['iterations_median']:g}, "
        f"worst {d['iterations_max']}; unsuccessful solves {d['unsuccessful_solves']} "
        f"({', '.join(d['statuses'])})",
    ]
    return "\n".join(lines)


def plot(result: MpcResult, folder) -> list[str]:
    c = result.config
    fig, ax = figures_io.new_figure(
        2,
        2,
        width=11.0,
        title=f"Nonlinear MPC vs clipped LQR: move ({c.dx:g}, {c.dy:g}, {c.dz:g}) m on the generated C",
    )
    idx = {n: i for i, n in enumerate(result.state_names)}
    lateral = "x" if abs(c.dx) > abs(c.dy) else "y"
    for run, style in ((result.mpc, "-"), (result.lqr, "--")):
        ax[0][0].plot(run.x[:, idx[lateral]], run.x[:, idx["z"]], style, label=run.label)
        ax[0][1].plot(run.t, result.position_error(run), style, label=run.label)
    ax[0][0].plot(result.x_ref[idx[lateral]], result.x_ref[idx["z"]], "k*", ms=10, label="target")
    figures_io.label(ax[0][0], f"{lateral} [m]", "z [m]", "path")
    ax[0][1].axhline(c.settle_radius, color="k", ls=":", lw=0.8, label=f"{c.settle_radius * 100:g} cm")
    ax[0][1].set_yscale("log")
    figures_io.label(ax[0][1], "time [s]", "|position error| [m]", "tracking error")
    t_u = result.mpc.t[:-1]
    for j, name in enumerate(result.input_names):
        ax[1][0].step(t_u, result.mpc.u[:, j], where="post", label=f"{name}, MPC")
    for bound in sorted({*result.u_min.tolist(), *result.u_max.tolist()}):  # every rotor's own
        ax[1][0].axhline(bound, color="k", ls=":", lw=0.8, label="limits" if bound == result.u_max.max() else None)
    figures_io.label(ax[1][0], "time [s]", f"input [{result.input_unit}]", "MPC inputs against the limits")
    t_s = np.arange(len(result.solve_time)) * c.control_period
    ax[1][1].step(t_s, result.solve_time, where="post", label="IPOPT solve")
    ax[1][1].axhline(c.control_period, color="k", ls=":", lw=0.8, label="control period")
    ax[1][1].set_yscale("log")
    figures_io.label(ax[1][1], "time [s]", "solve time [s]", "solve time per control period")
    return [figures_io.save(fig, folder, "mpc")]
