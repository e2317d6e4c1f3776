"""IPPO: construction forms, team-view predict, save/load, determinism, logging, bad input, learning."""

import csv

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.logger import configure

import envs.coordination as coordination
from sb3_ma2dbt.ippo import IPPO
from sb3_ma2dbt.mappo import MAPPO
from tests.dummy_envs import DyingEnv

th.set_num_threads(1)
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


def test_save_load_predict_and_continue(tmp_path):
    model = _model()
    model.learn(64)
    model.save(tmp_path / "m.zip")
    loaded = IPPO.load(tmp_path / "m.zip", env="CoordinationGame-v0", device="cpu")  # rebuilt with the saved 2 copies
    assert loaded.n_copies == 2 and loaded.env.num_envs == 4
    for (name, p), (_, q) in zip(model.policy.state_dict().items(), loaded.policy.state_dict().items()):
        assert th.equal(p, q), name
    obs = np.stack([model.observation_space.sample() for _ in range(8)])
    np.testing.assert_array_equal(model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0])
    loaded.learn(32, reset_num_timesteps=False)
    assert loaded.num_timesteps == 96


def test_loading_another_algorithms_zip_is_refused(tmp_path):
    MAPPO("CoordinationGame-v0", n_steps=16, batch_size=16).save(tmp_path / "mappo.zip")
    with pytest.raises(ValueError, match=r"saved by sb3_ma2dbt\.mappo\.mappo\.MAPPO"):
        IPPO.load(tmp_path / "mappo.zip")


def test_same_seed_same_weights_and_trajectories():
    def train(seed):
        model = _model(seed=seed)
        model.learn(64)
        return [p.detach().clone() for p in model.policy.parameters()]

    a, b, c = train(3), train(3), train(4)
    assert all(th.equal(x, y) for x, y in zip(a, b))
    assert not all(th.equal(x, y) for x, y in zip(a, c))


def test_logging_keys(tmp_path):
    model = _model()
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn(64)
    with open(tmp_path / "progress.csv") as f:
        header = next(csv.reader(f))
    keys = ("train/policy_gradient_loss", "train/value_loss", "train/entropy_loss", "train/approx_kl", "rollout/ep_rew_mean")
    for key in keys:
        assert key in header


def test_black_death_env_trains():
    model = IPPO(DyingEnv(n_agents=3, horizon=4), n_copies=2, n_steps=8, batch_size=16, seed=0)
    model.learn(96)
    assert model.num_timesteps == 96


def test_bad_input():
    with pytest.raises(ValueError, match="not an env id"):
        IPPO("CartPole-v1")
    with pytest.raises(TypeError, match="use MAPPO"):
        IPPO("MlpPolicy", gym.make("CoordinationGame-v0"))
    with pytest.raises(TypeError, match="ParallelEnv"):
        IPPO("MlpPolicy", 3)
    with pytest.raises(ValueError, match="env_kwargs only apply"):
        IPPO(coordination.parallel_env(), env_kwargs={"n_agents": 3})
    with pytest.raises(ValueError, match="n_copies"):
        IPPO("CoordinationGame-v0", n_copies=0)

    class DictObs(DyingEnv):
        def observation_space(self, agent):
            return spaces.Dict({"x": spaces.Box(0, 1, (2,))})

    with pytest.raises(TypeError, match="Box observations"):
        IPPO(DictObs())


def test_learns_the_coordination_game():
    """8 000 agent-steps (4 000 team-steps): ≥ 3 (random −2.5; IPPO's u = 2 equilibrium is 3.6, the optimum 8)."""
    model = IPPO("CoordinationGame-v0", n_copies=4, n_steps=32, batch_size=128, seed=0, device="cpu")
    model.learn(8000)
    mean, _ = evaluate_policy(model, gym.make("CoordinationGame-v0"), n_eval_episodes=20, deterministic=True, warn=False)
    assert mean >= 3.0
