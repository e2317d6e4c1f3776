"""``sb3_ma2dbt.benchmarks.baselines`` builds its rows from the algorithm registry: each row is the model the page
``docs/results/baselines.md`` was produced with (the explicit constructors it used before, written out here), same
class, same settings and same initial parameters; and the training budget is in each algorithm's own timesteps."""

import gymnasium as gym
import pytest
import torch as th

from sb3_ma2dbt import IPPO, MA2DBT, MADDPG, MAPPO, MAT
from sb3_ma2dbt.benchmarks import baselines

PPO = {"n_steps": 256, "n_epochs": 10, "learning_rate": 5e-4, "ent_coef": 0.01, "gamma": 0.99}


def reference(algo: str, env_id: str, seed: int, budget: int):
    """The constructors of the page's run (the benchmark's if-chain before the registry)."""
    common = {"seed": seed, "device": "cpu"}
    if algo == "MA2DBT":
        return MA2DBT("MlpPolicy", env_id, baseline="counterfactual", batch_size=256, **common, **PPO)
    if algo == "MAT":
        kwargs = {"block": "vanilla", "split_actions": False}
        return MA2DBT("MlpPolicy", env_id, baseline="counterfactual", batch_size=256, policy_kwargs=kwargs, **common, **PPO)
    if algo == "MAPPO":
        return MAPPO("MlpPolicy", env_id, batch_size=256, **common, **PPO)
    if algo == "IPPO":
        n_agents = gym.make(env_id).unwrapped.n_agents
        return IPPO(env_id, n_copies=1, batch_size=256 * n_agents, **common, **PPO)
    assert algo == "MADDPG"
    return MADDPG("MlpPolicy", env_id, learning_starts=max(budget // 20, 256), train_freq=10, batch_size=256, **common)


SETTINGS = (
    "n_steps",
    "n_epochs",
    "batch_size",
    "gamma",
    "ent_coef",
    "baseline",
    "policy_kwargs",
    "learning_starts",
    "train_freq",
    "n_copies",
    "n_envs",
    "buffer_size",
    "tau",
    "max_grad_norm",
)


def _settings(model) -> dict:
    return {key: repr(getattr(model, key)) for key in SETTINGS if hasattr(model, key)}


@pytest.mark.parametrize("algo", list(baselines.ROWS))
@pytest.mark.parametrize(("env_id", "budget"), [("GoTogether-v0", 6_144), ("FireFighter-v0", 20_000)])
def test_each_row_is_the_model_the_page_ran(algo, env_id, budget):
    th.set_num_threads(1)
    built, ref = baselines.build(algo, env_id, seed=3, budget=budget), reference(algo, env_id, 3, budget)
    try:
        assert type(built) is type(ref) and not isinstance(built, MAT)  # the page's MAT row is not the preset
        assert _settings(built) == _settings(ref) and len(_settings(ref)) >= 6
        assert built.learning_rate == ref.learning_rate == (1e-2 if algo == "MADDPG" else 5e-4)
        a, b = built.policy.state_dict(), ref.policy.state_dict()
        assert a.keys() == b.keys()
        for key in a:
            assert th.equal(a[key], b[key]), key
    finally:
        built.env.close()
        ref.env.close()


def test_the_settings_the_page_states():
    got = {algo: baselines.build(algo, "FireFighter-v0", seed=0, budget=6_144) for algo in baselines.ROWS}
    assert got["MA2DBT"].baseline == got["MAT"].baseline == "counterfactual"
    assert got["MAT"].policy.split_actions is False and got["MA2DBT"].policy.split_actions is True
    assert got["IPPO"].batch_size == 256 * 3  # 3 fighters: 256 team-steps per minibatch
    assert got["MADDPG"].learning_starts == 307 and got["MADDPG"].train_freq.frequency == 10  # 6144 // 20
    for model in got.values():
        model.env.close()


def test_budget_in_each_algorithms_timesteps_and_unknown_rows():
    assert baselines.timesteps("MA2DBT", "FireFighter-v0", 1000) == 1000
    assert baselines.timesteps("MADDPG", "FireFighter-v0", 1000) == 1000
    assert baselines.timesteps("IPPO", "FireFighter-v0", 1000) == 3000  # agent-steps of 3 fighters
    assert baselines.timesteps("IPPO", "GoTogether-v0", 1000) == 2000
    with pytest.raises(ValueError, match="Unknown algorithm 'PPO'"):
        baselines.build("PPO", "GoTogether-v0", 0, 100)
