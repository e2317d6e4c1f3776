"""MA2DBT learns coordinated composite actions: the coordination game's optimum (issue 2)."""

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.env_util import make_vec_env

from sb3_ma2dbt import MA2DBT

# Two agents x two sub-actions; a token's deviation from an agreement earns 0 on that edge, so every
# sub-action must agree within its agent and the first ones across agents. Optimum: all options 0.
GAME = {"n_agents": 2, "n_sub": 2, "n_contexts": 1, "trap": False}


def _train(seed: int, budget: int, game: dict, **kwargs) -> MA2DBT:
    venv = make_vec_env("CoordinationGame-v0", n_envs=4, seed=seed, env_kwargs=game)
    model = MA2DBT("MlpPolicy", venv, seed=seed, n_steps=16, batch_size=64, policy_kwargs={"d_model": 32}, **kwargs)
    return model.learn(budget)


def _greedy_rewards(model: MA2DBT, game: dict) -> list[float]:
    """The deterministic policy's team reward in every context (the game is one step per context)."""
    env = model.env.envs[0].unwrapped.par_env
    n = game["n_agents"]
    rewards = []
    for context in range(game["n_contexts"]):
        obs = np.zeros((n, 3 + n), dtype=np.float32)
        obs[:, context] = 1.0
        obs[np.arange(n), 3 + np.arange(n)] = 1.0
        rewards.append(env.team_reward(model.predict(obs, deterministic=True)[0], context))
    return rewards


@pytest.mark.parametrize("seed", [0, 1])
def test_ma2dbt_reaches_the_coordination_optimum(seed):
    th.set_num_threads(1)
    model = _train(seed, 3000, GAME)
    assert _greedy_rewards(model, GAME) == [1.0]


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_ma2dbt_reaches_the_optimum_of_a_larger_team(seed):
    game = {"n_agents": 3, "n_sub": 3, "n_contexts": 1, "trap": False}
    model = _train(seed, 12_000, game)
    assert _greedy_rewards(model, game) == [1.0]
