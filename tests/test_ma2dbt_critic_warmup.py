"""``critic_warmup``: the first rollouts train the Q critic and the value head only, then the actor joins."""

from __future__ import annotations

import pytest
import torch as th

from sb3_ma2dbt import MA2DBT

SMALL = {"d_model": 16, "transformer_kwargs": {"delight_n_min": 2, "delight_n_max": 4}}


def _model(**kwargs) -> MA2DBT:
    return MA2DBT(
        "CoordinationGame-v0",
        n_steps=16,
        batch_size=16,
        n_epochs=2,
        baseline="counterfactual",
        policy_kwargs=SMALL,
        seed=0,
        device="cpu",
        **kwargs,
    )


def _snapshot(module: th.nn.Module) -> dict[str, th.Tensor]:
    return {k: v.detach().clone() for k, v in module.state_dict().items()}


def _changed(before: dict[str, th.Tensor], module: th.nn.Module) -> bool:
    return any(not th.equal(before[k], v) for k, v in module.state_dict().items())


def test_the_actor_head_stays_put_during_the_warmup_and_learns_after_it():
    model = _model(critic_warmup=32)  # two rollouts of 16 team-steps
    head, critic, value = (_snapshot(m) for m in (model.policy.action_head, model.critic, model.policy.value_head))
    model.learn(32)  # both rollouts inside the warm-up (num_timesteps 16 and 32 ≤ 32)
    assert not _changed(head, model.policy.action_head)  # only the policy-gradient and entropy terms reach it
    assert _changed(critic, model.critic) and _changed(value, model.policy.value_head)
    model.learn(16, reset_num_timesteps=False)  # 48 > 32: the actor's terms are on
    assert _changed(head, model.policy.action_head)


def test_without_warmup_the_first_update_moves_the_actor():
    model = _model()
    head = _snapshot(model.policy.action_head)
    model.learn(16)
    assert _changed(head, model.policy.action_head)


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [({"critic_warmup": -1}, "critic_warmup must be ≥ 0"), ({"critic_warmup": 16, "baseline": "gae"}, "use a Q baseline")],
)
def test_a_bad_critic_warmup_is_refused_by_name(kwargs, needle):
    settings = {"baseline": "counterfactual", **kwargs}
    with pytest.raises(ValueError, match=needle):
        MA2DBT("CoordinationGame-v0", n_steps=16, batch_size=16, policy_kwargs=SMALL, device="cpu", **settings)
