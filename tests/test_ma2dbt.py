"""MA2DBT: construction forms, the two decoding paths, masks, death masking, bad arguments.

Save/load, determinism, logging and bad input, for MA2DBT and its presets: test_save_load.py,
test_deterministic.py, test_logging.py, test_bad_input.py.
"""

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3.common.env_util import make_vec_env

from sb3_ma2dbt import MA2DBT, TeamEnv
from tests.dummy_envs import DyingEnv

SMALL = {"d_model": 16, "transformer_kwargs": {"delight_n_min": 2, "delight_n_max": 4}}
FAST = {"n_steps": 16, "batch_size": 16, "n_epochs": 2}
MAT_BLOCKS = {"norm": "post", "cross_attention": "mat"}

POLICY_VARIANTS = [
    {"block": "delight", "decision_order": "agent", "split_actions": True},
    {"block": "delight", "decision_order": "action", "split_actions": True},
    {"block": "vanilla", "decision_order": "agent", "split_actions": True, "n_head": 2},
    {"block": "vanilla", "decision_order": "action", "split_actions": True, "n_blocks": 2},
    {"block": "vanilla", "decision_order": "agent", "split_actions": False},
    {"block": "delight", "decision_order": "agent", "split_actions": False, "n_blocks": 2},
    # MAT's blocks (post-LN, encoder row as query/residual of the second decoder attention): the torch path
    {"block": "vanilla", "decision_order": "agent", "split_actions": False, "transformer_kwargs": MAT_BLOCKS},
    {"block": "vanilla", "decision_order": "action", "split_actions": True, "n_blocks": 2, "transformer_kwargs": MAT_BLOCKS},
]
SPLIT_VARIANTS = [v for v in POLICY_VARIANTS if v["split_actions"]]


def _model(env="CoordinationGame-v0", seed=0, **policy_kwargs):
    kwargs = {**SMALL, **policy_kwargs}
    return MA2DBT("MlpPolicy", env, policy_kwargs=kwargs, seed=seed, device="cpu", **FAST)


def _random_masks(policy, batch, generator):
    """Random valid flat masks: every sub-action keeps at least one option."""
    sizes = np.tile(policy.nvec_agent, policy.n_agents)
    masks = []
    for _ in range(batch):
        row = []
        for m in sizes:
            mask = generator.random(m) < 0.6
            mask[generator.integers(m)] = True
            row.append(mask)
        masks.append(np.concatenate(row))
    return th.as_tensor(np.stack(masks))


def test_constructor_forms():
    env = gym.make("CoordinationGame-v0")
    for model in (
        MA2DBT("CoordinationGame-v0", **FAST),
        MA2DBT("MlpPolicy", env, **FAST),
        MA2DBT(policy="MlpPolicy", env=env, **FAST),
        MA2DBT(env="CoordinationGame-v0", **FAST),
    ):
        assert model.env.num_envs == 1
        assert model.policy.n_tokens == 4


def test_learn_without_argument_uses_default_budget(monkeypatch):
    import sb3_ma2dbt.ma2dbt.ma2dbt as module

    model = _model()
    seen = {}
    original = MA2DBT.collect_rollouts

    def spy(self, *args, **kwargs):
        seen["total"] = self._total_timesteps
        self.num_timesteps = self._total_timesteps  # stop after one rollout
        return original(self, *args, **kwargs)

    monkeypatch.setattr(MA2DBT, "collect_rollouts", spy)
    model.learn()
    assert seen["total"] == module.DEFAULT_TOTAL_TIMESTEPS == 100_000


@pytest.mark.parametrize("variant", POLICY_VARIANTS, ids=lambda v: "-".join(str(x) for x in v.values()))
def test_rollout_and_teacher_forced_log_probs_agree(variant):
    model = _model(env=gym.make("CoordinationGame-v0", n_agents=3, n_sub=3), **variant)
    policy = model.policy
    generator = np.random.default_rng(0)
    model.observation_space.seed(0)
    obs = th.as_tensor(np.stack([model.observation_space.sample() for _ in range(5)]))
    for masks in (None, _random_masks(policy, 5, generator)):
        actions, values, log_prob = policy.sample(obs, action_masks=masks)
        values_tf, log_prob_tf, entropy = policy.evaluate_actions(obs, actions, masks)
        assert log_prob.shape == (5, policy.n_tokens)
        th.testing.assert_close(log_prob_tf, log_prob, atol=1e-5, rtol=0)
        th.testing.assert_close(values_tf, values, atol=1e-5, rtol=0)  # the rollout may run the compiled path
        assert th.isfinite(entropy).all() and (entropy >= -1e-6).all()
        if masks is not None:  # sampled actions are valid options
            flat = masks.numpy()
            offsets = np.concatenate([[0], np.cumsum(np.tile(policy.nvec_agent, policy.n_agents))[:-1]])
            assert flat[np.arange(5)[:, None], offsets + actions.numpy()].all()


@pytest.mark.parametrize("variant", SPLIT_VARIANTS, ids=lambda v: "-".join(str(x) for x in v.values()))
def test_no_token_sees_later_tokens(variant):
    model = _model(env=gym.make("CoordinationGame-v0", n_agents=3, n_sub=3), **variant)
    policy = model.policy
    obs = th.as_tensor(np.stack([model.observation_space.sample() for _ in range(4)]))
    actions = th.as_tensor(np.stack([model.action_space.sample() for _ in range(4)]))
    tokens = policy.actions_to_tokens(actions)
    _, base, _ = policy.evaluate_actions(obs, actions)
    for t in range(policy.n_tokens):
        changed_tokens = tokens.clone()
        changed_tokens[:, t:] = (changed_tokens[:, t:] + 1) % 3
        _, log_prob, _ = policy.evaluate_actions(obs, policy.tokens_to_actions(changed_tokens))
        th.testing.assert_close(log_prob[:, :t], base[:, :t], atol=1e-6, rtol=0)
        assert not th.allclose(log_prob[:, t:], base[:, t:])  # the changed tokens do change


def test_token_orders():
    env = gym.make("CoordinationGame-v0", n_agents=2, n_sub=3)
    agent = _model(env=env, decision_order="agent").policy
    action = _model(env=env, decision_order="action").policy
    assert agent.tok_agent.tolist() == [0, 0, 0, 1, 1, 1] and agent.tok_type.tolist() == [0, 1, 2, 0, 1, 2]
    assert action.tok_agent.tolist() == [0, 1, 0, 1, 0, 1] and action.tok_type.tolist() == [0, 0, 1, 1, 2, 2]
    flat = th.tensor([[0, 1, 2, 2, 1, 0]])
    assert action.actions_to_tokens(flat).tolist() == [[0, 2, 1, 1, 2, 0]]
    assert th.equal(action.tokens_to_actions(action.actions_to_tokens(flat)), flat)


def test_product_view_digits():
    env = TeamEnv(DyingEnv(n_agents=2, nvec=(3, 2)))
    policy = _model(env=env, split_actions=False).policy
    assert policy.n_tokens == 2 and policy.type_sizes.tolist() == [6]
    flat = th.tensor([[2, 1, 0, 1]])  # agent 0: (2, 1) -> 2*2+1 = 5; agent 1: (0, 1) -> 1
    assert policy.actions_to_tokens(flat).tolist() == [[5, 1]]
    assert th.equal(policy.tokens_to_actions(th.tensor([[5, 1]])), flat)


def test_masks_are_respected_in_rollout():
    env = make_vec_env(lambda: TeamEnv(DyingEnv(n_agents=3, masks=True)), n_envs=2, seed=0)
    model = MA2DBT("MlpPolicy", env, policy_kwargs=SMALL, seed=0, n_steps=8, batch_size=8, n_epochs=1)
    model.learn(16)
    buffer = model.rollout_buffer
    actions = buffer.actions.reshape(-1, 6)
    live = buffer.action_masks.reshape(-1, 15)
    # option 0 of every sub-action is masked for live agents: it is never taken by a live agent
    offsets = np.array([0, 3, 5, 8, 10, 13])
    assert live[np.arange(len(actions))[:, None], offsets + actions].all()


def test_predict_single_and_batch_and_masks():
    model = _model()
    env = gym.make("CoordinationGame-v0")
    obs, _ = env.reset(seed=0)
    action, state = model.predict(obs, deterministic=True)
    assert action.shape == (4,) and state is None
    batch, _ = model.predict(np.stack([obs, obs]), deterministic=True)
    assert batch.shape == (2, 4) and (batch[0] == action).all()
    mask = np.ones(12, dtype=bool)
    mask[[0, 1]] = False  # agent 0, sub-action 0: only option 2
    for _ in range(5):
        assert model.predict(obs, action_masks=mask)[0][0] == 2
    env.step(action)


def test_vec_env_and_death_masking_trains():
    env = make_vec_env(lambda: TeamEnv(DyingEnv(n_agents=3, horizon=2)), n_envs=3, seed=1)
    model = MA2DBT("MlpPolicy", env, policy_kwargs=SMALL, seed=0, n_steps=8, batch_size=12, n_epochs=2)
    model.learn(48)
    assert model.num_timesteps == 48


def test_bad_arguments():
    """MA2DBT's own arguments (the cross-cutting bad input is in test_bad_input.py)."""
    with pytest.raises(ValueError, match="decision_order"):
        _model(decision_order="random")
    with pytest.raises(ValueError, match="block"):
        _model(block="lstm")
    with pytest.raises(ValueError, match="value_loss"):
        MA2DBT("CoordinationGame-v0", value_loss="l1")
