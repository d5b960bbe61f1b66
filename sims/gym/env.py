"""``QuadrotorEnv``: one quadrotor (any parameter file and configuration) on its generated C, as a
:class:`gymnasium.Env`; the task is :mod:`quadgen.gym.task`'s (docs/how-to/gym.md).

``gymnasium.make("quadgen/Hover-v0", params="my_vehicle.toml")`` (after ``import quadgen.gym``)
or ``QuadrotorEnv(params=..., task="hover" | "waypoint", **options)``.  Its step is one row of
:class:`~quadgen.gym.batch.EpisodeBatch`, the same code the vector env runs, so the single env
and any one environment of :class:`~quadgen.gym.vector.QuadrotorVectorEnv` (seeded alike) give
the same episode bit for bit.
"""

from __future__ import annotations

import numpy as np

from quadgen.model.extras import require

gym = require("gymnasium", "quadgen.gym")
spaces = gym.spaces

from quadgen.gym.batch import EpisodeBatch  # noqa: E402 - after the extra's check


def observation_space(size: int):
    """Box(-inf, inf, (size,), float64): the error state, body rates and previous action (O1)."""
    return spaces.Box(-np.inf, np.inf, (size,), dtype=np.float64)


def action_space(nu: int):
    """Box(-1, 1, (nu,), float32): normalised actuator commands (A1)."""
    return spaces.Box(-1.0, 1.0, (nu,), dtype=np.float32)


class QuadrotorEnv(gym.Env):
    """One vehicle flying a task (module docstring).

    Parameters
    ----------
    params : str, Path, Parameters or None
        A parameter file, a preset name (``"hexa"``, ``"preset:aero"``) or Parameters; None is
        the default preset.
    task : str
        ``"hover"`` or ``"waypoint"``.
    render_mode : str, optional
        Kept as Gymnasium asks (callers such as stable-baselines3's ``make_vec_env`` pass
        ``"rgb_array"``); the environments render nothing (``metadata["render_modes"]`` is
        empty, and ``gymnasium.make`` warns about any other mode).
    **options
        The task's options (:class:`~quadgen.gym.task.TaskOptions`): control period, time
        limit, box, tilt limit, weights, spread, upset, ...
    """

    metadata = {"render_modes": []}

    def __init__(self, params=None, task: str = "hover", render_mode: str | None = None, **options):
        where = f"quadgen/{task.capitalize() if isinstance(task, str) else task}-v0"
        self.render_mode = render_mode  # kept, as Gymnasium asks; there is nothing to render
        self._batch = EpisodeBatch(params, task, options, 1, 1, where)
        self.observation_space = observation_space(self._batch.observation_size)
        self.action_space = action_space(self._batch.plant.nu)
        self._started = False

    @property
    def plant(self):
        """The :class:`~quadgen.gym.plant.Plant` flown (its model, C, trim and limits)."""
        return self._batch.plant

    @property
    def options(self):
        """The task's :class:`~quadgen.gym.task.TaskOptions`."""
        return self._batch.options

    @property
    def state(self) -> np.ndarray:
        """The state x (nx,) (a copy)."""
        return self._batch.x[0].copy()

    @property
    def parameters(self) -> np.ndarray:
        """This episode's runtime parameters (np,) in ``model.parameters`` order (a copy)."""
        return self._batch.params[0].copy()

    @property
    def goal(self) -> np.ndarray:
        """x_g (nx,), the goal state (a copy)."""
        return self._batch.goal[0].copy()

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._batch.reset_rows([0], [self.np_random])
        self._started = True
        return self._batch.observations()[0], {}

    def step(self, action):
        if not self._started:
            raise gym.error.ResetNeeded("call reset before step")
        obs, reward, terminated, truncated = self._batch.step(np.asarray(action, dtype=float).reshape(1, -1))
        return obs[0], float(reward[0]), bool(terminated[0]), bool(truncated[0]), {}

    def lqr_action(self, observation) -> np.ndarray:
        """A policy that hovers, the baseline to compare a learned one with: the Monte Carlo's
        nominal LQR u = clip(u* - K e) of the observation's error state, as an action (nu,)."""
        return self._batch.lqr_actions(np.asarray(observation, dtype=float))[0]

    def close(self) -> None:
        self._batch.close()
