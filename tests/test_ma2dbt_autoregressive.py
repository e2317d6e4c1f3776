"""``autoregressive=False``: the decoder's conditioning on earlier choices cut, so the joint policy factorises.

Checked independently of the code's own factorisation claim: the per-token distributions of the teacher-forced
pass must not move when earlier tokens' choices change (they do move with the default, so the check can fail),
sampled joint frequencies of two tokens must match the product of their marginals within Monte Carlo error on
both decision paths, the compiled path must score what the torch path scores, and the option must survive
save/load.
"""

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.utils import FloatSchedule

from sb3_ma2dbt import MA2DBT, TeamEnv
from sb3_ma2dbt.common.fast_decode import load_library
from sb3_ma2dbt.ma2dbt.policies import TeamTransformerPolicy
from tests.dummy_envs import DyingEnv
from tests.test_fast_decode import _check_matches_torch

NVEC = (3, 2, 4)
SMALL = {"d_model": 16, "transformer_kwargs": {"delight_n_min": 2, "delight_n_max": 4}}
compiled = pytest.mark.skipif(load_library() is None, reason="no C compiler: the compiled path is unavailable")


def _policy(autoregressive: bool, seed: int = 0, **kwargs) -> TeamTransformerPolicy:
    """A small policy whose action distribution is far from uniform and whose option embeddings matter."""
    th.manual_seed(seed)
    obs_space = spaces.Box(-1.0, 1.0, (3, 5), dtype=np.float32)
    act_space = spaces.MultiDiscrete(list(NVEC) * 3)
    policy = TeamTransformerPolicy(
        obs_space, act_space, FloatSchedule(1e-3), autoregressive=autoregressive, **{**SMALL, **kwargs}
    )
    policy.set_training_mode(False)
    with th.no_grad():
        policy.action_head.weight.mul_(100.0)
        policy.option_embed.weight.mul_(3.0)
    return policy


def _obs(policy: TeamTransformerPolicy, batch: int, seed: int = 0) -> th.Tensor:
    generator = np.random.default_rng(seed)
    return th.as_tensor(generator.uniform(-1, 1, (batch, *policy.observation_space.shape)).astype(np.float32))


def _random_actions(batch: int, seed: int) -> th.Tensor:
    generator = np.random.default_rng(seed)
    return th.as_tensor(np.stack([generator.integers(0, m, batch) for m in NVEC * 3], axis=1))


@pytest.mark.parametrize("order", ["agent", "action"])
def test_token_distributions_ignore_earlier_choices_only_without_autoregression(order):
    obs = _obs(_policy(True), 1).expand(16, -1, -1)
    for autoregressive in (False, True):
        policy = _policy(autoregressive, decision_order=order)
        with th.no_grad():
            probs = [policy._teacher_forced(obs, _random_actions(16, seed), None)[3] for seed in (1, 2)]
        moved = (probs[0] - probs[1]).abs().amax().item()
        if autoregressive:
            assert moved > 0.05  # the default conditions on earlier choices: the check below can fail
        else:
            assert moved < 1e-6
            assert (probs[0] - probs[0][:1]).abs().amax().item() < 1e-6  # every row: the same distributions


@pytest.mark.parametrize("fast", [False, pytest.param(True, marks=compiled)])
def test_sampled_pairs_follow_the_product_of_the_marginals(fast):
    policy = _policy(False)
    n = 6000
    obs = _obs(policy, 1).expand(n, -1, -1).contiguous()
    th.manual_seed(0)
    actions = policy.sample(obs, fast=fast)[0]
    tokens = policy.actions_to_tokens(actions)
    with th.no_grad():
        probs = policy._teacher_forced(obs[:1], actions[:1], None)[3][0]  # (L, m_max), the same for any actions
    for a, b in ((0, 1), (1, 2), (2, 5)):  # within agent 0, and across agents
        ma, mb = int(policy.type_sizes[policy.tok_type[a]]), int(policy.type_sizes[policy.tok_type[b]])
        joint = np.outer(probs[a, :ma].numpy(), probs[b, :mb].numpy())
        freq = np.zeros((ma, mb))
        np.add.at(freq, (tokens[:, a].numpy(), tokens[:, b].numpy()), 1.0 / n)
        sigma = np.sqrt(joint * (1 - joint) / n)
        assert (np.abs(freq - joint) <= 4.5 * sigma + 2e-3).all(), (a, b, freq, joint)
    assert probs[:, :2].amax().item() > 0.8  # far from uniform: the frequencies test something


@compiled
@pytest.mark.parametrize("variant", [{}, {"decision_order": "action", "n_blocks": 2}, {"split_actions": False}])
def test_compiled_path_scores_like_the_torch_path(variant):
    policy = _policy(False, **variant)
    _check_matches_torch(policy, _obs(policy, 8))  # sampled log-probs and values, deterministic choices


def learn_save_load(tmp_path, option: str, value: object) -> TeamTransformerPolicy:
    """Train a little with ``policy_kwargs={option: value}``, save, load: the loaded policy keeps the option and
    scores stored actions as the trained one does; a model built without it has the default (not ``value``).

    :return: the loaded policy
    """
    env = make_vec_env(lambda: TeamEnv(DyingEnv(n_agents=3, horizon=4)), n_envs=2, seed=0)
    model = MA2DBT(
        "MlpPolicy", env, n_steps=8, batch_size=16, n_epochs=1, seed=0, device="cpu",
        policy_kwargs={"d_model": 16, option: value},
    )  # fmt: skip
    model.learn(32)
    model.save(tmp_path / "m.zip")
    loaded = MA2DBT.load(tmp_path / "m.zip", device="cpu")
    assert getattr(loaded.policy, option) == value
    assert getattr(MA2DBT("MlpPolicy", env, n_steps=8, device="cpu").policy, option) != value
    obs = th.as_tensor(env.reset()).float()
    actions = loaded.policy.sample(obs, fast=False)[0]
    with th.no_grad():
        expected = model.policy.evaluate_actions(obs, actions)[1]
        th.testing.assert_close(loaded.policy.evaluate_actions(obs, actions)[1], expected)
    return loaded.policy


def test_learn_save_load_keeps_the_option(tmp_path):
    learn_save_load(tmp_path, "autoregressive", False)
