"""``team_attention=False``: each agent's tokens see only that agent, so the joint policy is decentralised.

Checked against what the option claims rather than against the code's own masks: an agent's token distributions
must not move when the other agents' observations or choices change (they do move with the default, so the check
can fail) and must move with its own observation; sampled frequencies of two agents' tokens must match the product
of their marginals within Monte Carlo error; every decision path (torch with and without the key/value cache, compiled) must
score what the teacher-forced pass scores; the option must survive save/load and refuse what it cannot do.
"""

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.utils import FloatSchedule

from sb3_ma2dbt.common.fast_decode import load_library
from sb3_ma2dbt.ma2dbt.policies import TeamTransformerPolicy
from tests.test_fast_decode import _check_matches_torch
from tests.test_ma2dbt_autoregressive import learn_save_load

NVEC = (3, 2, 4)
N_AGENTS = 3
SMALL = {"d_model": 16, "transformer_kwargs": {"delight_n_min": 2, "delight_n_max": 4}}
#: network variants every decision path is checked on
VARIANTS = [{}, {"n_blocks": 2}, {"block": "vanilla", "n_head": 2}, {"split_actions": False}, {"autoregressive": False}]
compiled = pytest.mark.skipif(load_library() is None, reason="no C compiler: the compiled path is unavailable")


def _policy(team_attention: bool, seed: int = 0, **kwargs) -> TeamTransformerPolicy:
    """A small policy whose action distribution is far from uniform and whose option embeddings matter."""
    th.manual_seed(seed)
    obs_space = spaces.Box(-1.0, 1.0, (N_AGENTS, 5), dtype=np.float32)
    act_space = spaces.MultiDiscrete(list(NVEC) * N_AGENTS)
    policy = TeamTransformerPolicy(
        obs_space, act_space, FloatSchedule(1e-3), team_attention=team_attention, **{**SMALL, **kwargs}
    )
    policy.set_training_mode(False)
    with th.no_grad():
        policy.action_head.weight.mul_(100.0)
        policy.option_embed.weight.mul_(3.0)
        for name, p in policy.named_parameters():  # sharper attention, so that what it attends to matters
            if ".attn." in name or "cross_attn" in name or "dextra" in name:
                p.mul_(3.0)
    return policy


def _obs(batch: int, seed: int = 0) -> th.Tensor:
    generator = np.random.default_rng(seed)
    return th.as_tensor(generator.uniform(-1, 1, (batch, N_AGENTS, 5)).astype(np.float32))


def _random_actions(batch: int, seed: int) -> th.Tensor:
    generator = np.random.default_rng(seed)
    return th.as_tensor(np.stack([generator.integers(0, m, batch) for m in NVEC * N_AGENTS], axis=1))


def _agent_tokens(policy: TeamTransformerPolicy, agent: int) -> th.Tensor:
    return (policy.tok_agent == agent).nonzero().squeeze(1)


@pytest.mark.parametrize("kwargs", [{}, {"n_blocks": 2}, {"block": "vanilla", "n_head": 2}, {"split_actions": False}])
def test_an_agents_distributions_ignore_the_other_agents_only_without_team_attention(kwargs):
    obs, actions = _obs(16, seed=1), _random_actions(16, seed=1)
    other_obs, other_actions = _obs(16, seed=2), _random_actions(16, seed=2)
    for team_attention in (True, False):
        policy = _policy(team_attention, **kwargs)
        for agent in range(N_AGENTS):
            tokens = _agent_tokens(policy, agent)
            others = [i for i in range(N_AGENTS) if i != agent]
            obs2, actions2 = obs.clone(), actions.clone()
            obs2[:, others] = other_obs[:, others]  # every other agent sees something else ...
            columns = [i * len(NVEC) + j for i in others for j in range(len(NVEC))]
            actions2[:, columns] = other_actions[:, columns]  # ... and chooses something else
            with th.no_grad():
                values1, _, _, probs1 = policy._teacher_forced(obs, actions, None)
                values2, _, _, probs2 = policy._teacher_forced(obs2, actions2, None)
            moved = (probs1[:, tokens] - probs2[:, tokens]).abs().amax().item()
            moved_value = (values1[:, agent] - values2[:, agent]).abs().amax().item()
            if team_attention:
                assert moved > 0.02 and moved_value > 1e-4  # the default sees the team: the checks below can fail
            else:
                assert moved < 1e-6 and moved_value < 1e-6
        if not team_attention:  # ... but its own observation moves it
            obs3 = obs.clone()
            obs3[:, 0] = other_obs[:, 0]
            with th.no_grad():
                probs3 = policy._teacher_forced(obs3, actions, None)[3]
            assert (probs1[:, _agent_tokens(policy, 0)] - probs3[:, _agent_tokens(policy, 0)]).abs().amax() > 0.02


@pytest.mark.parametrize("fast", [False, pytest.param(True, marks=compiled)])
def test_sampled_agents_are_independent(fast):
    policy = _policy(False)
    n = 6000
    obs = _obs(1).expand(n, -1, -1).contiguous()
    th.manual_seed(0)
    tokens = policy.actions_to_tokens(policy.sample(obs, fast=fast)[0])
    # marginals of agent 0's first token and of agent 1's first token: from the teacher-forced pass (they do not
    # depend on earlier choices: a first token of its agent, whose decoder sees the start token and its own row)
    with th.no_grad():
        probs = policy._teacher_forced(obs[:1], policy.tokens_to_actions(tokens[:1]), None)[3][0]
    a, b = int(_agent_tokens(policy, 0)[0]), int(_agent_tokens(policy, 1)[0])
    ma, mb = NVEC[0], NVEC[0]
    joint = np.outer(probs[a, :ma].numpy(), probs[b, :mb].numpy())
    freq = np.zeros((ma, mb))
    np.add.at(freq, (tokens[:, a].numpy(), tokens[:, b].numpy()), 1.0 / n)
    sigma = np.sqrt(joint * (1 - joint) / n)
    assert (np.abs(freq - joint) <= 4.5 * sigma + 2e-3).all(), (freq, joint)
    assert max(probs[a, :ma].max().item(), probs[b, :mb].max().item()) < 0.99  # both tokens random: a real test


@pytest.mark.parametrize("kwargs", VARIANTS)
def test_torch_decoding_scores_like_the_teacher_forced_pass(kwargs):
    policy = _policy(False, **kwargs)
    obs = _obs(8, seed=4)
    for use_cache in (True, False):
        th.manual_seed(0)
        actions, values, log_prob = policy.sample(obs, fast=False, use_cache=use_cache)
        with th.no_grad():
            values_tf, log_prob_tf, _ = policy.evaluate_actions(obs, actions)
        th.testing.assert_close(log_prob, log_prob_tf, atol=1e-5, rtol=0)
        th.testing.assert_close(values, values_tf, atol=1e-5, rtol=0)


@compiled
@pytest.mark.parametrize("kwargs", VARIANTS)
def test_compiled_path_scores_like_the_torch_path(kwargs):
    policy = _policy(False, **kwargs)
    obs = _obs(8, seed=5)
    _check_matches_torch(policy, obs)  # sampled log-probs and values, deterministic choices
    th.manual_seed(0)
    redecoded = policy._fast_decision(policy, obs, True, None, redecode=True)
    th.testing.assert_close(redecoded[2], policy.sample(obs, deterministic=True, fast=False)[2], atol=1e-5, rtol=0)


def test_refuses_what_it_cannot_do():
    with pytest.raises(ValueError, match="each agent's tokens in a row"):
        _policy(False, decision_order="action")
    with pytest.raises(ValueError, match="standard cross-attention"):
        _policy(False, block="vanilla", transformer_kwargs={"norm": "post", "cross_attention": "mat"})
    _policy(False, decision_order="action", split_actions=False)  # one token per agent: any order is in a row


def test_learn_save_load_keeps_the_option(tmp_path):
    assert learn_save_load(tmp_path, "team_attention", False).enc_mask is not None
