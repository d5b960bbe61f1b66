"""quadgen.gym: Gymnasium environments on the generated C (docs/how-to/gym.md).

Importing this package registers, in Gymnasium's registry,

- ``quadgen/Hover-v0``: hold the hover trim after an upset;
- ``quadgen/Waypoint-v0``: fly to a goal drawn about the trim;

each with ``entry_point`` :class:`QuadrotorEnv` (``gymnasium.make``) and ``vector_entry_point``
:class:`QuadrotorVectorEnv` (``gymnasium.make_vec(id, num_envs=N)``: N environments in one C
call per step), and the keywords ``params=`` (a parameter file, a preset name or Parameters)
and the task's options (:class:`~quadgen.gym.task.TaskOptions`).

Gymnasium 1.x loads no plugins by itself (its entry-point discovery of ``gym.envs`` went with
gym 0.x), so the ids exist once this package is imported: ``import quadgen.gym`` first, or name
the module in the id, ``gymnasium.make("quadgen.gym:quadgen/Hover-v0")``, which imports it.
Needs the ``gym`` extra (``pip install 'quadgen[gym]'``).
"""

from __future__ import annotations

from quadgen.model.extras import require

gym = require("gymnasium", "quadgen.gym")

from quadgen.gym.env import QuadrotorEnv  # noqa: E402 - after the extra's check
from quadgen.gym.task import TASKS, TaskOptions  # noqa: E402
from quadgen.gym.vector import QuadrotorVectorEnv  # noqa: E402

ENV_IDS = {"hover": "quadgen/Hover-v0", "waypoint": "quadgen/Waypoint-v0"}

__all__ = ["ENV_IDS", "TASKS", "QuadrotorEnv", "QuadrotorVectorEnv", "TaskOptions", "register_environments"]


def register_environments() -> None:
    """Register the ids of :data:`ENV_IDS` (once; importing the package does it)."""
    for task, env_id in ENV_IDS.items():
        if env_id not in gym.envs.registry:
            gym.register(
                id=env_id,
                entry_point="quadgen.gym.env:QuadrotorEnv",
                vector_entry_point="quadgen.gym.vector:QuadrotorVectorEnv",
                kwargs={"task": task},
            )


register_environments()
