"""``QuadrotorVectorEnv``: N environments of :mod:`quadgen.gym.env` stepped together, each
control period in one batched C call, as a :class:`gymnasium.vector.VectorEnv`.

Gymnasium's conventions, as its ``SyncVectorEnv`` of N ``QuadrotorEnv`` has them (tests/test_gym.py
compares the two step by step):

- autoreset ``NextStep`` (``metadata["autoreset_mode"]``): the step after an episode ended
  resets that environment, ignores its action and returns its first observation with reward 0,
  terminated and truncated False;
- ``reset(seed=s)`` seeds environment i with s + i (a list seeds each), ``reset(seed=None)``
  keeps each environment's generator (a fresh one for an environment never seeded);
  ``np_random_seed`` is the tuple of the environments' seeds;
- each environment's episodes are a function of its seed only: not of N, of its neighbours,
  of the threads, or of where it sits in the batch.

The step: (A1) for all rows, one ``P_simulate_batch`` per thread
(:class:`~quadgen.gym.plant.BatchStepper`), then (O1), (R1), (T1), (T2) on arrays
(:class:`~quadgen.gym.batch.EpisodeBatch`); Python loops only over the generators of the
environments that reset.
"""

from __future__ import annotations

import numpy as np

from quadgen.model.errors import QuadgenError
from quadgen.model.extras import require, usable_cores

gym = require("gymnasium", "quadgen.gym")

from gymnasium.utils import seeding  # noqa: E402 - after the extra's check
from gymnasium.vector import AutoresetMode, VectorEnv  # noqa: E402
from gymnasium.vector.utils import batch_space  # noqa: E402

from quadgen.gym.batch import EpisodeBatch  # noqa: E402
from quadgen.gym.env import action_space, observation_space  # noqa: E402


def _count(value, what: str, where: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise QuadgenError(f"{where}: {what} = {value!r}: must be an integer >= 1")
    return int(value)


class QuadrotorVectorEnv(VectorEnv):
    """N vehicles flying a task (module docstring).

    Parameters
    ----------
    num_envs : int
        N >= 1.
    params, task, render_mode, **options
        As for :class:`~quadgen.gym.env.QuadrotorEnv`.
    threads : int, optional
        Threads of the batched C call (default: the cores of this process); the results do
        not depend on it.
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(
        self,
        num_envs: int = 1,
        params=None,
        task: str = "hover",
        threads: int | None = None,
        render_mode: str | None = None,
        **options,
    ):
        where = f"quadgen/{task.capitalize() if isinstance(task, str) else task}-v0"
        self.render_mode = render_mode  # kept, as Gymnasium asks; there is nothing to render
        self.num_envs = _count(num_envs, "num_envs", where)
        threads = usable_cores() if threads is None else _count(threads, "threads", where)
        self._batch = EpisodeBatch(params, task, options, self.num_envs, threads, where)
        self.single_observation_space = observation_space(self._batch.observation_size)
        self.single_action_space = action_space(self._batch.plant.nu)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._rngs: list[np.random.Generator | None] = [None] * self.num_envs
        self._seeds: list[int | None] = [None] * self.num_envs
        self._autoreset = np.zeros(self.num_envs, dtype=bool)
        self._started = False

    @property
    def plant(self):
        return self._batch.plant

    @property
    def options(self):
        return self._batch.options

    def lqr_actions(self, observations) -> np.ndarray:
        """A policy that hovers, for every environment: the Monte Carlo's nominal LQR
        u = clip(u* - K e) of each observation's error state, as actions (N, nu)."""
        return self._batch.lqr_actions(np.asarray(observations, dtype=float))

    @property
    def states(self) -> np.ndarray:
        """The states (N, nx) (a copy)."""
        return self._batch.x.copy()

    @property
    def parameters(self) -> np.ndarray:
        """The runtime parameters (N, np) of the episodes (a copy)."""
        return self._batch.params.copy()

    @property
    def np_random_seed(self) -> tuple[int, ...]:
        """The seed of each environment's generator (one drawn at random for an unseeded one)."""
        for i in range(self.num_envs):
            self._generator(i)
        return tuple(self._seeds)

    def _generator(self, i: int) -> np.random.Generator:
        if self._rngs[i] is None:
            self._rngs[i], self._seeds[i] = seeding.np_random()
        return self._rngs[i]

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict | None = None):
        if seed is None:
            seeds = [None] * self.num_envs
        elif isinstance(seed, int):
            seeds = [seed + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"seed: a list of {len(seeds)} seeds for num_envs = {self.num_envs}")
        rows = self._rows_to_reset(options)
        for i, s in enumerate(seeds):
            if s is not None:
                self._rngs[i], self._seeds[i] = seeding.np_random(s)
        self._batch.reset_rows(rows, [self._generator(int(i)) for i in rows])
        self._autoreset[rows] = False
        self._started = True
        return self._batch.observations(), {}

    def _rows_to_reset(self, options: dict | None) -> np.ndarray:
        """Every environment, or those of ``options["reset_mask"]`` (Gymnasium's partial reset:
        a bool array of num_envs; the others keep their episodes, which needs a reset before)."""
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        if options:
            raise QuadgenError(
                f"reset: unknown option(s) {', '.join(map(repr, options))}; the vector env takes reset_mask"
            )
        if mask is None:
            return np.arange(self.num_envs)
        mask = np.asarray(mask)
        if mask.shape != (self.num_envs,) or mask.dtype != np.bool_:
            raise QuadgenError(f"reset: reset_mask must be a bool array of num_envs = {self.num_envs}, not {mask!r}")
        if not self._started and not mask.all():
            raise QuadgenError("reset: the first reset starts every environment (reset_mask all True, or none)")
        return np.flatnonzero(mask)

    def step(self, actions):
        if not self._started:
            raise gym.error.ResetNeeded("call reset before step")
        obs, reward, terminated, truncated = self._batch.step(actions)
        restart = np.flatnonzero(self._autoreset)
        if restart.size:
            batch = self._batch
            batch.reset_rows(restart, [self._generator(int(i)) for i in restart])
            obs[restart] = batch.observe(batch.x[restart], batch.goal[restart], batch.previous[restart])
            reward[restart] = 0.0
            terminated[restart] = False
            truncated[restart] = False
        self._autoreset = terminated | truncated
        return obs, reward, terminated, truncated, {}

    def close_extras(self, **kwargs) -> None:
        self._batch.close()
