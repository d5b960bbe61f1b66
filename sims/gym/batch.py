"""n episodes of one task on one plant, as arrays: what :class:`~quadgen.gym.env.QuadrotorEnv`
(n = 1) and :class:`~quadgen.gym.vector.QuadrotorVectorEnv` (n = num_envs) both step, so that
one environment of the vector env is the single environment, bit for bit.

:meth:`EpisodeBatch.step` is the task of :mod:`quadgen.gym.task` on every row at once: the
action map (A1), one batched C call (:class:`~quadgen.gym.plant.BatchStepper`), the
observation (O1), the reward (R1), the termination (T1) and the truncation (T2); no Python loop
over rows except over the rows whose state turned non-finite.  :meth:`EpisodeBatch.reset_rows`
starts rows' episodes, each from its own generator (:mod:`quadgen.gym.randomization`).
"""

from __future__ import annotations

import numpy as np

from quadgen.gym.plant import BatchStepper, Plant, plant_for
from quadgen.gym.randomization import Randomization
from quadgen.gym.task import TaskOptions, error_weights, quadratic_cost, task_options, terminated
from quadgen.model.errors import QuadgenError
from quadgen.model.parameters import Parameters


def load_plant(params, where: str) -> Plant:
    """The plant of ``params``: None (the default preset), a preset name or ``preset:NAME``, a
    parameter file's path, or a :class:`~quadgen.model.parameters.Parameters`.

    Raises
    ------
    QuadgenError
        One line naming the file, key and value of a bad parameter file (the loader's message).
    """
    if not isinstance(params, Parameters):
        from quadgen.codegen.options import load_checked

        if params is not None and not isinstance(params, (str, bytes)) and not hasattr(params, "__fspath__"):
            raise QuadgenError(
                f"{where}: params = {params!r}: must be a parameter file's path, a preset name or Parameters"
            )
        params = load_checked(params)
    return plant_for(params)


class EpisodeBatch:
    """The state of n episodes (module docstring).

    Attributes (rows are episodes)
    ------------------------------
    x : (n, nx) the states;  params : (n, np) the runtime parameters;  goal : (n, nx) x_g;
    previous : (n, nu) a_{k-1};  steps : (n,) k, the control steps taken.
    """

    def __init__(self, params, task: str, options: dict, n: int, threads: int, where: str):
        self.task = task
        self.options: TaskOptions = task_options(task, options, where)
        self.plant = load_plant(params, where)
        self.randomization = Randomization(self.plant, self.options, where)
        plant = self.plant
        self.n = n
        self.stepper = BatchStepper(plant, n, self.randomization.step, self.randomization.n_sub, threads)
        self.a_trim = plant.actions_of_inputs(plant.u_trim)
        self.weights = error_weights(plant.model, self.options)
        self.position_columns = plant.position_error_columns()
        self.position_states = plant.position_states()
        self.x = np.tile(plant.x_trim, (n, 1))
        self.params = np.ascontiguousarray(np.tile(plant.cmodel.params_default, (n, 1)))
        self.goal = np.tile(plant.x_trim, (n, 1))
        self.previous = np.tile(self.a_trim, (n, 1))
        self.steps = np.zeros(n, dtype=np.int64)

    @property
    def observation_size(self) -> int:
        """ne + 3 (+ nu with ``previous_action``): the length of (O1)."""
        return self.plant.ne + 3 + (self.plant.nu if self.options.previous_action else 0)

    @property
    def control_period(self) -> float:
        return self.options.control_period

    def reset_rows(self, rows, rngs) -> None:
        """Start the episodes of ``rows``, each from its own generator (``rngs``, in the same
        order): a vehicle and an upset (:meth:`Randomization.draw`), then the waypoint's goal
        (x, y, z uniform in +-goal_range about the trim), a_{-1} = a*, k = 0."""
        rows = np.asarray(rows, dtype=np.intp)
        p, x0 = self.randomization.draw(rngs)
        self.params[rows] = p
        self.x[rows] = x0
        self.goal[rows] = self.plant.x_trim
        if self.task == "waypoint":
            r = self.options.goal_range
            offsets = np.array([rng.uniform(-r, r, 3) for rng in rngs]).reshape(len(rows), 3)
            self.goal[np.ix_(rows, self.position_states)] += offsets
        self.previous[rows] = self.a_trim
        self.steps[rows] = 0

    def observe(self, x: np.ndarray, goal: np.ndarray, previous: np.ndarray) -> np.ndarray:
        """(O1) for rows x (m, nx), goals (m, nx), previous actions (m, nu): (m, size)."""
        parts = [self.plant.error(x, goal), self.plant.rates_and_tilt(x)[0]]
        if self.options.previous_action:
            parts.append(previous)
        return np.concatenate(parts, axis=1)

    def observations(self) -> np.ndarray:
        return self.observe(self.x, self.goal, self.previous)

    def lqr_actions(self, obs: np.ndarray) -> np.ndarray:
        """The Monte Carlo's nominal LQR, u = clip(u* - K e, u_min, u_max), as normalised actions
        (m, nu) of observations (m, size): e is the observation's error state (O1), K the gain of
        the plan's design (:mod:`quadgen.sims.montecarlo`), u* the trim's inputs."""
        plant, gain = self.plant, self.randomization.design.K
        errors = np.atleast_2d(obs)[:, : plant.ne]
        return plant.actions_of_inputs(np.clip(plant.u_trim - errors @ gain.T, plant.u_min, plant.u_max))

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(observations (n, size), rewards (n,), terminated (n,), truncated (n,)) after one
        control period of every row under ``actions`` (n, nu), each clipped to [-1, 1].

        Each slice of rows of the stepper (one per thread) runs the C and then (O1), (R1), (T1)
        on its rows; every operation is row by row, so a row's result does not depend on the
        slicing."""
        plant, options = self.plant, self.options
        a = np.clip(np.asarray(actions, dtype=float).reshape(self.n, plant.nu), -1.0, 1.0)
        u = plant.inputs_of_actions(a)
        ne = plant.ne
        obs = np.empty((self.n, self.observation_size))
        reward, done = np.empty(self.n), np.empty(self.n, dtype=bool)
        x_next = np.empty_like(self.x)

        def work(lo: int, hi: int) -> None:
            x, stopped = self.stepper.advance(lo, hi, self.x[lo:hi], u[lo:hi], self.params[lo:hi])
            e = plant.error(x, self.goal[lo:hi])
            omega, tilt_cosine = plant.rates_and_tilt(x)
            obs[lo:hi, :ne] = e
            obs[lo:hi, ne : ne + 3] = omega
            if options.previous_action:
                obs[lo:hi, ne + 3 :] = a[lo:hi]
            cost = quadratic_cost(e, a[lo:hi], self.weights, self.a_trim, options.action_weight)
            ended = terminated(e, cost, tilt_cosine, stopped, self.position_columns, options)
            reward[lo:hi] = np.where(ended, 0.0, options.alive_bonus) - cost
            done[lo:hi] = ended
            x_next[lo:hi] = x

        self.stepper.map(work)
        self.x = x_next
        self.previous = a
        self.steps += 1
        truncated = self.steps >= options.max_steps
        return obs, reward, done, truncated

    def close(self) -> None:
        self.stepper.close()
