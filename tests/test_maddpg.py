"""MADDPG: Gumbel-softmax actors, centralised critics, target updates, masks, bad arguments, and learning on the
coordination game.

Save/load (with the target networks and the optimizers' moments), determinism, logging and bad input:
test_save_load.py, test_deterministic.py, test_logging.py, test_bad_input.py.
"""

import copy

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy

from sb3_ma2dbt import TeamEnv
from sb3_ma2dbt.maddpg.policies import straight_through_gumbel
from sb3_ma2dbt.maddpg import MADDPG
from tests.dummy_envs import DyingEnv

FAST = {"learning_starts": 16, "batch_size": 16, "train_freq": 4, "buffer_size": 1000}


def _model(env="CoordinationGame-v0", seed=0, **kwargs):
    return MADDPG("MlpPolicy", env, seed=seed, device="cpu", **{**FAST, **kwargs})


def test_constructor_forms_and_networks():
    env = gym.make("CoordinationGame-v0")
    forms = (MADDPG("CoordinationGame-v0", **FAST), MADDPG("MlpPolicy", env, **FAST), MADDPG(env="GoTogether-v0", **FAST))
    for model in forms:
        policy = model.policy
        assert len(policy.actors) == len(policy.critics) == policy.n_agents == 2
        first = next(m for m in policy.critics[0] if isinstance(m, th.nn.Linear))
        assert first.in_features == 2 * policy.obs_dim + 2 * policy.option_dim  # every observation and one-hot action
    defaults = MADDPG("CoordinationGame-v0")
    assert (defaults.learning_rate, defaults.gamma, defaults.batch_size, defaults.tau, defaults.max_grad_norm) == (
        1e-2,
        0.95,
        1024,
        0.01,
        0.5,
    )


def test_straight_through_gumbel_softmax():
    th.manual_seed(0)
    logits = th.randn(64, 5, requires_grad=True)
    sample = straight_through_gumbel(logits, [3, 2])
    assert th.all(sample.sum(-1) == 2) and th.all((sample == 0) | (sample == 1))  # one-hot per sub-action
    (sample * th.arange(5.0)).sum().backward()
    assert logits.grad is not None and logits.grad.abs().sum() > 0  # the softmax gradient passes through
    masked = th.where(th.tensor([True, False, True, True, False]), logits.detach()[:1], th.tensor(-1e8))
    picks = straight_through_gumbel(masked.expand(1000, -1), [3, 2])
    assert picks[:, 1].sum() == 0 and picks[:, 4].sum() == 0  # masked options are never drawn


def test_one_hot_and_actor_objective_by_hand():
    policy = _model().policy
    actions = th.tensor([[2, 0, 1, 1]])
    np.testing.assert_array_equal(policy.one_hot(actions)[0].numpy(), [[0, 0, 1, 1, 0, 0], [0, 1, 0, 0, 1, 0]])
    obs = th.rand(1, 2, 5)
    joint = policy.one_hot(actions)
    own = policy.one_hot(th.tensor([[0, 0, 0, 0]]))
    q_own = policy.q_of_own_action(obs, joint, own)
    for i in range(2):
        expected = joint.clone()
        expected[:, i] = own[:, i]  # agent i's action replaced, the other's from the buffer
        assert th.allclose(q_own[:, i], policy.q_values(obs, expected)[:, i])


def test_update_moves_targets_by_polyak():
    model = _model(learning_starts=0, train_freq=1000, tau=0.1)
    model.learn(32)  # fills the buffer, no update yet
    before_online = copy.deepcopy(model.policy.critics.state_dict())
    before_target = copy.deepcopy(model.policy.critics_target.state_dict())
    model.train(gradient_steps=1, batch_size=16)
    after_online = model.policy.critics.state_dict()
    for name, target in model.policy.critics_target.state_dict().items():
        assert not th.equal(after_online[name], before_online[name])
        th.testing.assert_close(target, 0.9 * before_target[name] + 0.1 * after_online[name])


def test_masks_in_exploration_and_learned_actions():
    env = make_vec_env(lambda: TeamEnv(DyingEnv(n_agents=3, horizon=3, masks=True)), n_envs=2, seed=0)
    model = MADDPG("MlpPolicy", env, seed=0, device="cpu", **{**FAST, "learning_starts": 24})
    model.learn(60)
    buf = model.replay_buffer
    actions = buf.actions[: buf.pos].reshape(-1, 3, 2).astype(int)  # both phases: random (< 24 steps) and learned
    masks = buf.action_masks[: buf.pos].reshape(-1, 3, 5)
    assert buf.masks_seen
    chosen = np.concatenate(
        [np.take_along_axis(masks[..., :3], actions[..., :1], 2), np.take_along_axis(masks[..., 3:], actions[..., 1:], 2)], 2
    )
    assert chosen.all()  # every stored action is valid under the mask it was chosen with
    dead = masks.sum(-1) == 2  # only option 0 of each sub-action: an agent that has left
    assert dead.any() and np.all(actions[dead] == 0)
    assert np.all(actions[..., 0][~dead] != 0)  # DyingEnv masks option 0 of sub-action 0 of live agents


def test_bad_arguments():
    """MADDPG's own arguments (the cross-cutting bad input is in test_bad_input.py)."""
    with pytest.raises(ValueError, match="gumbel_tau"):
        _model(policy_kwargs={"gumbel_tau": 0.0})


def test_learns_the_coordination_game():
    """2 500 team-steps: a deterministic return ≥ 2 (random: −2.5; the u = 2 equilibrium: 3.6)."""
    model = MADDPG("CoordinationGame-v0", learning_starts=300, batch_size=128, train_freq=10, seed=0, device="cpu")
    model.learn(2500)
    mean, _ = evaluate_policy(model, gym.make("CoordinationGame-v0"), n_eval_episodes=20, deterministic=True, warn=False)
    assert mean >= 2.0
