"""IPPO: construction forms, team-view predict, black death, bad input of its own, learning.

Save/load (SuperSuit's VecEnv rebuilt with the saved copies), determinism, logging and the cross-cutting bad
input: test_save_load.py, test_deterministic.py, test_logging.py, test_bad_input.py.
"""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from stable_baselines3.common.evaluation import evaluate_policy

import envs.coordination as coordination
from sb3_ma2dbt.ippo import IPPO
from tests.dummy_envs import DyingEnv

FAST = {"n_copies": 2, "n_steps": 8, "batch_size": 16, "n_epochs": 2}


def _model(env="CoordinationGame-v0", seed=0, **kwargs):
    return IPPO("MlpPolicy", env, seed=seed, device="cpu", **{**FAST, **kwargs})


def test_constructor_forms():
    for model in (
        IPPO("CoordinationGame-v0", **FAST),
        IPPO(coordination.parallel_env(), **FAST),
        IPPO("MlpPolicy", coordination.parallel_env(), **FAST),
        IPPO(env="CoordinationGame-v0", **FAST),
    ):
        assert model.env.num_envs == 2 * 2  # copies × agents
        assert model.observation_space.shape == (5,)
    three = IPPO("CoordinationGame-v0", env_kwargs={"n_agents": 3}, **FAST)
    assert three.env.num_envs == 6 and three.env_kwargs == {"n_agents": 3}
    fire = IPPO("FireFighter-v0", **FAST)
    assert isinstance(fire.action_space, spaces.Discrete) and fire.env.num_envs == 6


def test_team_view_predict_and_evaluation():
    model = _model()
    team = gym.make("CoordinationGame-v0")
    obs, _ = team.reset(seed=0)
    action, _ = model.predict(obs[None], deterministic=True)  # (1, n, obs_dim) -> flat joint action
    assert action.shape == (1, 4)
    np.testing.assert_array_equal(action[0].reshape(2, 2), model.predict(obs, deterministic=True)[0])  # agent by agent
    mean, _ = evaluate_policy(model, team, n_eval_episodes=2, warn=False)
    assert np.isfinite(mean)
    fire = IPPO("FireFighter-v0", **FAST)
    obs, _ = gym.make("FireFighter-v0").reset(seed=0)
    assert fire.predict(obs[None])[0].shape == (1, 3)  # Discrete agents: one sub-action each


def test_black_death_env_trains():
    model = IPPO(DyingEnv(n_agents=3, horizon=4), n_copies=2, n_steps=8, batch_size=16, seed=0)
    model.learn(96)
    assert model.num_timesteps == 96


def test_bad_input():
    """IPPO's own envs and arguments (the cross-cutting bad input, its Dict observations and a team view given
    for a ParallelEnv included, is in test_bad_input.py)."""
    with pytest.raises(ValueError, match="not an env id"):
        IPPO("CartPole-v1")
    with pytest.raises(TypeError, match="ParallelEnv"):
        IPPO("MlpPolicy", 3)
    with pytest.raises(ValueError, match="env_kwargs only apply"):
        IPPO(coordination.parallel_env(), env_kwargs={"n_agents": 3})
    with pytest.raises(ValueError, match="n_copies"):
        IPPO("CoordinationGame-v0", n_copies=0)


def test_learns_the_coordination_game():
    """8 000 agent-steps (4 000 team-steps): ≥ 3 (random −2.5; IPPO's u = 2 equilibrium is 3.6, the optimum 8)."""
    model = IPPO("CoordinationGame-v0", n_copies=4, n_steps=32, batch_size=128, seed=0, device="cpu")
    model.learn(8000)
    mean, _ = evaluate_policy(model, gym.make("CoordinationGame-v0"), n_eval_episodes=20, deterministic=True, warn=False)
    assert mean >= 3.0
