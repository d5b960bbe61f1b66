"""n episodes of one task on one plant, as arrays: what :class:`~quadgen.gym.env.QuadrotorEnv`
(n = 1) and :class:`~quadgen.gym.vector.QuadrotorVectorEnv` (n = num_envs) both step, so that
one environment of the vector env is the single environment, bit for bit.

:meth:`EpisodeBatch.step` is the task of :mod:`quadgen.gym.task` on every row at once: the
action map (A1), one batched C call (:class:`~quadgen.gym.plant.BatchStepper`), the
observation (O1), the reward (R1), the termination (T1) and the truncation (T2); no Python loop
over rows except over the rows whose state turned non-finite.  :meth:`EpisodeBatch.reset_row`
starts one row's episode from its own generator (:mod:`quadgen.gym.randomization`).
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

    def reset_row(self, i: int, rng: np.random.Generator) -> None:
        """Start row i's episode: a vehicle and an upset drawn from ``rng``, then the waypoint's
        goal (x, y, z uniform in +-goal_range about the trim), a_{-1} = a*, k = 0."""
        p, x0 = self.randomization.draw(rng)
        self.params[i] = p
        self.x[i] = x0
        self.goal[i] = self.plant.x_trim
        if self.task == "waypoint":
            r = self.options.goal_range
            self.goal[i, self.position_states] += rng.uniform(-r, r, 3)
        self.previous[i] = self.a_trim
        self.steps[i] = 0

    def observe(self, x: np.ndarray, goal: np.ndarray, previous: np.ndarray) -> np.ndarray:
        """(O1) for rows x (m, nx), goals (m, nx), previous actions (m, nu): (m, size)."""
        parts = [self.plant.error(x, goal), self.plant.body_rates(x)]
        if self.options.previous_action:
            parts.append(previous)
        return np.concatenate(parts, axis=1)

    def observations(self) -> np.ndarray:
        return self.observe(self.x, self.goal, self.previous)

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(observations (n, size), rewards (n,), terminated (n,), truncated (n,)) after one
        control period of every row under ``actions`` (n, nu), each clipped to [-1, 1]."""
        a = np.clip(np.asarray(actions, dtype=float).reshape(self.n, self.plant.nu), -1.0, 1.0)
        u = self.plant.inputs_of_actions(a)
        x_next, stopped = self.stepper.advance(self.x, u, self.params)
        plant, options = self.plant, self.options
        e = plant.error(x_next, self.goal)
        parts = [e, plant.body_rates(x_next)]
        if options.previous_action:
            parts.append(a)
        obs = np.concatenate(parts, axis=1)
        done = terminated(e, plant.tilt_cosine(x_next), stopped, self.position_columns, options)
        cost = quadratic_cost(e, a, self.weights, self.a_trim, options.action_weight)
        reward = np.where(done, 0.0, options.alive_bonus) - cost
        self.x = x_next
        self.previous = a
        self.steps += 1
        truncated = self.steps >= options.max_steps
        return obs, reward, done, truncated

    def close(self) -> None:
        self.stepper.close()
