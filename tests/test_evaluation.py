"""The one evaluation module (sb3_ma2dbt/common/evaluation.py): actors, the episode loop and the intervals, checked
against independent computations (scipy's t distribution, a direct bootstrap, hand-written episode loops)."""

import functools
import inspect

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from scipy import stats

import envs  # noqa: F401 - registers the ids
from sb3_ma2dbt import IPPO, MA2DBT, TeamEnv
from sb3_ma2dbt.benchmarks import baselines, coordination, toy_learning
from sb3_ma2dbt.common.evaluation import (
    ModelActor,
    RandomActor,
    ScriptedActor,
    bootstrap_ci,
    episode_means,
    evaluate_actor,
    play,
    sample_std,
    t_interval,
)
from tests.dummy_envs import DyingEnv

SMALL = {"d_model": 16, "transformer_kwargs": {"delight_n_min": 2, "delight_n_max": 4}}


# ---------------------------------------------------------------------------------------------- intervals
@pytest.mark.parametrize("values", [[1.0, 2.5, 4.0], [3.0, -1.0], [0.2, 0.4, 0.1, 0.9, 0.5, 0.35], list(range(30))])
def test_t_interval_is_scipys_t_interval_of_the_mean(values):
    mean, std, half = t_interval(values)
    low, high = stats.t.interval(0.95, len(values) - 1, loc=np.mean(values), scale=stats.sem(values))
    assert mean == pytest.approx(np.mean(values), abs=1e-12)
    assert std == pytest.approx(np.std(values, ddof=1), abs=1e-12)
    assert (mean - half, mean + half) == pytest.approx((low, high), abs=1e-10)


def test_t_interval_by_hand_and_of_one_value():
    # three values 1, 2.5, 4: mean 2.5, s = 1.5, t(0.975; 2) = 4.302652729749462 (tables: 4.303)
    mean, std, half = t_interval([1.0, 2.5, 4.0])
    assert (mean, std) == (2.5, 1.5)
    assert half == pytest.approx(4.302652729749462 * 1.5 / np.sqrt(3), rel=1e-12)
    assert half == 3.7262065676254954  # what baselines.interval gave before the merge
    mean, std, half = t_interval([2.0])
    assert mean == 2.0 and np.isnan(std) and np.isnan(half)  # one value: no spread (was std 0.0)


def test_sample_std_by_hand():
    # 2, 4, 4, 4, 5, 5, 7, 9: mean 5, squared deviations 9 + 1 + 1 + 1 + 0 + 0 + 4 + 16 = 32;
    # sample variance 32 / 7 (ddof = 1), not the population's 32 / 8 = 4
    assert sample_std([2, 4, 4, 4, 5, 5, 7, 9]) == pytest.approx((32 / 7) ** 0.5, rel=1e-15)
    # -3.58, -1.98, -6.42 (docs/results/baseline_choice.md, gae): sum of squares 12.8164 + 3.9204 + 41.2164 = 57.9532,
    # minus (sum)² / n = 11.98² / 3 = 47.840133...: 10.113066..., over n - 1 = 2 (the page's ddof = 0 gave 1.84)
    assert sample_std(np.array([-3.58, -1.98, -6.42])) == pytest.approx(((57.9532 - 11.98**2 / 3) / 2) ** 0.5, rel=1e-12)
    assert f"{sample_std([-3.58, -1.98, -6.42]):.2f}" == "2.25"
    assert sample_std([0.3, 0.3]) == 0.0
    assert np.isnan(sample_std([4.2])) and np.isnan(sample_std([]))  # one value: nan, not 0


def test_bootstrap_is_a_direct_resampling():
    """Against a resampling written out (another generator, one resample at a time) and against scipy's."""
    sample = np.random.default_rng(3).normal(1.0, 2.0, size=25)
    low, high = bootstrap_ci(sample, np.random.default_rng(0))
    rng = np.random.default_rng(1)
    means = [rng.choice(sample, size=len(sample), replace=True).mean() for _ in range(20_000)]
    direct = np.percentile(means, [2.5, 97.5])
    tolerance = 0.03 * sample.std()  # Monte Carlo error of the percentiles of 10,000 and 20,000 resamples
    assert (low, high) == pytest.approx(tuple(direct), abs=tolerance)
    seed = {"rng" if "rng" in inspect.signature(stats.bootstrap).parameters else "random_state": np.random.default_rng(2)}
    ref = stats.bootstrap((sample,), np.mean, confidence_level=0.95, n_resamples=20_000, method="percentile", **seed)
    assert (low, high) == pytest.approx((ref.confidence_interval.low, ref.confidence_interval.high), abs=tolerance)
    assert low < sample.mean() < high


def test_bootstrap_of_a_tiny_sample_is_its_exact_distributions_quantiles():
    # 27 equally likely resamples of (0, 1, 10): the mean is 0 and 10 with probability 1/27 > 2.5% each
    assert bootstrap_ci([0.0, 1.0, 10.0], 5) == (0.0, 10.0)
    # the numbers of escort_env.bootstrap_ci before the merge (one generator across two samples)
    rng = np.random.default_rng(0)
    assert bootstrap_ci([1.0, 2.5, 4.0, 0.5], rng) == (0.75, 3.25)
    assert bootstrap_ci([0.0, 1.0, 1.0, 0.0, 1.0], rng) == (0.2, 1.0)


# ---------------------------------------------------------------------------------------------- actors
def _dying_team(n_agents: int = 3, horizon: int = 50) -> TeamEnv:
    # live agents: option 0 of every sub-action masked (tests/dummy_envs.py); nvec (3, 2) per agent
    return TeamEnv(DyingEnv(n_agents=n_agents, horizon=horizon, masks=True))


def test_random_actor_without_masks_draws_what_gymnasium_draws():
    env = gym.make("GoTogether-v0")
    space = gym.make("GoTogether-v0").action_space
    space.seed(7)
    actor = RandomActor(7)
    env.reset(seed=0)
    actor.warm_up(None, env)  # draws nothing
    for _ in range(200):
        assert np.array_equal(actor(None, env), space.sample())


def test_random_actor_is_uniform_among_the_allowed_options():
    env = _dying_team(n_agents=1, horizon=10_000)
    env.reset(seed=0)
    masks = env.action_masks()
    assert masks.tolist() == [False, True, True, False, True]
    picks = np.array([RandomActor(seed)(None, env) for seed in range(4_000)])
    assert set(picks[:, 0]) == {1, 2} and set(picks[:, 1]) == {1}
    assert abs(np.mean(picks[:, 0] == 1) - 0.5) < 0.03  # 4,000 draws: std of the share 0.008
    # all options masked (a dead agent's sub-action in some envs): the first option
    env.unwrapped._masks[:] = False
    assert RandomActor(0)(None, env).tolist() == [0, 0]
    a, b = RandomActor(11), RandomActor(11)
    env.reset(seed=0)
    assert [a(None, env).tolist() for _ in range(5)] == [b(None, env).tolist() for _ in range(5)]


def test_random_actor_keeps_the_escort_envs_masks():
    env = gym.make("EscortEnv-v0", max_cycles=150)
    actor = RandomActor(3)
    env.reset(seed=1)
    nvec = env.action_space.nvec
    offsets = np.concatenate([[0], np.cumsum(nvec)[:-1]])
    for _ in range(150):
        masks = env.unwrapped.action_masks()
        action = actor(None, env)
        assert masks[offsets + action].all()
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()


def _recording(model):
    calls = []
    predict = model.predict

    @functools.wraps(predict)
    def record(observation, *args, **kwargs):
        calls.append(kwargs.get("action_masks"))
        return predict(observation, *args, **kwargs)

    model.predict = record
    return calls


def test_model_actor_passes_the_masks_and_flattens_ippo():
    env = _dying_team()
    model = MA2DBT("MlpPolicy", _dying_team(), n_steps=8, batch_size=8, policy_kwargs=SMALL, seed=0, device="cpu")
    calls = _recording(model)
    obs, _ = env.reset(seed=0)
    action = ModelActor(model)(obs, env)
    assert action.shape == (6,) and np.array_equal(calls[0], env.action_masks())
    ippo = IPPO("GoTogether-v0", n_copies=1, n_steps=16, batch_size=32, seed=0, device="cpu")
    team = gym.make("GoTogether-v0")
    obs, _ = team.reset(seed=0)
    action = ModelActor(ippo)(obs, team)
    assert action.shape == (2,) and team.action_space.contains(action)


# ---------------------------------------------------------------------------------------------- episodes
def _hand_returns(env_id, act, seeds, torch_seed_per_episode=None, env_kwargs=None):
    """Episode returns written out: reset with each seed, step until the end, sum the rewards."""
    env = gym.make(env_id, **(env_kwargs or {}))
    returns, lengths = [], []
    for seed in seeds:
        if torch_seed_per_episode:
            th.manual_seed(seed)
        obs, _ = env.reset(seed=seed)
        total, steps, done = 0.0, 0, False
        while not done:
            obs, reward, terminated, truncated, _ = env.step(act(obs))
            total, steps, done = total + float(reward), steps + 1, terminated or truncated
        returns.append(total)
        lengths.append(steps)
    return returns, lengths


def test_episode_values_are_the_summed_rewards_and_the_steps():
    seeds = [10_000, 10_001, 10_002]
    results = play(RandomActor(5), "GoTogether-v0", seeds)
    space = gym.make("GoTogether-v0").action_space
    space.seed(5)
    returns, lengths = _hand_returns("GoTogether-v0", lambda obs: space.sample(), seeds)
    assert [r.seed for r in results] == seeds
    assert [r.values["return"] for r in results] == returns
    assert [r.values["length"] for r in results] == lengths
    assert all(r.values["decision_time"] > 0 for r in results)
    assert episode_means(results, ["return"]) == {"return": np.mean(returns)}


def test_each_episode_is_reproducible_on_its_own_or_seeded_once():
    model = MA2DBT("MlpPolicy", "GoTogether-v0", n_steps=8, batch_size=8, policy_kwargs=SMALL, seed=0, device="cpu")
    env = gym.make("GoTogether-v0")
    actor = ModelActor(model, deterministic=False)
    both = evaluate_actor(actor, env, [10_000, 10_001])
    alone = evaluate_actor(actor, env, [10_001])
    assert both[1].values["return"] == alone[0].values["return"]  # reseeded per episode
    once = evaluate_actor(actor, env, [10_000, 10_001], generator_seed=3)
    th.manual_seed(3)
    returns, _ = _hand_returns("GoTogether-v0", lambda obs: model.predict(obs, deterministic=False)[0], [10_000, 10_001])
    assert [r.values["return"] for r in once] == returns


def test_max_steps_cuts_episodes_and_watch_sees_each_reset_and_step():
    seeds = [10_000, 10_001]
    env = gym.make("GoTogether-v0")
    seen = []  # the ParallelEnv's step counter at each call of watch

    def watch(e):
        seen.append(e.unwrapped.par_env.num_steps)

    results = evaluate_actor(RandomActor(5), env, seeds, max_steps=7, watch=watch)
    space = gym.make("GoTogether-v0").action_space
    space.seed(5)
    hand = []  # the first 7 rewards of each episode, written out
    for seed in seeds:
        env.reset(seed=seed)
        hand.append(sum(float(env.step(space.sample())[1]) for _ in range(7)))
    assert [r.values["length"] for r in results] == [7.0, 7.0]
    assert [r.values["return"] for r in results] == hand
    assert seen == [0, 1, 2, 3, 4, 5, 6, 7] * 2  # after each reset and each step; none in the warm-up
    (empty,) = evaluate_actor(RandomActor(5), env, [10_000], max_steps=0)
    assert empty.values["length"] == 0.0 and empty.values["return"] == 0.0 and np.isnan(empty.values["decision_time"])


def test_the_scripted_actor_plays_the_scripted_policy_on_the_team_view():
    from envs.escort import ScriptedPolicy, parallel_env, run_episode

    (result,) = play(ScriptedActor(), "EscortEnv-v0", [10_000], {"max_cycles": 200})
    env = parallel_env(max_cycles=200)
    metrics = run_episode(env, ScriptedPolicy(env), 10_000)
    assert {k: result.values[k] for k in metrics} == metrics


# ---------------------------------------------------------------------------------------------- the benchmarks
def test_baselines_evaluate_is_the_old_loop():
    """Fixed seeds 10000.., torch seeded per episode, stochastic actions with masks; IPPO agent by agent."""
    ippo = IPPO("GoTogether-v0", n_copies=1, n_steps=16, batch_size=32, seed=0, device="cpu")
    seeds = [baselines.EVAL_SEED, baselines.EVAL_SEED + 1]
    returns, _ = _hand_returns(
        "GoTogether-v0", lambda obs: ippo.predict(obs[None], deterministic=False)[0][0], seeds, torch_seed_per_episode=True
    )
    assert baselines.evaluate(ModelActor(ippo, deterministic=False), "GoTogether-v0", 2) == np.mean(returns)
    space = gym.make("FireFighter-v0").action_space
    space.seed(1)
    returns, _ = _hand_returns("FireFighter-v0", lambda obs: space.sample(), seeds)
    assert baselines.evaluate(RandomActor(1), "FireFighter-v0", 2) == np.mean(returns)


def test_coordination_evaluate_is_the_old_loop():
    kwargs = {"n_agents": 2, "n_sub": 2, "n_contexts": 3, "trap": True}
    env = gym.make("CoordinationGame-v0", **kwargs)
    model = MA2DBT("MlpPolicy", env, n_steps=8, batch_size=8, policy_kwargs=SMALL, seed=0, device="cpu")
    act = lambda obs: model.predict(obs, deterministic=True)[0]  # noqa: E731
    returns, lengths = _hand_returns("CoordinationGame-v0", act, coordination.EVAL_SEEDS, env_kwargs=kwargs)
    expected = np.mean([r / n for r, n in zip(returns, lengths)])
    assert coordination.evaluate(model, kwargs) == expected


def test_toy_learning_evaluate_is_the_old_loop():
    """Torch and the random policy's sampler seeded 12345 once, before the first episode."""
    seeds = toy_learning.EVAL_SEEDS[:3]
    space = gym.make("Cleaner-v0", steps_per_decision=3).action_space
    space.seed(toy_learning.RANDOM_POLICY_SEED)
    returns, _ = _hand_returns("Cleaner-v0", lambda obs: space.sample(), seeds, env_kwargs={"steps_per_decision": 3})
    assert toy_learning.random_returns("Cleaner-v0", 3, seeds).tolist() == returns
    model = toy_learning.make_model("ma2dbt", "GoTogether-v0", 3, 0, n_envs=1, n_steps=8, batch_size=8)
    th.manual_seed(toy_learning.RANDOM_POLICY_SEED)
    act = lambda obs: model.predict(obs, deterministic=False)[0]  # noqa: E731
    returns, _ = _hand_returns("GoTogether-v0", act, seeds[:2], env_kwargs={"steps_per_decision": 3})
    assert toy_learning.evaluate(model, "GoTogether-v0", 3, seeds[:2]).tolist() == returns
