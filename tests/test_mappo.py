"""MAPPO: construction forms, the critic's input and death masking, value normalisation, masks, bad arguments,
and learning on the coordination game.

Save/load (with the value normaliser's statistics), determinism, logging (with ``train/value_norm_mean``) and
bad input: test_save_load.py, test_deterministic.py, test_logging.py, test_bad_input.py.
"""

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy

from sb3_ma2dbt import TeamEnv
from sb3_ma2dbt.common.value_norm import ValueNorm
from sb3_ma2dbt.mappo import MAPPO
from tests.dummy_envs import DyingEnv

FAST = {"n_steps": 16, "batch_size": 16, "n_epochs": 2}

#: Mean return of the uniformly random policy on CoordinationGame-v0 (2 agents × 2 sub-actions, 8 steps):
#: the climbing table's mean payoff −31/9, divided by 11, times 8 steps.
RANDOM_RETURN = 8 * (-31 / 9) / 11


def _model(env="CoordinationGame-v0", seed=0, **kwargs):
    return MAPPO("MlpPolicy", env, seed=seed, device="cpu", **{**FAST, **kwargs})


def test_constructor_forms_and_critic_inputs():
    env = gym.make("CoordinationGame-v0")
    for model in (
        MAPPO("CoordinationGame-v0", **FAST),
        MAPPO("MlpPolicy", env, **FAST),
        MAPPO(env="CoordinationGame-v0", **FAST),
    ):
        assert model.policy.state_dim == 3  # the env's state_space
    fire = MAPPO("FireFighter-v0", **FAST)
    assert fire.policy.state_dim == 4 and fire.policy.n_agents == 3
    joint = _model(policy_kwargs={"state_dim": 0})
    first = next(m for m in joint.policy.critic if isinstance(m, th.nn.Linear))
    assert first.in_features == 2 * 5 + 5 + 2  # joint observation, own observation, agent id


def test_agent_specific_state_and_death_masking_by_hand():
    policy = _model().policy
    obs = th.arange(10, dtype=th.float32).reshape(1, 2, 5)
    state = th.tensor([[7.0, 8.0, 9.0]])
    x = policy.critic_input(obs, state, th.tensor([[1.0, 0.0]]))
    np.testing.assert_array_equal(x[0, 0].numpy(), [7, 8, 9, 0, 1, 2, 3, 4, 1, 0])
    np.testing.assert_array_equal(x[0, 1].numpy(), [0, 0, 0, 5, 6, 7, 8, 9, 0, 1])  # dead: the global part is zeroed
    joint = _model(policy_kwargs={"state_dim": 0}).policy.critic_input(obs, None, None)
    np.testing.assert_array_equal(joint[0, 1].numpy(), [*range(10), 5, 6, 7, 8, 9, 0, 1])
    with pytest.raises(ValueError, match="needs the env's state"):
        policy.critic_input(obs, None, None)


def test_value_norm_running_moments_by_hand():
    norm = ValueNorm()
    rng = np.random.default_rng(0)
    batches = [rng.normal(3.0, 2.0, size=n) for n in (5, 17, 40)]
    for batch in batches:
        norm.update(batch)
    data = np.concatenate(batches)
    assert float(norm.running_mean) == pytest.approx(data.mean(), rel=1e-5)
    assert float(norm.running_var) == pytest.approx(data.var(), rel=1e-5)
    x = th.tensor([1.0, -2.0, 10.0])
    th.testing.assert_close(norm.denormalize(norm.normalize(x)), x)
    assert {"running_mean", "running_var", "count"} <= set(norm.state_dict())


def test_rollout_stores_alive_flags_states_and_masked_actions():
    env = make_vec_env(lambda: TeamEnv(DyingEnv(n_agents=3, horizon=3, masks=True)), n_envs=2, seed=0)
    model = MAPPO("MlpPolicy", env, seed=0, n_steps=9, batch_size=18, n_epochs=1, device="cpu")
    assert model.policy.state_dim == 1
    model.learn(18)
    buf = model.rollout_buffer  # flattened by the update, env-major: (envs · steps, ...)
    alive = buf.alive.reshape(2, 9, 3)[0]
    # agent i leaves after i + 1 steps; the horizon 3 ends the episode: steps 0, 1, 2 of each episode
    np.testing.assert_array_equal(alive[:3], [[1, 1, 1], [0, 1, 1], [0, 0, 1]])
    np.testing.assert_array_equal(buf.states.reshape(2, 9)[0, :3], [0, 1, 2])
    actions = buf.actions.reshape(2, 9, 3, 2)
    live = buf.alive.reshape(2, 9, 3) > 0
    assert np.all(actions[..., 0][live] != 0)  # the env's mask forbids option 0 of sub-action 0
    assert np.all(actions[~live] == 0)  # dead agents may take option 0 only


def test_predict_honours_masks():
    model = _model()
    obs = np.stack([model.observation_space.sample() for _ in range(16)])
    mask = np.zeros((16, 12), dtype=bool)
    mask[:, [2, 3, 7, 9]] = True  # agent 0: options 2, 0; agent 1: options 1, 0
    for deterministic in (True, False):
        actions, _ = model.predict(obs, deterministic=deterministic, action_masks=mask)
        assert np.all(actions == [2, 0, 1, 0])


def test_bad_arguments():
    """MAPPO's own arguments (the cross-cutting bad input is in test_bad_input.py)."""
    with pytest.raises(ValueError, match="value_loss"):
        MAPPO("CoordinationGame-v0", value_loss="l1")


def test_learns_the_coordination_game():
    """2 000 team-steps: a deterministic return ≥ 3 (random: −2.5; the independent learners' u = 2 equilibrium: 3.6)."""
    model = MAPPO("CoordinationGame-v0", n_steps=64, batch_size=64, seed=0, device="cpu")
    model.learn(2000)
    mean, _ = evaluate_policy(model, gym.make("CoordinationGame-v0"), n_eval_episodes=20, deterministic=True, warn=False)
    assert RANDOM_RETURN == pytest.approx(-2.505, abs=1e-3)
    assert mean >= 3.0
