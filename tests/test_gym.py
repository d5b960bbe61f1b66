"""quadgen.gym (issue 21): the Gymnasium environments on the generated C.

Checked against independent computations: Gymnasium's own checker and its SyncVectorEnv (the
reference vectoriser) for the API, seeding and autoreset; CasADi's step, error-state and attitude
functions and a hand formula for the dynamics, observation, reward and termination; the Monte
Carlo's draw_sample for the randomisation.  One plant per configuration for the whole session
(quadgen.gym.plant caches it by the parameters' fingerprint; the C goes to the run's cache).
"""

import math
import time

import gymnasium as gym  # the gym extra is in [test]
import numpy as np
import pytest

from helpers import DOUBLE_RTOL, write_params
from quadgen.gym import QuadrotorEnv, QuadrotorVectorEnv  # importing quadgen.gym registers the ids
from quadgen.model.errors import QuadgenError

QUATERNION = dict(rotation="quaternion", inputs="speed_command", frame="x")


def _params(**options):
    from quadgen.model import load_parameters

    base = load_parameters(options.pop("preset", None))
    return base.replace(**options) if options else base


@pytest.fixture(scope="module")
def hover():
    env = QuadrotorEnv()
    yield env
    env.close()


def test_the_lqr_baseline_is_the_closed_loop_law_of_the_states(hover):
    """lqr_action of an observation is sims.closed_loop's ClippedLqr of the state itself (its
    own error-state function, not the observation's), as a normalised action, to rounding."""
    from quadgen.codegen.linearize import state_error_function
    from quadgen.sims.closed_loop import ClippedLqr

    plant = hover.plant
    law = ClippedLqr(
        hover._batch.randomization.design.K,
        plant.x_trim,
        plant.u_trim,
        plant.u_min,
        plant.u_max,
        state_error_function(plant.model),
    )
    for seed in range(5):
        obs, _ = hover.reset(seed=seed)
        want = plant.actions_of_inputs(law(hover.state)[0][None, :])[0]
        np.testing.assert_allclose(hover.lqr_action(obs), want, rtol=1e-13, atol=1e-13)


# --- the API: Gymnasium's checker, registration, spaces ------------------------------------------
def test_check_env_passes_on_the_single_env(hover):
    from gymnasium.utils.env_checker import check_env

    with pytest.warns(UserWarning, match="infinity"):  # the error state is unbounded: Box(-inf, inf)
        check_env(hover, skip_render_check=True)
    assert hover.observation_space.shape == (12 + 3 + 4,) and hover.action_space.shape == (4,)


def test_make_and_make_vec_by_id():
    env = gym.make("quadgen/Hover-v0", time_limit=1.0)
    assert isinstance(env.unwrapped, QuadrotorEnv) and env.unwrapped.options.max_steps == 100
    vec = gym.make_vec("quadgen/Waypoint-v0", num_envs=3, threads=1)
    assert isinstance(vec, QuadrotorVectorEnv) and vec.num_envs == 3
    obs, _ = vec.reset(seed=4)
    goals = vec._batch.goal[:, vec.plant.position_states()]
    assert np.all(np.abs(goals) <= vec.options.goal_range) and len({tuple(g) for g in goals}) == 3
    np.testing.assert_array_equal(obs[:, :12], vec.states - vec._batch.goal)  # the error to each goal
    # the module form of the id imports the package itself
    assert isinstance(gym.make("quadgen.gym:quadgen/Hover-v0").unwrapped, QuadrotorEnv)
    # a render mode is kept, as stable-baselines3's make_vec_env passes one ("rgb_array"); Gymnasium
    # warns that the environment has none
    with pytest.warns(UserWarning, match="render"):
        assert gym.make("quadgen/Hover-v0", render_mode="rgb_array").unwrapped.render_mode == "rgb_array"
    vec.close()


# --- the vector env against Gymnasium's SyncVectorEnv of single envs -------------------------------
def _sync_reference(n, **options):
    from gymnasium.vector import AutoresetMode, SyncVectorEnv

    return SyncVectorEnv([lambda: QuadrotorEnv(**options) for _ in range(n)], autoreset_mode=AutoresetMode.NEXT_STEP)


def test_vector_env_equals_gymnasiums_sync_vector_env_of_single_envs():
    """Spaces, autoreset (NextStep), seeding and every step's results, bit for bit: environment i
    of the vector env is the single env seeded s + i (the C batch runs P_simulate_p per vehicle)."""
    from gymnasium.vector import AutoresetMode

    options = dict(time_limit=0.3)  # 30 steps: several autoresets by truncation and termination
    n = 3
    vec, ref = QuadrotorVectorEnv(n, threads=1, **options), _sync_reference(n, **options)
    assert vec.metadata["autoreset_mode"] == ref.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    assert vec.single_observation_space == ref.single_observation_space
    assert vec.single_action_space == ref.single_action_space
    assert vec.observation_space == ref.observation_space and vec.action_space == ref.action_space
    obs, _ = vec.reset(seed=7)
    ref_obs, _ = ref.reset(seed=7)
    np.testing.assert_array_equal(obs, ref_obs)
    assert vec.np_random_seed == ref.np_random_seed == (7, 8, 9)
    vec.action_space.seed(3)
    ended = 0
    for k in range(100):
        # random actions, and the hover trim's for env 0 (it lives to the time limit)
        actions = vec.action_space.sample()
        if k % 2:
            actions[0] = vec._batch.a_trim
        got, want = vec.step(actions), ref.step(actions)
        for a, b in zip(got[:4], want[:4]):
            np.testing.assert_array_equal(a, b)
        assert got[4] == {} and want[4] == {}
        ended += int(np.sum(got[2] | got[3]))
    assert ended >= 6  # the autoreset was exercised
    vec.reset(seed=None)  # keeps each environment's generator, as SyncVectorEnv does
    assert vec.np_random_seed == (7, 8, 9)
    vec.close()
    ref.close()


def test_same_seed_same_episodes_on_one_and_two_threads():
    n, steps = 64, 120
    runs = []
    for threads in (1, 2):
        vec = QuadrotorVectorEnv(n, threads=threads, time_limit=0.5)
        rng = np.random.default_rng(0)
        out = [vec.reset(seed=11)[0]]
        for _ in range(steps):
            obs, reward, term, trunc, _ = vec.step(rng.uniform(-1, 1, (n, 4)))
            out += [obs, reward, term, trunc]
        runs.append(out)
        vec.close()
    for a, b in zip(*runs):
        np.testing.assert_array_equal(a, b)


# --- the task against an independent computation ----------------------------------------------------
def test_step_reward_and_termination_against_casadi_and_a_hand_formula(hover):
    """One control period of the CasADi step_p (n_sub RK4 steps at the episode's parameters) from
    the env's state, the error state of CasADi's state_error_function, R_33 of its attitude
    function, and reward (R1) and termination (T1) written out here from the docs' weights."""
    from quadgen.codegen.functions import attitude_function
    from quadgen.codegen.linearize import state_error_function

    env = hover
    plant, o = env.plant, env.options
    fns = plant.functions
    error, attitude = state_error_function(plant.model), attitude_function(plant.model)
    step, n_sub = env._batch.randomization.step, env._batch.randomization.n_sub
    assert n_sub * step == pytest.approx(o.control_period, rel=1e-12)
    env.reset(seed=5)
    rng = np.random.default_rng(1)
    lo, hi = plant.u_min, plant.u_max
    a_star = 2 * (plant.u_trim - lo) / (hi - lo) - 1
    for k in range(40):
        x, p = env.state, env.parameters
        a = np.clip(env.lqr_action(env._batch.observations()[0]) + rng.normal(0, 0.2, 4), -1, 1)
        a = a.astype(np.float32).astype(float)  # as the action space's samples
        u = lo + (a + 1) / 2 * (hi - lo)  # (A1)
        x_next = x
        for _ in range(n_sub):
            x_next = np.array(fns.step_p(x_next, u, step, p)).ravel()
        e = np.array(error(x_next, plant.x_trim)).ravel()
        R = np.array(attitude(x_next)[0])
        omega = np.array(attitude(x_next)[2]).ravel()
        # (R1) by hand: x y z, x_dot y_dot z_dot, phi theta psi, their rates (the paper form's order)
        cost = (
            o.position_weight * (e[0] ** 2 + e[2] ** 2 + e[4] ** 2)
            + o.velocity_weight * (e[1] ** 2 + e[3] ** 2 + e[5] ** 2)
            + o.attitude_weight * (e[6] ** 2 + e[8] ** 2 + e[10] ** 2)
            + o.rate_weight * (e[7] ** 2 + e[9] ** 2 + e[11] ** 2)
            + o.action_weight * float(np.sum((a - a_star) ** 2))
        )
        out = max(abs(e[0]), abs(e[2]), abs(e[4])) > o.box or math.degrees(math.acos(min(1.0, R[2, 2]))) > 60.0
        obs, reward, terminated, truncated, _ = env.step(a)
        scale = np.maximum(np.abs(x_next), 1.0)
        np.testing.assert_allclose(env.state / scale, x_next / scale, rtol=0, atol=DOUBLE_RTOL)
        np.testing.assert_allclose(obs[:12], e, rtol=0, atol=DOUBLE_RTOL * float(np.max(scale)))
        np.testing.assert_allclose(obs[12:15], omega, rtol=0, atol=DOUBLE_RTOL * float(np.max(scale)))
        np.testing.assert_array_equal(obs[15:], a)
        assert terminated == out
        assert reward == pytest.approx((0.0 if out else 1.0) - cost, rel=1e-9, abs=1e-12)
        assert truncated == (k + 1 >= o.max_steps)
        if terminated:
            break


def test_tilt_box_nonfinite_and_time_limit_end_the_episode():
    env = QuadrotorEnv(time_limit=0.05)  # 5 steps
    env.reset(seed=0)
    for k in range(5):
        *_, terminated, truncated, _ = env.step(env._batch.a_trim)
        assert truncated == (k == 4)
    env.reset(seed=0)
    env._batch.x[0, env.plant.position_states()[2]] = 2.5  # 2.5 m above the goal: beyond the 2 m box
    assert env.step(env._batch.a_trim)[2]
    env.reset(seed=0)
    env._batch.x[0, 6] = math.radians(61.0)  # roll 61 deg at pitch 0: R_33 = cos 61 deg
    obs, reward, terminated, _, _ = env.step(env._batch.a_trim)
    assert terminated and reward < 0  # no alive bonus on the step that ends the episode
    env.reset(seed=0)
    env._batch.x[0, 1] = np.nan  # a non-finite state: P_simulate_batch stops, the episode ends
    assert env.step(env._batch.a_trim)[2]
    env.close()


def test_plant_state_functions_equal_the_c_and_casadi(hover):
    """The NumPy error state equals P_state_error, the body rates and R_33 CasADi's attitude,
    the vectorised attitudes the model's with_attitude."""
    _check_state_functions(hover.plant)


def _check_state_functions(plant):
    from helpers import random_point
    from quadgen.codegen.functions import attitude_function

    rng = np.random.default_rng(2)
    xs = np.array([random_point(plant.model, rng)[0] for _ in range(20)])
    refs = np.array([random_point(plant.model, rng)[0] for _ in range(20)])
    e = plant.error(xs, refs)
    c = np.array([plant.cmodel.state_error(x, r) for x, r in zip(xs, refs)])
    np.testing.assert_allclose(e, c, rtol=0, atol=4 * np.finfo(float).eps * np.max(np.abs(xs)))
    attitude = attitude_function(plant.model)
    for x, omega, r33 in zip(xs, plant.body_rates(xs), plant.tilt_cosine(xs)):
        R, _, w = attitude(x)
        np.testing.assert_allclose(omega, np.array(w).ravel(), rtol=0, atol=1e-14)
        assert r33 == pytest.approx(float(R[2, 2]), abs=1e-14)
    angles = rng.uniform(-1.2, 1.2, (5, 3))  # the resets' upsets, as arrays
    got = plant.with_attitudes(np.tile(plant.x_trim, (5, 1)), angles)
    for row, (phi, theta, psi) in zip(got, angles):
        np.testing.assert_allclose(row, plant.model.with_attitude(plant.x_trim, phi, theta, psi), rtol=0, atol=4e-16)


# --- randomisation ----------------------------------------------------------------------------------
def test_each_reset_draws_the_monte_carlo_spread_and_upset_from_the_generator(hover):
    """The first reset after seed s, written out: the env's generator (Gymnasium's
    np_random(s)) gives np numbers U(-1, 1), value = nominal (1 + spread U) (the Monte Carlo's
    default spread of m, Ix, Iy, Iz, b, d), then 6 for the upset: roll, pitch 15 deg U, yaw 0,
    x, y, z 1 m U about the trim; later resets draw again.  (Seed 5's first vehicle is
    physical; seeds 2, 3 and 4 break Ix + Iy >= Iz and are redrawn.)"""
    from quadgen.gym.randomization import MONTE_CARLO_SPREAD
    from quadgen.sims.montecarlo.sampling import physical

    env = hover
    assert env._batch.randomization.spread == MONTE_CARLO_SPREAD == dict(m=0.2, Ix=0.3, Iy=0.3, Iz=0.3, b=0.1, d=0.1)
    model, nominal = env.plant.model, env.plant.cmodel.params_default
    names = [q.name for q in model.parameters]
    env.reset(seed=5)
    gen = np.random.Generator(np.random.PCG64(np.random.SeedSequence(5)))
    u = gen.uniform(-1.0, 1.0, len(names))
    want = np.array([v * (1 + MONTE_CARLO_SPREAD.get(n, 0.0) * x) for v, n, x in zip(nominal, names, u)])
    assert physical(model, want)
    np.testing.assert_allclose(env.parameters, want, rtol=2 * np.finfo(float).eps, atol=0)
    r = gen.uniform(-1.0, 1.0, 6)
    x0 = model.with_attitude(env.plant.x_trim, math.radians(15) * r[0], math.radians(15) * r[1], 0.0)
    x0[[0, 2, 4]] += 1.0 * r[3:6]
    np.testing.assert_allclose(env.state, x0, rtol=2 * np.finfo(float).eps, atol=0)
    first = env.parameters
    env.reset()
    assert not np.array_equal(first, env.parameters)
    fixed = QuadrotorEnv(randomize=False)
    fixed.reset(seed=3)
    np.testing.assert_array_equal(fixed.parameters, nominal)


def test_an_unphysical_draw_is_redrawn(hover):
    """Inertias spread by 100 %: many draws break Ix + Iy >= Iz; every vehicle drawn passes the
    Monte Carlo's physical() (check_parameter_vector), and the redraws keep a row's draws its own."""
    from quadgen.sims.montecarlo.sampling import physical

    vec = QuadrotorVectorEnv(200, threads=1, spread=dict(Ix=1.0, Iy=1.0, Iz=1.0))
    vec.reset(seed=0)
    assert all(physical(vec.plant.model, p) for p in vec.parameters)
    alone = QuadrotorEnv(spread=dict(Ix=1.0, Iy=1.0, Iz=1.0))
    for i in (0, 57, 199):
        alone.reset(seed=i)
        np.testing.assert_array_equal(alone.parameters, vec.parameters[i])
    vec.close()


def test_an_absolute_spread_replaces_the_default_relative_one_and_both_are_refused(hover):
    """spread_abs={"m": 0.05}: m uniform in nominal +- 0.05 kg instead of the default +- 20 %
    (the default's other parameters keep theirs); m in both spread and spread_abs is refused."""
    env = QuadrotorEnv(spread_abs={"m": 0.05})
    randomization = env._batch.randomization
    assert "m" not in randomization.spread and randomization.spread["Ix"] == 0.3
    assert randomization.absolute == {"m": 0.05}
    m = [q.name for q in env.plant.model.parameters].index("m")
    nominal = env.plant.cmodel.params_default[m]
    masses = []
    for seed in range(40):
        env.reset(seed=seed)
        masses.append(env.parameters[m])
    assert max(abs(np.array(masses) - nominal)) <= 0.05 and max(abs(np.array(masses) - nominal)) > 0.025
    with pytest.raises(QuadgenError, match=r"^quadgen/Hover-v0: m: in both spread and spread_abs; give each"):
        QuadrotorEnv(spread={"m": 0.1}, spread_abs={"m": 0.05})


def test_a_partial_reset_starts_the_masked_environments_only():
    """Gymnasium's reset(options={"reset_mask": mask}): the masked rows start new episodes (as a
    full reset with their seeds would start them), the others keep their states."""
    n = 4
    vec = QuadrotorVectorEnv(n, threads=1, time_limit=0.5)
    vec.reset(seed=10)
    for _ in range(3):
        vec.step(np.zeros((n, 4)))
    before = vec.states.copy()
    mask = np.array([False, True, False, True])
    obs, _ = vec.reset(seed=[None, 21, None, 23], options={"reset_mask": mask})
    np.testing.assert_array_equal(vec.states[~mask], before[~mask])
    fresh = QuadrotorVectorEnv(n, threads=1, time_limit=0.5)
    fresh.reset(seed=[20, 21, 22, 23])
    np.testing.assert_array_equal(vec.states[mask], fresh.states[mask])
    np.testing.assert_array_equal(obs[mask], fresh._batch.observations()[mask])
    with pytest.raises(QuadgenError, match=r"^reset: unknown option\(s\) 'colour'; the vector env takes reset_mask$"):
        vec.reset(options={"colour": 1})
    with pytest.raises(QuadgenError, match=r"^reset: reset_mask must be a bool array of num_envs = 4"):
        vec.reset(options={"reset_mask": [True, False]})
    vec.close()
    fresh.close()


# --- bad options ------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "make, message",
    [
        (lambda: QuadrotorEnv(colour="red"), r"^quadgen/Hover-v0: unknown option 'colour'; valid: control_period, "),
        (lambda: QuadrotorEnv(task="orbit"), r"^quadgen/Orbit-v0: task = 'orbit': unknown; valid: hover, waypoint$"),
        (lambda: QuadrotorEnv(time_limit=-1), r"^quadgen/Hover-v0: time_limit = -1: must be a number > 0 and <= 3600$"),
        (lambda: QuadrotorVectorEnv(0), r"^quadgen/Hover-v0: num_envs = 0: must be an integer >= 1$"),
        (
            lambda: QuadrotorEnv(spread={"mass": 0.1}),
            r"^quadgen/Hover-v0: spread: 'mass' is not a parameter of this model; valid: Ix, ",
        ),
    ],
)
def test_bad_options_are_refused_in_one_line(make, message):
    with pytest.raises(QuadgenError, match=message) as refused:
        make()
    assert "\n" not in str(refused.value)


def test_a_bad_parameter_file_is_refused_in_one_line(tmp_path):
    path = write_params(tmp_path, "[vehicle]\nm = -1.0\n")
    with pytest.raises(QuadgenError) as refused:
        gym.make("quadgen/Hover-v0", params=str(path))
    text = str(refused.value)
    assert "\n" not in text and str(path) in text and "m" in text


# --- other configurations (the full suite) ------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize(
    "options",
    [QUATERNION, dict(preset="hexa"), dict(inputs="voltage"), dict(preset="aero")],
    ids=["quaternion", "hexa", "voltage", "aero"],
)
def test_other_configurations(options):
    """A quaternion configuration with motor lag, a hexacopter preset, voltage inputs and the
    aerodynamic preset (the quaternion form, the wind spread): the checker, the state
    functions, the spread of the parameters the model has, and the vector env equal to the
    single envs."""
    from gymnasium.utils.env_checker import check_env

    from quadgen.gym.randomization import DEFAULT_SPREAD, DEFAULT_SPREAD_ABS

    params = _params(**dict(options))
    env = QuadrotorEnv(params=params)
    names = {q.name for q in env.plant.model.parameters}
    randomization = env._batch.randomization
    assert randomization.spread == {k: v for k, v in DEFAULT_SPREAD.items() if k in names}
    assert randomization.absolute == {k: v for k, v in DEFAULT_SPREAD_ABS.items() if k in names}
    assert ("w_x" in randomization.absolute) == (options.get("preset") == "aero")
    assert ("R" in randomization.spread) == (options.get("inputs") == "voltage")
    with pytest.warns(UserWarning, match="infinity"):
        check_env(env, skip_render_check=True)
    _check_state_functions(env.plant)
    n = 2
    vec, ref = (
        QuadrotorVectorEnv(n, params=params, threads=2, time_limit=0.2),
        _sync_reference(n, params=params, time_limit=0.2),
    )
    np.testing.assert_array_equal(vec.reset(seed=1)[0], ref.reset(seed=1)[0])
    vec.action_space.seed(0)
    for _ in range(45):
        actions = vec.action_space.sample()
        for a, b in zip(vec.step(actions)[:4], ref.step(actions)[:4]):
            np.testing.assert_array_equal(a, b)
    env.close()
    vec.close()


# --- it learns: the cross-entropy method on a linear policy ------------------------------------------
@pytest.mark.slow
def test_cross_entropy_method_trains_a_linear_policy_that_hovers():
    """CEM in NumPy: a = clip(a* + W o), W (4 x 19) drawn from N(mean, sigma^2) per candidate,
    each candidate flown on four randomised vehicles, the best eighth refitted; about 5,900
    episodes of up to 3 s.  The trained mean policy must beat the zero action and a uniformly random
    policy by the alive bonus of one second of flight, b / Delta t = 100 (R1), and nine in ten
    of its randomised vehicles must hover to the time limit."""
    t0 = time.perf_counter()
    population, episodes_each, iterations, elite = 64, 4, 20, 8
    n = population * episodes_each
    vec = QuadrotorVectorEnv(n, time_limit=3.0, threads=2)
    a_star, steps = vec._batch.a_trim, vec.options.max_steps
    dim = vec.single_observation_space.shape[0]
    rng = np.random.default_rng(0)

    def returns(weights: np.ndarray, seed: int, policy=None) -> tuple[np.ndarray, np.ndarray]:
        """(return, reached the time limit) of each env's first episode (n,) under per-env weights
        (n, 4, dim), or under ``policy``."""
        obs, _ = vec.reset(seed=seed)
        total, alive, survived = np.zeros(n), np.ones(n, bool), np.zeros(n, bool)
        for _ in range(steps):
            actions = policy(obs) if policy else np.clip(a_star + np.einsum("nij,nj->ni", weights, obs), -1, 1)
            obs, reward, term, trunc, _ = vec.step(actions)
            total += np.where(alive, reward, 0.0)
            survived |= alive & trunc & ~term
            alive &= ~(term | trunc)
            if not alive.any():
                break
        return total, survived

    mean, sigma = np.zeros((4, dim)), np.full((4, dim), 0.3)
    for it in range(iterations):
        candidates = mean + sigma * rng.standard_normal((population, 4, dim))
        score = returns(np.repeat(candidates, episodes_each, axis=0), seed=1000 * it)[0]
        best = candidates[np.argsort(score.reshape(population, -1).mean(1))[-elite:]]
        mean, sigma = best.mean(0), best.std(0) + 0.01
    trained, hovered = returns(np.broadcast_to(mean, (n, 4, dim)), seed=99)
    zero = returns(None, seed=99, policy=lambda obs: np.zeros((n, 4)))[0]
    random_policy = returns(None, seed=99, policy=lambda obs: rng.uniform(-1, 1, (n, 4)))[0]
    seconds = time.perf_counter() - t0
    margin = vec.options.alive_bonus / vec.options.control_period  # one second alive
    print(
        f"CEM: {iterations * n + 3 * n} episodes in {seconds:.1f} s; mean return trained {trained.mean():.1f} "
        f"({hovered.mean():.0%} to the time limit), zero action {zero.mean():.1f}, random {random_policy.mean():.1f} "
        f"(at most {steps * vec.options.alive_bonus:g})"
    )
    assert trained.mean() > max(zero.mean(), random_policy.mean()) + margin
    assert hovered.mean() > 0.9  # nine in ten randomised vehicles hover to the time limit
    vec.close()


# --- the bench rows ---------------------------------------------------------------------------------
@pytest.mark.slow
def test_bench_rows_report_the_rates_and_their_ratios():
    """quadgen bench's gym rows on a small N: the rows, ratios that are the quotients of the
    values (as printed, rounded), and the target read MET or MISSED from the value."""
    import re

    from quadgen.gym.bench import TARGET_ENV_STEPS, gym_rows
    from quadgen.sims.benchmark import BenchReport

    report = BenchReport()
    gym_rows(report, _params(), n=256)  # 5 s episodes: 500 steps, and the step that autoresets
    rows = {r.name.split(", N =")[0] + (", LQR" if "LQR" in r.name else ""): r for r in report.rows}
    vector, lqr = rows["gym: QuadrotorVectorEnv"], rows["gym: QuadrotorVectorEnv, LQR"]
    single, casadi = rows["gym: single QuadrotorEnv.step"], rows["gym: casadi.Function step_p per env-step"]
    assert all(r.value > 0 and r.unit == "env-steps/s" for r in report.rows)
    ratio = float(re.fullmatch(r"([0-9,.]+) x CasADi step", vector.ratio).group(1).replace(",", ""))
    assert ratio == pytest.approx(vector.value / casadi.value, rel=0.01, abs=0.5)
    per_single = float(re.search(r"; ([0-9,.]+) x the single env", vector.note).group(1).replace(",", ""))
    assert per_single == pytest.approx(vector.value / single.value, rel=0.01, abs=0.5)
    # the LQR hovers: its only autoresets are the time limit's, every env once per episode
    assert float(re.search(r"([0-9.]+) autoresets per step", lqr.note).group(1)) == pytest.approx(256 / 501, abs=0.01)
    assert float(re.search(r"([0-9.]+) autoresets per step", vector.note).group(1)) > 1.0
    name, ok, detail = report.checks[0]
    assert ok == (vector.value >= TARGET_ENV_STEPS) and "N = 256" in name
    assert f"target {'met' if ok else 'MISSED'}: {name} ({detail})" in report.table()
