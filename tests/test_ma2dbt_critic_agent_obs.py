"""``critic_kwargs={"agent_obs": True}``: each Q token also sees its own agent's observation (the paper's Fig. 3).

Checked on the critic alone (a token's Q moves with its own agent's observation and no other's), then through
MA2DBT: the model trains with it, the critic's inputs reach it in the rollout and the update, and it survives
save and load. The default critic is unchanged (no observation network).
"""

from __future__ import annotations

import pytest
import torch as th

from sb3_ma2dbt import MA2DBT
from sb3_ma2dbt.ma2dbt.critic import TokenQCritic

SMALL = {"d_model": 16, "transformer_kwargs": {"delight_n_min": 2, "delight_n_max": 4}}


def _critic(context: str, obs_dim: int = 3) -> TokenQCritic:
    th.manual_seed(0)
    # two agents with two sub-actions of 2 and 3 options: tokens (agent 0: a, b), (agent 1: a, b)
    index = th.tensor([[0, 1, 0], [2, 3, 4], [0, 1, 0], [2, 3, 4]])
    valid = th.tensor([[True, True, False], [True, True, True]] * 2)
    return TokenQCritic(4, index, valid, 5, context=context, d_model=8, obs_dim=obs_dim, tok_agent=th.tensor([0, 0, 1, 1]))


@pytest.mark.parametrize("context", ["all", "prefix"])
def test_a_token_sees_its_own_agents_observation_only(context):
    critic = _critic(context)
    state, tokens = th.randn(5, 4), th.tensor([[1, 2, 0, 1]] * 5)
    obs = th.randn(5, 2, 3)
    q = critic(state, tokens, obs)
    moved = obs.clone()
    moved[:, 1] += th.randn(5, 3)  # agent 1's observation changes (not by a constant, which LayerNorm removes)
    q_moved = critic(state, tokens, moved)
    assert th.equal(q[:, :2], q_moved[:, :2])  # agent 0's tokens: the same
    assert not th.allclose(q[:, 2:], q_moved[:, 2:])  # agent 1's: moved
    assert th.equal(critic.joint_q(state, tokens, obs), critic.joint_q(state, tokens, obs))
    with pytest.raises(ValueError, match="pass obs"):
        critic(state, tokens)


def test_the_critic_needs_the_tokens_agents_with_observations():
    index, valid = th.zeros(4, 3, dtype=th.long), th.ones(4, 3, dtype=th.bool)
    with pytest.raises(ValueError, match="needs tok_agent"):
        TokenQCritic(4, index, valid, 3, obs_dim=3)
    assert TokenQCritic(4, index, valid, 3).obs_net is None


@pytest.mark.parametrize("baseline", ["counterfactual", "counterfactual_prefix"])
def test_ma2dbt_trains_with_the_agents_observations_in_its_critic_and_reloads(tmp_path, baseline):
    kwargs = {"n_steps": 16, "batch_size": 8, "n_epochs": 1, "baseline": baseline, "policy_kwargs": SMALL, "seed": 0}
    model = MA2DBT("CoordinationGame-v0", critic_kwargs={"agent_obs": True}, device="cpu", **kwargs)
    obs_dim = model.observation_space.shape[-1]
    assert model.critic.obs_dim == obs_dim and model.critic_target.obs_dim == obs_dim
    before = [p.detach().clone() for p in model.critic.obs_net.parameters()]
    model.learn(64)
    assert any(not th.equal(a, b) for a, b in zip(before, model.critic.obs_net.parameters()))  # it learned
    model.save(tmp_path / "m.zip")
    loaded = MA2DBT.load(tmp_path / "m.zip", device="cpu")
    state, tokens = th.randn(3, model.state_dim), th.zeros(3, model.policy.tok_agent.numel(), dtype=th.long)
    obs = th.randn(3, *model.observation_space.shape)
    assert th.equal(loaded.critic(state, tokens, obs), model.critic(state, tokens, obs))
    plain = MA2DBT("CoordinationGame-v0", device="cpu", **kwargs)
    assert plain.critic.obs_net is None
