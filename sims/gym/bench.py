"""The rows of ``quadgen bench`` for the Gymnasium environments (called by
:func:`quadgen.sims.benchmark.run_benchmark`), each measured in the same run:

* ``QuadrotorVectorEnv`` at N = :data:`BENCH_ENVS`, on 1 thread and on the process's cores
  (the row gives the faster, its note the other: on a machine shared with other jobs a second
  thread may wait for its core and slow the step down), under uniformly
  random actions (Gymnasium's own benchmark, ``gymnasium.utils.performance``, steps with
  ``action_space.sample()``): an untrained agent, whose episodes end within a second or two,
  so autoresets are part of the count; against the target of :data:`TARGET_ENV_STEPS`;
* the same vector env under the Monte Carlo's nominal LQR (a policy that hovers: episodes run
  to the time limit), the regime of a trained agent: one whole episode and the step that
  autoresets every environment, timed once;
* the single ``QuadrotorEnv`` (``step`` from Python, random actions, resets included);
* the per-step CasADi call an environment written on CasADi would make: ``n_sub`` calls of
  ``casadi.Function`` ``step_p`` per env-step (its observation, reward and resets not counted).

Env-steps per second are the best of :data:`ROUNDS` rounds (random actions: after
:data:`WARMUP_STEPS` steps, when the autoresets have reached their steady rate).  Without the gym extra, ``run_benchmark`` says so in one row and checks no target.
"""

from __future__ import annotations

import time

import numpy as np

from quadgen.model.extras import usable_cores

BENCH_ENVS = 4096
TARGET_ENV_STEPS = 1_000_000  # env-steps/s of the vector env at N = BENCH_ENVS (issue 21)
ROUNDS = 5
ROUND_STEPS = 20  # vector steps per round
WARMUP_STEPS = 100  # vector steps before the rounds: random actions end an episode in about 40


def _best_rate(step, work_per_call: int, calls: int, rounds: int = ROUNDS) -> float:
    """The best of ``rounds`` of ``calls`` calls of ``step()``, as work per second."""
    best = np.inf
    for _ in range(rounds):
        t0 = time.perf_counter()
        for _ in range(calls):
            step()
        best = min(best, time.perf_counter() - t0)
    return work_per_call * calls / best


def gym_rows(report, params, n: int = BENCH_ENVS) -> None:
    """Add the rows of the module docstring to ``report`` (a BenchReport) for ``params``."""
    from quadgen.gym import QuadrotorEnv, QuadrotorVectorEnv

    cores = usable_cores()
    rates, resets = {}, {}
    for threads in sorted({1, cores}):
        vec = QuadrotorVectorEnv(n, params=params, threads=threads)
        batch = vec._batch
        plant = batch.plant
        rng = np.random.default_rng(0)
        state = {"obs": vec.reset(seed=1)[0], "ended": 0, "steps": 0}

        def step(policy, vec=vec, state=state) -> None:
            obs, _, terminated, truncated, _ = vec.step(policy(state["obs"]))
            state["obs"] = obs
            state["ended"] += int(np.count_nonzero(terminated | truncated))
            state["steps"] += 1

        def random_actions(obs, rng=rng, nu=plant.nu):
            return rng.uniform(-1.0, 1.0, (n, nu))

        lqr = vec.lqr_actions

        for _ in range(WARMUP_STEPS):
            step(random_actions)
        state["ended"] = state["steps"] = 0
        rates["random", threads] = _best_rate(lambda: step(random_actions), n, ROUND_STEPS)
        resets["random"] = state["ended"] / max(1, state["steps"])
        # the LQR: one whole episode (every vehicle hovers to the time limit) and the step that
        # autoresets them all, timed once
        state["obs"] = vec.reset(seed=1)[0]
        state["ended"] = state["steps"] = 0
        episode = vec.options.max_steps + 1
        rates["lqr", threads] = _best_rate(lambda lqr=lqr: step(lqr), n, episode, rounds=1)
        resets["lqr"] = state["ended"] / max(1, state["steps"])
        vec.close()
    threads = max((t for _, t in rates), key=lambda t: rates["random", t])  # the faster of 1 and all cores
    other = {t for _, t in rates} - {threads}
    rates["random"], rates["lqr"] = rates["random", threads], rates["lqr", threads]

    single = QuadrotorEnv(params=params)
    single.reset(seed=0)
    single.action_space.seed(0)

    def single_step() -> None:
        *_, terminated, truncated, _ = single.step(single.action_space.sample())
        if terminated or truncated:
            single.reset()

    single_rate = _best_rate(single_step, 1, 500)
    single.close()

    fns = plant.functions
    step_s, n_sub = batch.randomization.step, batch.randomization.n_sub
    x, u, p = plant.x_trim.copy(), plant.u_trim.copy(), plant.cmodel.params_default
    x[:6] += 0.1  # away from the trim (no fast paths)

    def casadi_env_step() -> None:
        xk = x
        for _ in range(n_sub):
            xk = fns.step_p(xk, u, step_s, p)

    casadi_rate = _best_rate(casadi_env_step, 1, 2000)
    vector = rates["random"]
    note = f"N = {n:,}, {threads} thread(s), random actions: {resets['random']:.1f} autoresets per step"
    if other:
        (t,) = other
        note += f" ({t} thread(s): {rates['random', t]:,.0f})"
    report.add(
        f"gym: QuadrotorVectorEnv, N = {n:,}",
        vector,
        "env-steps/s",
        f"{vector / casadi_rate:,.0f} x CasADi step",
        note + f"; {vector / single_rate:,.0f} x the single env",
    )
    report.add(
        f"gym: QuadrotorVectorEnv, N = {n:,}, LQR policy",
        rates["lqr"],
        "env-steps/s",
        f"{rates['lqr'] / vector:.2f} x random actions",
        f"a policy that hovers: {resets['lqr']:.2f} autoresets per step",
    )
    report.add(
        "gym: single QuadrotorEnv.step",
        single_rate,
        "env-steps/s",
        f"{single_rate / casadi_rate:.2f} x CasADi step",
        "random actions, resets included",
    )
    report.add(
        "gym: casadi.Function step_p per env-step",
        casadi_rate,
        "env-steps/s",
        "1 (baseline)",
        f"{n_sub} call(s) of {step_s * 1e3:g} ms per control period, from Python; nothing else",
    )
    report.checks.append(
        (
            f"gym vector env >= {TARGET_ENV_STEPS:,} env-steps/s at N = {n:,}",
            vector >= TARGET_ENV_STEPS,
            f"{vector:,.0f} env-steps/s, random actions, {threads} thread(s) of {cores} core(s)",
        )
    )
