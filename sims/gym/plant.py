"""The plant the environments fly: a parameter set's generated C, compiled once per process, and
the NumPy functions of the state that the observation, the reward and the termination read.

What is flown (as the lqr study flies it, :func:`quadgen.sims.lqr_hover._flight_params`)
    The parameter set with inputs that have box limits (wrench inputs are flown as rotor speeds,
    whose limits are physical) in double precision.  Its C is :func:`compile_model`'s (the
    pipeline of ``quadgen build``, :func:`quadgen.codegen.pipeline.generate`: the hover trim at
    the origin, yaw 0), compiled into the content-addressed cache; :func:`plant_for` keeps one
    :class:`Plant` per parameter set and process, so a second environment on the same file
    compiles and derives nothing.

The batched step (:class:`BatchStepper`)
    n vehicles, each with its own state x_i, input u_i held over one control period, and runtime
    parameters p_i (``P_params``), are advanced by one call of ``P_simulate_batch`` per slice of
    rows with ``n_steps = n_sub`` RK4 steps of ``step`` seconds: no Python loop over vehicles.
    The call goes to the plant's library through a ctypes binding of its own that takes the
    addresses of buffers allocated once (``CModel.simulate_batch`` allocates, checks and copies
    on every call, which at thousands of vehicles costs more than the step); the slices run on
    a pool of threads that lives as long as the environment (the C releases the GIL).  Each
    vehicle's result is ``P_simulate_p``'s bit for bit whatever the slicing (``P_batch.h``).

The state functions, vectorised over rows (n, nx), from the model's own definitions
    - :meth:`Plant.error`: e = x (-) x_ref, the error state of ``P_state_error``
      (:func:`quadgen.codegen.linearize.state_error_function`): x - x_ref in the Euler forms;
      in the quaternion form the attitude entries are delta = 2 sgn(w_e) vec(q_e), q_e =
      q_ref* q (the Hamilton product of :func:`quadgen.model.frames.quaternion_product`).
    - :meth:`Plant.body_rates`: omega [rad/s] in body axes, the form's ``body_rates`` (W(phi,
      theta) eta_dot in the Euler forms, the rate states in the quaternion form).
    - :meth:`Plant.tilt_cosine`: R_33 = z_B . z_I, the cosine of the angle between the body's
      thrust axis and the vertical, the form's attitude matrix.

    Each is a SymPy expression of the model turned into NumPy by ``sympy.lambdify``;
    tests/test_gym.py checks them against the C's ``P_state_error`` and CasADi's
    ``attitude_function``.
"""

from __future__ import annotations

import ctypes
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from quadgen.codegen.c_runtime import BATCH_DONE, CModel
from quadgen.codegen.compiled import compile_functions
from quadgen.codegen.linearize import error_states
from quadgen.codegen.pipeline import generate
from quadgen.model.errors import QuadgenError
from quadgen.model.parameters import Parameters
from quadgen.model.signals import SignalKind


@dataclass(frozen=True)
class Plant:
    """A compiled model and its state functions (module docstring).

    Attributes
    ----------
    params : Parameters
        The set flown (box-limited inputs, double).
    functions : ModelFunctions
        Its CasADi functions (``functions.model`` the derived model).
    trim : TrimResult
        Its hover trim (the C's constants).
    cmodel : CModel
        Its generated C, compiled.
    x_trim, u_trim : np.ndarray
        The hover trim (nx,), (nu,) the C holds.
    u_min, u_max : np.ndarray
        The actuator limits (nu,): [0, Omega_max(V_nom)] rad/s, or [0, V_nom] V in voltage mode.
    max_stable_dt : float
        [s] the largest stable RK4 step at hover (inf where the linearisation has no stable
        pole to limit it).
    """

    params: Parameters
    functions: object
    trim: object
    cmodel: CModel
    x_trim: np.ndarray
    u_trim: np.ndarray
    u_min: np.ndarray
    u_max: np.ndarray
    max_stable_dt: float

    @property
    def model(self):
        return self.functions.model

    @property
    def nx(self) -> int:
        return self.model.nx

    @property
    def nu(self) -> int:
        return self.model.nu

    @property
    def ne(self) -> int:
        return self.cmodel.ne

    # --- the state functions ---------------------------------------------------------------
    def error(self, x: np.ndarray, x_ref: np.ndarray) -> np.ndarray:
        """e = x (-) x_ref (n, ne) for rows x (n, nx) and references x_ref (n, nx) or (nx,)."""
        return _error_of(self)(np.asarray(x, float), np.broadcast_to(np.asarray(x_ref, float), np.shape(x)))

    def rates_and_tilt(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(omega [rad/s] (n, 3) in body axes, R_33 = z_B . z_I (n,), the cosine of the thrust
        axis's tilt) of rows x (n, nx), in one pass (their common sines and cosines once)."""
        columns = np.ascontiguousarray(np.asarray(x, float).T)
        n = columns.shape[1]
        out = [v if isinstance(v, np.ndarray) else np.full(n, v, dtype=float) for v in _lambdified(self)[0](*columns)]
        return np.stack(out[:3], axis=1), out[3]

    def body_rates(self, x: np.ndarray) -> np.ndarray:
        """omega [rad/s] (n, 3) in body axes of rows x (n, nx)."""
        return self.rates_and_tilt(x)[0]

    def tilt_cosine(self, x: np.ndarray) -> np.ndarray:
        """R_33 = z_B . z_I (n,) of rows x (n, nx): cos of the tilt of the thrust axis."""
        return self.rates_and_tilt(x)[1]

    def with_attitudes(self, x: np.ndarray, angles: np.ndarray) -> np.ndarray:
        """Rows x (m, nx) with the attitude of the ZYX angles (m, 3) [rad] (in place, returned):
        :meth:`QuadrotorModel.with_attitude` on arrays (the angle states, or q = q_z q_y q_x of
        :func:`quadgen.model.frames.euler_to_quaternion`)."""
        model = self.model
        quaternion = list(model.state_indices(SignalKind.ATTITUDE_QUATERNION))
        angles = np.asarray(angles, float)
        if quaternion:
            q = _lambdified(self)[3]
            for column, f in zip(quaternion, q):
                x[:, column] = f(angles[:, 0], angles[:, 1], angles[:, 2])
        else:
            for j, axis in enumerate("xyz"):
                x[:, model.state_index_of(SignalKind.ANGLE, axis=axis)] = angles[:, j]
        return x

    def physical_rows(self, p: np.ndarray) -> np.ndarray:
        """Whether each row of the parameters p (m, np) passes ``P_params_check`` (the rules of
        :func:`quadgen.codegen.functions.check_parameter_vector`, as the Monte Carlo's
        ``physical``), (m,) bool.  One C call per row, through a binding of its own that takes
        the row's address (the CModel's, with pointer arguments, costs more than the check)."""
        p = np.ascontiguousarray(p, dtype=np.float64)
        check = _params_check(self)
        base, stride = p.ctypes.data, p.strides[0]
        return np.array([check(base + k * stride) == 0 for k in range(p.shape[0])], dtype=bool)

    def position_error_columns(self) -> list[int]:
        """The entries x, y, z of the error state (n, ne) that are the position error [m]."""
        entries = error_states(self.model)
        return [
            k
            for k, (_, _, i) in enumerate(entries)
            if i is not None and self.model.states[i].kind is SignalKind.POSITION
        ]

    def position_states(self) -> list[int]:
        """The state indices of x, y, z."""
        return [self.model.state_index_of(SignalKind.POSITION, axis=a) for a in "xyz"]

    # --- inputs ----------------------------------------------------------------------------
    def inputs_of_actions(self, actions: np.ndarray) -> np.ndarray:
        """u = u_min + (a + 1) / 2 (u_max - u_min) (eq. A1 of docs/how-to/gym.md) for actions
        a (n, nu), clipped to [-1, 1] first."""
        a = np.clip(np.asarray(actions, float), -1.0, 1.0)
        return self.u_min + 0.5 * (a + 1.0) * (self.u_max - self.u_min)

    def actions_of_inputs(self, u: np.ndarray) -> np.ndarray:
        """The inverse of :meth:`inputs_of_actions`: a = 2 (u - u_min) / (u_max - u_min) - 1."""
        return 2.0 * (np.asarray(u, float) - self.u_min) / (self.u_max - self.u_min) - 1.0


_PLANTS: dict[str, Plant] = {}  # Parameters.fingerprint of the set flown -> Plant; one per process


def flight_parameters(params: Parameters) -> Parameters:
    """The set the environments fly, as the lqr study flies it: box-limited inputs, double."""
    from quadgen.sims.lqr_hover import _flight_params

    return _flight_params(params)


def plant_for(params: Parameters) -> Plant:
    """The :class:`Plant` of ``params`` (:func:`flight_parameters` of it), built once per process.

    Raises
    ------
    QuadgenError
        If the vehicle cannot hover within its actuator limits (the task needs a hover), the
        trim does not converge or the C does not compile.
    """
    flight = flight_parameters(params)
    key = flight.fingerprint
    if key not in _PLANTS:
        from quadgen.sims.lqr_hover import actuator_limits

        generated = generate(flight)
        if generated.no_hover is not None:
            raise QuadgenError(f"{flight.source}: no hover trim within the actuator limits: {generated.no_hover}")
        fns = generated.functions
        cmodel = compile_functions(fns, generated.trim, generated.lin)
        u_min, u_max = actuator_limits(flight, fns.model)
        _PLANTS[key] = Plant(
            flight,
            fns,
            generated.trim,
            cmodel,
            np.asarray(generated.trim.x, float),
            np.asarray(generated.trim.u, float),
            u_min,
            u_max,
            float(generated.lin.max_stable_dt),
        )
    return _PLANTS[key]


# --- the lambdified state functions, once per plant -----------------------------------------
_LAMBDIFIED: dict[int, tuple] = {}


def _lambdified(plant: Plant) -> tuple:
    """(the body rates and R_33 as one function (a list of 4), None, the quaternion product (4
    functions), Euler angles to quaternion (4)), NumPy functions of the nx state columns (the
    product: of the 8 components a0..a3, b0..b3; the quaternion: of phi, theta, psi)."""
    key = id(plant)
    if key not in _LAMBDIFIED:
        import sympy as sp

        from quadgen.model.frames import euler_to_quaternion, quaternion_product

        model = plant.model
        symbols = list(model.x)
        s = {sig.name: sig.symbol for sig in model.states}
        rates = model.form.body_rates(s)
        r33 = model.form.attitude_matrix(s)[2, 2]
        rates_tilt = sp.lambdify(symbols, [rates[0], rates[1], rates[2], r33], "numpy", cse=True)
        a, b = sp.symbols("a0:4", real=True), sp.symbols("b0:4", real=True)
        product = quaternion_product(a, b)
        product_fns = tuple(sp.lambdify([*a, *b], product[k], "numpy") for k in range(4))
        angles = sp.symbols("phi theta psi", real=True)
        q = euler_to_quaternion(*angles)
        quaternion_fns = tuple(sp.lambdify(angles, q[k], "numpy") for k in range(4))
        _LAMBDIFIED[key] = (rates_tilt, None, product_fns, quaternion_fns)
    return _LAMBDIFIED[key]


_ERRORS: dict[int, object] = {}
_CHECKS: dict[int, object] = {}


def _params_check(plant: Plant):
    """``P_params_check`` of the plant's library, bound to take an address (an int)."""
    if id(plant) not in _CHECKS:
        fn = getattr(ctypes.CDLL(str(plant.cmodel.library_path)), f"{plant.cmodel.prefix}_params_check")
        fn.argtypes, fn.restype = [ctypes.c_void_p], ctypes.c_int
        _CHECKS[id(plant)] = fn
    return _CHECKS[id(plant)]


def _error_of(plant: Plant):
    """The function (x (n, nx), x_ref (n, nx)) -> e (n, ne) of :meth:`Plant.error` (made once)."""
    if id(plant) not in _ERRORS:
        _ERRORS[id(plant)] = _make_error(plant)
    return _ERRORS[id(plant)]


def _make_error(plant: Plant):
    model = plant.model
    entries = error_states(model)
    quaternion = list(model.state_indices(SignalKind.ATTITUDE_QUATERNION))
    plain = [k for k, (_, _, i) in enumerate(entries) if i is not None]
    plain_states = [i for _, _, i in entries if i is not None]
    deltas = [k for k, (_, _, i) in enumerate(entries) if i is None]
    product_fns = _lambdified(plant)[2]

    if not quaternion and plain_states == list(range(model.nx)):

        def difference(x: np.ndarray, x_ref: np.ndarray) -> np.ndarray:
            return x - x_ref  # the Euler forms: e = x - x_ref, entry by entry

        return difference

    def error(x: np.ndarray, x_ref: np.ndarray) -> np.ndarray:
        e = np.empty((x.shape[0], len(entries)))
        e[:, plain] = x[:, plain_states] - x_ref[:, plain_states]
        if quaternion:
            q, r = x[:, quaternion].T, x_ref[:, quaternion].T
            conj = (r[0], -r[1], -r[2], -r[3])
            q_e = [np.broadcast_to(f(*conj, *q), x.shape[:1]) for f in product_fns]
            sign = np.copysign(2.0, q_e[0])
            for k, column in zip(deltas, q_e[1:]):
                e[:, k] = sign * column
        return e

    return error


# --- the batched C step ------------------------------------------------------------------------
class BatchStepper:
    """n vehicles advanced by one control period, one ``P_simulate_batch`` call per slice of
    rows (module docstring): ``n_sub`` RK4 steps of ``step`` [s] with each vehicle's input held.

    The rows are split into ``threads`` contiguous slices (:attr:`slices`); :meth:`map` runs a
    function of a slice on each, in a pool of threads that lives until :meth:`close`, so that
    the work on a slice's results (NumPy, which releases the GIL on arrays as the C call does)
    runs in parallel too.  Buffers are allocated once for n.  A vehicle's result does not
    depend on the slicing.
    """

    def __init__(self, plant: Plant, n: int, step: float, n_sub: int, threads: int = 1):
        self.plant, self.n, self.step, self.n_sub = plant, n, float(step), int(n_sub)
        self.threads = max(1, min(int(threads), n))
        nx, nu = plant.nx, plant.nu
        self._u = np.empty((n, self.n_sub, nu))
        self._out = np.empty((n, self.n_sub + 1, nx))
        self._status = np.empty(n, dtype=np.intc)
        self._x0 = np.empty((n, nx))
        # P_simulate_batch of the plant's library, bound to take addresses (ints): the buffers
        # never move, so each slice's addresses are computed once
        fn = getattr(ctypes.CDLL(str(plant.cmodel.library_path)), f"{plant.cmodel.prefix}_simulate_batch")
        address = ctypes.c_void_p
        fn.argtypes = [ctypes.c_int, address, address, ctypes.c_int, ctypes.c_double, address, address, address]
        fn.restype = ctypes.c_int
        self._fn = fn
        bounds = np.linspace(0, n, self.threads + 1).astype(int)
        self.slices = [(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:]) if b > a]
        self._addresses = {
            (lo, hi): tuple(buf[lo:hi].ctypes.data for buf in (self._x0, self._u, self._out, self._status))
            for lo, hi in self.slices
        }
        self._pool = ThreadPoolExecutor(max_workers=len(self.slices)) if len(self.slices) > 1 else None

    def map(self, work) -> None:
        """``work(lo, hi)`` for every slice of rows, in parallel where there are threads."""
        if self._pool is None:
            for lo, hi in self.slices:
                work(lo, hi)
        else:
            for _ in self._pool.map(lambda bounds: work(*bounds), self.slices):
                pass  # re-raises a slice's exception here

    def advance(self, lo: int, hi: int, x: np.ndarray, u: np.ndarray, params: np.ndarray):
        """(x_next (m, nx), stopped (m,) bool) of rows lo..hi after one control period from x
        (m, nx) under u (m, nu) held, at the parameters (m, np) (C-contiguous float64).

        A vehicle whose RK4 steps gave a non-finite state is *stopped*: its x_next is the last
        finite state of the period (``P_simulate_batch`` stops that trajectory there).
        """
        if not params.flags.c_contiguous or params.dtype != np.float64:
            raise ValueError("params must be a C-contiguous float64 array (m, np)")
        x0, us, out, status = self._x0[lo:hi], self._u[lo:hi], self._out[lo:hi], self._status[lo:hi]
        x0[...] = x
        us[...] = u[:, None, :]
        x0_at, u_at, out_at, status_at = self._addresses[(lo, hi)]
        code = self._fn(hi - lo, x0_at, u_at, self.n_sub, self.step, params.ctypes.data, out_at, status_at)
        if code != 0:
            self.plant.cmodel._check_p(code, "simulate_batch")
        x_next = out[:, -1].copy()
        stopped = status != BATCH_DONE
        for i in np.flatnonzero(stopped):  # only the vehicles whose state turned non-finite
            x_next[i] = out[i, int(status[i])]
        return x_next, stopped

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None
