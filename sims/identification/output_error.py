"""Output-error refinement of an equation-error identification (docs/how-to/identify.md "Output
error").

The equation error (:mod:`quadgen.sims.identification.estimate`) fits the differentiated gyro.
Output error fits what the sensors read: the model's body rates and rotor speeds are simulated
from the log's commands with the model's own RK4 step at the log's rate (quadgen's model in the
quaternion form with ``speed_command`` inputs, whose rotor speeds follow the commanded speeds
through the lag tau; CasADi), and compared with the gyro itself and with the accelerometer's
specific force.  The attitude and velocity the rates do not depend on (without ``[aero]`` terms,
exactly) are the log's, held over each step.

Multiple shooting: each fitted run of samples is cut into intervals of ``interval`` seconds, each
simulated from a free initial state (body rates and rotor speeds), with continuity between the
intervals of a run as equality constraints; the constrained Gauss-Newton method of Bock (1983,
:func:`_solve`) minimises

    1/2 sum_k sum_c ((y_c,k - yhat_c,k(theta, nodes)) / sigma_c)^2

over the coefficients theta (those of ``--estimate``, tau and the thrust model factor included),
a constant gyro offset per axis (it does not differentiate away here), the accelerometer's with
``--accel-bias``, and the interval states, from the equation error's estimates.  The gyro's
offsets are weakly determined (an offset differs from a run's initial rates only through the
gyroscopic coupling), but left out they would bias the inertia through that coupling.  sigma_c
is each channel's residual standard deviation, from a first solve.

The covariance is that of the reduced problem, where continuity determines every interval state
from the first of its run: the sandwich of :func:`estimate._sandwich` on the single-shooting
sensitivity of the outputs to theta, the offsets and each run's initial state, computed by the
recursion S_k+1 = A_k S_k + B_k of the step's exact Jacobians (the residuals' autocorrelation
counted as in the equation error).  A run's samples after its last whole interval are not fitted.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
from scipy import sparse
from scipy.sparse.linalg import splu

from quadgen.model.errors import QuadgenError
from quadgen.model.motor import normalized_thrust
from quadgen.model.signals import SignalKind
from quadgen.sims.identification import estimate
from quadgen.sims.identification.estimate import Estimate, Identification

CHANNELS = ("f_x", "f_y", "f_z", "omega_x", "omega_y", "omega_z")
CHANNEL_UNITS = ("m/s^2",) * 3 + ("rad/s",) * 3
GYRO_BIASES = ("gyro_bias_x", "gyro_bias_y", "gyro_bias_z")  # [rad/s], nuisance parameters
SHOOTING_INTERVAL = 0.2  # [s] the default length of a shooting interval


class OutputErrorProblem:
    """The log's fitted runs cut into shooting intervals, and the CasADi step of the lagged model."""

    def __init__(self, problem: estimate.Problem, interval: float = SHOOTING_INTERVAL):
        s = problem.settings
        self.problem = problem
        self.vehicle = estimate.Vehicle(problem.params, s, inputs="speed_command")
        if s.tau is not None:  # a fixed lag (--tau) in place of the file's, as the equation error took it
            self.vehicle.offset[self.vehicle.names.index("tau")] = s.tau
        model, fns = self.vehicle.model, self.vehicle.fns
        self.estimate_factor = "thrust_model_factor" in s.estimate
        self.theta_names = tuple(n for n in self.vehicle.theta_names if n not in estimate.BIASES)
        # the gyro's constant offsets, always (the simulated rates are the true ones; an offset
        # differs from a run's initial rates only through the gyroscopic coupling, which it would
        # otherwise bias), and the accelerometer's with --accel-bias
        self.bias_names = GYRO_BIASES + (estimate.BIASES if s.accel_bias else ())
        self.names = (*self.theta_names, *(("thrust_model_factor",) if self.estimate_factor else ()))
        self.steps = max(int(round(interval / problem.dt)), 2)
        self.interval = self.steps * problem.dt
        rates = list(model.state_indices(SignalKind.BODY_RATE))
        speeds = list(model.state_indices(SignalKind.ROTOR_SPEED))
        self.z_index = rates + speeds
        self.other = [i for i in range(model.nx) if i not in self.z_index]
        self.nz = len(self.z_index)
        # the runs: contiguous fitted samples, each cut into whole intervals
        starts, self.runs = [], []
        fitted = np.flatnonzero(problem.fit)
        for a, b in estimate._runs(problem.fit):  # indices into the fitted samples: to the log's
            a, b = int(fitted[a]), int(fitted[b - 1]) + 1
            count = (b - a) // self.steps
            if count >= 1:
                self.runs.append((len(starts), len(starts) + count))
                starts += [a + j * self.steps for j in range(count)]
        if not starts:
            raise QuadgenError(
                f"output error: no fitted run is as long as one shooting interval ({self.interval:.3g} s); "
                "choose longer windows or a shorter --shooting-interval"
            )
        self.starts = np.array(starts)
        self.samples = (self.starts[:, None] + np.arange(self.steps)[None, :]).ravel()  # fitted, in order
        self.step = self._step(model, fns, problem.dt)

    # --- the step ----------------------------------------------------------------------------------
    def _step(self, model, fns, dt: float) -> ca.Function:
        """(z, w, u, x_other) -> (z_next, y): one RK4 step of the body rates and rotor speeds z at
        the coefficients w = (theta, [f]), the logged command u held, and the outputs y = (specific
        force [m/s^2], body rates [rad/s]) at z."""
        from quadgen.codegen.functions import attitude_function

        veh, p = self.vehicle, self.problem
        z = ca.SX.sym("z", self.nz)
        w = ca.SX.sym("w", len(self.names))
        u = ca.SX.sym("u", p.params.n_rotors)
        xo = ca.SX.sym("xo", len(self.other))
        k = len(self.theta_names)
        theta = ca.vertcat(w[:k], ca.DM.zeros(len(veh.theta_names) - k))  # the accelerometer offsets last
        params = ca.DM(veh.offset) + ca.DM(veh.mapping) @ theta
        factor = w[k] if self.estimate_factor else p.params["thrust_model_factor"]
        commanded = p.settings.full_speed * ca.sqrt(normalized_thrust(u, factor)) if p.normalized else u

        def state(zv):
            entries = [None] * model.nx
            for j, i in enumerate(self.z_index):
                entries[i] = zv[j]
            for j, i in enumerate(self.other):
                entries[i] = xo[j]
            return ca.vertcat(*entries)

        def rate(zv):
            xdot = fns.dynamics_p(state(zv), commanded, params)
            return ca.vertcat(*[xdot[i] for i in self.z_index]), xdot

        k1, xdot = rate(z)
        k2, _ = rate(z + dt / 2 * k1)
        k3, _ = rate(z + dt / 2 * k2)
        k4, _ = rate(z + dt * k3)
        z_next = z + dt / 6 * (k1 + 2 * (k2 + k3) + k4)
        rot = attitude_function(model)(state(z))[0]
        v_dot = ca.vertcat(*[xdot[i] for i in model.state_indices(SignalKind.VELOCITY)])
        g = params[veh.names.index("g")]
        y = ca.vertcat(rot.T @ (v_dot + ca.vertcat(0, 0, g)), z[:3])
        return ca.Function("oe_step", [z, w, u, xo], [z_next, y])

    # --- the data ----------------------------------------------------------------------------------
    def data(self):
        """(u (N, n), x_other (n_other, n), y measured (6, n)) of the fitted samples, in order."""
        p, idx = self.problem, self.samples
        x_other = p.x_all[idx][:, self.other].T
        measured = np.vstack([p.accel[idx].T, p.gyro[idx].T])
        return p.commands[idx].T, x_other, measured

    def start_nodes(self, tau: float, factor: float) -> np.ndarray:
        """(nz, n_intervals): the gyro and the lagged commanded speeds at each interval's start."""
        p = self.problem
        speeds = p.rotor_speeds(tau, factor)
        return np.vstack([p.gyro[self.starts].T, speeds[self.starts].T])


def refine(problem: estimate.Problem, first: Identification, interval: float = SHOOTING_INTERVAL) -> Identification:
    """Output error from the equation error's result ``first`` on the same ``problem`` (see the
    module docstring).

    Raises
    ------
    QuadgenError
        Where the iteration does not converge, or the reduced problem's coefficients are not identifiable.
    """
    oe = OutputErrorProblem(problem, interval)
    s = problem.settings
    u, x_other, measured = oe.data()
    n_int, m = len(oe.starts), oe.steps
    tau0 = first.estimates["tau"].value if "tau" in first.estimates else problem.params["tau"]
    f0 = first.estimates["thrust_model_factor"].value if oe.estimate_factor else problem.params["thrust_model_factor"]
    w0 = np.array([first.estimates[n].value if n in first.estimates else _file_value(oe, n) for n in oe.names])
    bias0 = np.array([first.estimates[n].value if n in first.estimates else 0.0 for n in oe.bias_names])
    nodes0 = oe.start_nodes(tau0, f0)
    w_hat, bias_hat, nodes_hat, predicted, iterations = _solve(
        oe, w0, bias0, nodes0, u, x_other, measured, s.accel_bias
    )
    sigma = _channel_sigma(measured - predicted)
    residual = ((measured - predicted) / sigma[:, None]).T  # (n, 6)
    jac = _reduced_jacobian(oe, w_hat, nodes_hat, u, x_other, s.accel_bias) / sigma[None, :, None]
    segments = [(a * m, b * m) for a, b in oe.runs]
    names = [*oe.names, *oe.bias_names]
    values = [*w_hat, *bias_hat]
    estimate._check_resolved(names, values, jac[:, :, : len(names)], problem.dt)
    # the sandwich on unit-norm columns (the coefficients' and the initial states' scales differ by
    # twenty orders of magnitude, beyond an eigendecomposition's reach), scaled back
    norms = np.linalg.norm(jac.reshape(-1, jac.shape[2]), axis=0)
    norms = np.where(norms > 0, norms, 1.0)
    covariance_all, lags, white = estimate._sandwich(jac / norms, residual, segments, 1)
    k = len(names)
    covariance = covariance_all[:k, :k] / np.outer(norms[:k], norms[:k])
    white = white[:k, :k] / np.outer(norms[:k], norms[:k])
    starts = {n: e.start for n, e in first.estimates.items()}
    estimates = {
        n: Estimate(
            n,
            float(values[i]),
            float(math.sqrt(covariance[i, i])),
            "rad/s" if n in GYRO_BIASES else estimate.UNITS[estimate.PER_ROTOR.sub(r"\1", n)],
            float(starts.get(n, values[i] if n in oe.bias_names else _file_value(oe, n))),
            effective_samples=float(len(residual) * white[i, i] / covariance[i, i])
            if covariance[i, i] > 0
            else math.inf,
        )
        for i, n in enumerate(names)
    }
    if s.inertia_ratio is not None:
        grad = np.zeros(k)
        for axis in ("Ix", "Iy"):
            if axis in names:
                grad[names.index(axis)] = s.inertia_ratio / 2
        veh = oe.vehicle
        theta = np.array([estimates[n].value for n in veh.theta_names if n not in estimate.BIASES])
        iz = veh.names.index("Iz")
        value = float((veh.offset + veh.mapping[:, : len(theta)] @ theta)[iz])
        estimates["Iz"] = Estimate("Iz", value, float(math.sqrt(grad @ covariance @ grad)), "kg*m^2", veh.p0[iz], True)
    estimate._check_fraction(estimates)
    estimate._check_identified({n: e for n, e in estimates.items() if n not in GYRO_BIASES}, problem, covariance, names)
    scaled = jac[:, :, :k].reshape(-1, k) * np.array([abs(x) if x else 1.0 for x in values])
    sv = np.linalg.svd(scaled, compute_uv=False)
    raw, model_y = measured.T, predicted.T
    channels = estimate.channel_fits(raw, model_y, CHANNELS, CHANNEL_UNITS)
    notes = [
        *first.notes,
        f"output error: {n_int} shooting intervals of {oe.interval:.3g} s in {len(oe.runs)} runs, "
        f"{iterations} constrained Gauss-Newton iterations",
    ]
    return Identification(
        estimates=estimates,
        names=tuple(names),
        covariance=covariance,
        channels=channels,
        lags=lags,
        tau_scan=first.tau_scan,
        measured=raw,
        predicted=model_y,
        t=problem.t[oe.samples],
        condition_number=float(sv[0] / sv[-1]),
        params=problem.params,
        settings=s,
        notes=notes,
        normalized=first.normalized,
        method="output error",
    )


GN_MAX_ITERATIONS = 50
# the largest step of a scaled unknown (a coefficient relative to itself) at convergence: of the
# first, unit-weighted pass (its weights are replaced) and of the second, 100 times below the
# relative standard errors the logs give (1e-4 and above)
GN_STEP_TOLERANCES = (1e-4, 1e-6)
GN_CONTINUITY_TOLERANCE = 1e-9  # the largest gap between intervals at convergence, relative to the states' scale


def _channel_sigma(residual: np.ndarray) -> np.ndarray:
    """Each output channel's residual standard deviation (rows), floored as estimate._channel_sigma."""
    sd = residual.std(axis=1)
    return np.maximum(sd, 1e-12 * max(float(sd.max()), 1e-300))


def _solve(oe: OutputErrorProblem, w0, bias0, nodes0, u, x_other, measured, accel_bias: bool):
    """The multiple-shooting least squares by the constrained Gauss-Newton method of Bock (1983):
    at each iterate the residuals r(v) and the continuity gaps c(v) are linearised (their exact
    Jacobians from the step's, per interval), and min |r + J dv|^2 s.t. c + C dv = 0 is solved
    through its KKT system, with Levenberg-Marquardt damping mu (raised until the merit
    |r|^2 + |c|_1 falls).  v = (w / w_scale, offsets, nodes / z_scale).  Twice: the second with
    each channel weighted by the first's residual standard deviation.  Returns w, the offsets,
    the nodes (nz, n_int), the predicted outputs (6, n) and the iterations."""
    m, nz, n_int, kw = oe.steps, oe.nz, len(oe.starts), len(w0)
    n_bias = len(bias0)
    w_scale = np.where(w0 != 0, np.abs(w0), 1.0)
    z_scale = np.maximum(np.abs(nodes0).mean(axis=1), 1.0)
    k_glob = kw + n_bias
    n_v = k_glob + nz * n_int
    links = [i for a, b in oe.runs for i in range(a, b - 1)]
    z, wv = ca.SX.sym("z", nz), ca.SX.sym("w", kw)
    uu, xo = ca.SX.sym("u", u.shape[0]), ca.SX.sym("xo", len(oe.other))
    z_next, y = oe.step(z, wv, uu, xo)
    n = m * n_int
    parts = ca.Function(
        "oe_gn",
        [z, wv, uu, xo],
        [z_next, y, ca.jacobian(z_next, z), ca.jacobian(z_next, wv), ca.jacobian(y, z), ca.jacobian(y, wv)],
    ).map(n, "thread", 2)
    interval = oe.step.mapaccum("oe_interval", m).map(n_int, "thread", 2)

    def unpack(v):
        w = v[:kw] * w_scale
        return w, v[kw:k_glob], v[k_glob:].reshape(n_int, nz).T * z_scale[:, None]

    def offsets(bias):
        out = np.zeros(6)
        out[3:6] = bias[:3]
        if accel_bias:
            out[0:3] = bias[3:6]
        return out

    def simulate(v):
        """(y (6, n) with offsets, the state at every sample (nz, n), the gaps (nz, n_links))."""
        w, bias, nodes = unpack(v)
        after, y_all = interval(nodes, np.tile(w[:, None], (1, n)), u, x_other)
        after, y_all = np.asarray(after), np.asarray(y_all) + offsets(bias)[:, None]
        states = np.empty((nz, n))
        states[:, 0::m] = nodes
        for j in range(1, m):
            states[:, j::m] = after[:, j - 1 :: m]
        ends = after[:, m - 1 :: m]
        gaps = np.array([(ends[:, i] - nodes[:, i + 1]) / z_scale for i in links]).T if links else np.zeros((nz, 0))
        return y_all, states, gaps, ends

    def linearise(v, sigma):
        """The normal equations J^T J, J^T r of the weighted residuals r = (y_meas - y) / sigma in
        dv, and the gaps' Jacobian (n_c, n_v), by the per-interval recursion of the step's Jacobians."""
        w, _, _ = unpack(v)
        y_all, states, gaps, _ = simulate(v)
        _, _, A, B, C, D = (np.asarray(t) for t in parts(states, np.tile(w[:, None], (1, n)), u, x_other))
        A, B = A.reshape(nz, n, nz).transpose(1, 0, 2), B.reshape(nz, n, kw).transpose(1, 0, 2)
        C, D = C.reshape(6, n, nz).transpose(1, 0, 2), D.reshape(6, n, kw).transpose(1, 0, 2)
        r = (measured - y_all) / sigma[:, None]
        d_off = np.zeros((6, n_bias))
        d_off[3:6, :3] = np.eye(3)
        if accel_bias:
            d_off[0:3, 3:6] = np.eye(3)
        # every interval at once, sample by sample: S = d z / d (w, node) in physical units
        sens = np.zeros((n_int, nz, kw + nz))
        sens[:, :, kw:] = np.eye(nz)
        rows = np.zeros((n_int, m, 6, k_glob + nz))
        for j in range(m):
            t = np.arange(n_int) * m + j
            rows[:, j, :, :kw] = np.einsum("iab,ibc->iac", C[t], sens[:, :, :kw]) + D[t]
            rows[:, j, :, kw:k_glob] = d_off
            rows[:, j, :, k_glob:] = np.einsum("iab,ibc->iac", C[t], sens[:, :, kw:])
            sens = np.einsum("iab,ibc->iac", A[t], sens)
            sens[:, :, :kw] += B[t]
        scale_cols = np.concatenate([w_scale, np.ones(n_bias), z_scale])  # to the scaled unknowns, weighted
        J = (rows * scale_cols / sigma[None, None, :, None]).reshape(n_int, m * 6, k_glob + nz)
        JtJ = np.einsum("ira,irb->iab", J, J)
        Jtr = np.einsum("ira,ir->ia", J, r.reshape(6, n_int, m).transpose(1, 2, 0).reshape(n_int, m * 6))
        # the normal equations, sparse: each interval couples the global unknowns and its own node
        cols = np.hstack(
            [np.tile(np.arange(k_glob), (n_int, 1)), k_glob + np.arange(n_int)[:, None] * nz + np.arange(nz)]
        )
        H = sparse.coo_matrix(
            (JtJ.ravel(), (np.repeat(cols, cols.shape[1], axis=1).ravel(), np.tile(cols, (1, cols.shape[1])).ravel())),
            shape=(n_v, n_v),
        ).tocsr()
        g = np.bincount(cols.ravel(), weights=Jtr.ravel(), minlength=n_v)
        # the gaps z_end,i - node_i+1 (scaled by z_scale): d/dw, d/dnode_i, d/dnode_i+1 = -1
        blocks_r, blocks_c, blocks_v = [], [], []
        for c, i in enumerate(links):
            node = k_glob + i * nz
            dense = np.hstack(
                [
                    sens[i, :, :kw] * w_scale[None, :] / z_scale[:, None],
                    sens[i, :, kw:] * z_scale[None, :] / z_scale[:, None],
                    -np.eye(nz),
                ]
            )
            where = np.r_[0:kw, node : node + 2 * nz]
            blocks_r.append(np.repeat(c * nz + np.arange(nz), len(where)))
            blocks_c.append(np.tile(where, nz))
            blocks_v.append(dense.ravel())
        jump = sparse.coo_matrix(
            (
                np.concatenate(blocks_v) if links else np.zeros(0),
                (
                    np.concatenate(blocks_r) if links else np.zeros(0, int),
                    np.concatenate(blocks_c) if links else np.zeros(0, int),
                ),
            ),
            shape=(len(links) * nz, n_v),
        ).tocsr()
        return H, g, jump, gaps.T.ravel(), r

    v = np.concatenate([w0 / w_scale, bias0, (nodes0 / z_scale[:, None]).T.ravel()])
    sigma = np.ones(6)
    iterations = 0
    for tolerance in GN_STEP_TOLERANCES:  # the weights from the first solve's residuals (per-channel ML), then again
        y_all = simulate(v)[0]
        sigma = _channel_sigma(measured - y_all) if iterations else np.ones(6)
        mu, rho = 1e-6, 1.0  # the damping, and the merit's weight of the gaps (raised to 2 max |lambda|)
        for _ in range(GN_MAX_ITERATIONS):
            iterations += 1
            H, g, Cj, c, r = linearise(v, sigma)
            while True:
                damped = H + mu * sparse.diags(np.maximum(H.diagonal(), 1e-12))
                kkt = sparse.bmat([[damped, Cj.T], [Cj, None]], format="csc") if len(c) else damped.tocsc()
                factor = splu(kkt)
                solution = factor.solve(np.concatenate([g, -c]))
                step, multipliers = solution[:n_v], solution[n_v:]
                rho = max(rho, 2.0 * float(np.max(np.abs(multipliers), initial=0.0)))
                merit = 0.5 * float(np.sum(r**2)) + rho * float(np.sum(np.abs(c)))
                trial = v + step
                y_t, _, gaps_t, _ = simulate(trial)
                r_t = (measured - y_t) / sigma[:, None]
                merit_t = 0.5 * float(np.sum(r_t**2)) + rho * float(np.sum(np.abs(gaps_t)))
                if not (np.isfinite(merit_t) and merit_t <= merit * (1 + 1e-12)) and len(c):
                    # the second-order correction (against the Maratos effect of the L1 merit): the
                    # same KKT matrix projects the trial's own gaps away, O(|step|^3) left
                    correction = factor.solve(np.concatenate([np.zeros(n_v), -gaps_t.T.ravel()]))[:n_v]
                    corrected = trial + correction
                    y_c, _, gaps_c, _ = simulate(corrected)
                    merit_c = 0.5 * float(np.sum(((measured - y_c) / sigma[:, None]) ** 2))
                    merit_c += rho * float(np.sum(np.abs(gaps_c)))
                    if np.isfinite(merit_c) and merit_c < merit_t:
                        trial, gaps_t, merit_t, step = corrected, gaps_c, merit_c, step + correction
                if np.isfinite(merit_t) and merit_t <= merit * (1 + 1e-12):
                    v, mu = trial, max(mu / 10, 1e-12)
                    break
                mu *= 10
                if mu > 1e8:
                    raise QuadgenError(
                        "output error: the Gauss-Newton iteration finds no step that lowers the fit; the equation "
                        "error's estimates stand (run without --output-error), or try a shorter --shooting-interval"
                    )
            if np.max(np.abs(step)) < tolerance and np.max(np.abs(gaps_t), initial=0.0) < GN_CONTINUITY_TOLERANCE:
                break
        else:
            raise QuadgenError(
                f"output error: no convergence in {GN_MAX_ITERATIONS} Gauss-Newton iterations; the equation error's "
                "estimates stand (run without --output-error), or try a shorter --shooting-interval"
            )
    w, bias, nodes = unpack(v)
    return w, bias, nodes, simulate(v)[0], iterations


def _file_value(oe: OutputErrorProblem, name: str) -> float:
    if name == "thrust_model_factor":
        return oe.problem.params["thrust_model_factor"]
    veh = oe.vehicle
    rows = np.flatnonzero(veh.mapping[:, veh.theta_names.index(name)])
    return float(np.mean(veh.p0[rows]))


def _reduced_jacobian(oe: OutputErrorProblem, w, nodes, u, x_other, accel_bias: bool) -> np.ndarray:
    """d yhat / d (w, offsets, each run's initial state) (n, 6, k): continuity eliminated by the
    single-shooting recursion S_k+1 = A_k S_k + B_k, S = dz/d(w, z0), of the step's exact
    Jacobians along the solution (its states re-simulated from each run's first node, so that
    the recursion follows the trajectory continuity defines)."""
    z, wv = ca.SX.sym("z", oe.nz), ca.SX.sym("w", len(w))
    uu, xo = ca.SX.sym("u", u.shape[0]), ca.SX.sym("xo", len(oe.other))
    z_next, y = oe.step(z, wv, uu, xo)
    m, kw, nz, n = oe.steps, len(w), oe.nz, len(oe.samples)
    n_bias = 6 if accel_bias else 3
    k = kw + n_bias + nz * len(oe.runs)
    # the states along each run, from its first node, and the step's Jacobians at every sample
    states = np.zeros((nz, n))
    for a, b in oe.runs:
        run = slice(a * m, b * m)
        count = (b - a) * m
        path = np.asarray(
            oe.step.mapaccum("oe_run", count)(nodes[:, a], np.tile(w[:, None], (1, count)), u[:, run], x_other[:, run])[
                0
            ]
        )
        states[:, a * m] = nodes[:, a]
        states[:, a * m + 1 : b * m] = path[:, :-1]
    parts = ca.Function(
        "oe_jac",
        [z, wv, uu, xo],
        [ca.jacobian(z_next, z), ca.jacobian(z_next, wv), ca.jacobian(y, z), ca.jacobian(y, wv)],
    ).map(n, "thread", 2)
    A, B, C, D = (np.asarray(v) for v in parts(states, np.tile(w[:, None], (1, n)), u, x_other))
    A, B = A.reshape(nz, n, nz).transpose(1, 0, 2), B.reshape(nz, n, kw).transpose(1, 0, 2)
    C, D = C.reshape(6, n, nz).transpose(1, 0, 2), D.reshape(6, n, kw).transpose(1, 0, 2)
    out = np.zeros((n, 6, k))
    for r, (a, b) in enumerate(oe.runs):
        sens = np.zeros((nz, k))
        sens[:, kw + n_bias + r * nz : kw + n_bias + (r + 1) * nz] = np.eye(nz)
        for j in range(a * m, b * m):
            out[j] = C[j] @ sens
            out[j, :, :kw] += D[j]
            sens = A[j] @ sens
            sens[:, :kw] += B[j]
    out[:, 3:6, kw : kw + 3] = np.eye(3)  # the gyro offsets
    if accel_bias:  # the accelerometer's
        out[:, 0:3, kw + 3 : kw + 6] = np.eye(3)
    return out
