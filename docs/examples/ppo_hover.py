"""PPO (stable-baselines3) on quadgen/Hover-v0: docs/how-to/gym.md, "Train PPO".

Needs the rl extra (``pip install 'quadgen[rl]'``: stable-baselines3 and torch); not run by the
tests.  Prints the training's wall time and the mean return of the trained policy (deterministic
actions) on 20 randomised vehicles it never saw, beside the zero action's and the nominal
LQR's on the same vehicles.

    python ppo_hover.py [TIMESTEPS]     # default 200,000 env-steps
"""

import sys
import time

import numpy as np
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env

import quadgen.gym  # noqa: F401 - registers quadgen/Hover-v0
from quadgen.gym import QuadrotorEnv

TIMESTEPS = int(sys.argv[1]) if len(sys.argv) > 1 else 200_000
OPTIONS = dict(time_limit=3.0)  # 300 control steps of 10 ms per episode


def mean_return(policy, episodes: int = 20, first_seed: int = 10_000) -> float:
    """The mean return of ``policy(env, obs) -> action`` over ``episodes`` seeded episodes."""
    env = QuadrotorEnv(**OPTIONS)
    total = 0.0
    for i in range(episodes):
        obs, _ = env.reset(seed=first_seed + i)
        done = False
        while not done:
            obs, reward, terminated, truncated, _ = env.step(policy(env, obs))
            total += reward
            done = terminated or truncated
    env.close()
    return total / episodes


def lqr(env, obs):
    """The Monte Carlo's nominal LQR, u = clip(u* - K e), as an action."""
    return env.lqr_action(obs)


if __name__ == "__main__":
    train = make_vec_env("quadgen/Hover-v0", n_envs=8, seed=0, env_kwargs=OPTIONS)
    model = PPO("MlpPolicy", train, n_steps=512, batch_size=256, gamma=0.99, seed=0, device="cpu", verbose=0)
    t0 = time.perf_counter()
    model.learn(total_timesteps=TIMESTEPS)
    seconds = time.perf_counter() - t0
    trained = mean_return(lambda env, obs: model.predict(obs, deterministic=True)[0])
    zero = mean_return(lambda env, obs: np.zeros(env.action_space.shape, np.float32))
    print(f"PPO: {TIMESTEPS:,} env-steps in {seconds:.0f} s")
    print(f"mean return on 20 new vehicles: PPO {trained:.1f}, zero action {zero:.1f}, LQR {mean_return(lqr):.1f}")
    print("(at most 300: the alive bonus 1 per step over the 3 s time limit)")
