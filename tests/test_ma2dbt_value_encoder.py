"""MA2DBT's ``separate_value_encoder``: values from an encoder of their own, checked by gradients and by hand.

With the option, the value loss must not move any actor parameter and the policy loss must not move the value
encoder (the point of the option), the compiled rollout path must hand out the same values as the torch path
(it computes the shared encoder's values and the policy replaces them), the values must be the value head on
the value encoder written out by hand, and the option must survive save/load while zips without it keep loading.
"""

import pytest
import torch as th
from stable_baselines3.common.env_util import make_vec_env

from sb3_ma2dbt import MA2DBT, TeamEnv
from tests.dummy_envs import DyingEnv

VALUE_PREFIXES = ("value_obs_embed.", "value_agent_embed", "value_encoder.", "value_head.")


def _env(n_envs: int = 2):
    return make_vec_env(lambda: TeamEnv(DyingEnv(n_agents=3, horizon=4)), n_envs=n_envs, seed=0)


def _model(separate: bool = True, **policy_kwargs) -> MA2DBT:
    kwargs = {"separate_value_encoder": separate, "d_model": 16, **policy_kwargs}
    return MA2DBT("MlpPolicy", _env(), n_steps=8, batch_size=16, n_epochs=1, seed=0, device="cpu", policy_kwargs=kwargs)


def _obs_actions(model: MA2DBT) -> tuple[th.Tensor, th.Tensor]:
    obs = th.as_tensor(model.env.reset()).float()
    with th.no_grad():
        actions = model.policy.sample(obs, fast=False)[0]
    return obs, actions


def test_the_losses_reach_only_their_own_parameters():
    model = _model()
    policy = model.policy
    obs, actions = _obs_actions(model)
    values, log_prob, entropy = policy.evaluate_actions(obs, actions)
    named = list(policy.named_parameters())
    value_grads = th.autograd.grad(values.square().sum(), [p for _, p in named], allow_unused=True)
    actor_grads = th.autograd.grad((log_prob.sum() + entropy.sum()), [p for _, p in named], allow_unused=True)
    for (name, _), g_value, g_actor in zip(named, value_grads, actor_grads, strict=True):
        is_value = name.startswith(VALUE_PREFIXES)
        moved_by_value = g_value is not None and bool(g_value.abs().sum() > 0)
        moved_by_actor = g_actor is not None and bool(g_actor.abs().sum() > 0)
        assert not (is_value and moved_by_actor), f"the policy loss moves {name}"
        assert not (not is_value and moved_by_value), f"the value loss moves {name}"
    assert any(g is not None and g.abs().sum() > 0 for (n, _), g in zip(named, value_grads) if n.startswith("value_encoder."))
    assert any(g is not None and g.abs().sum() > 0 for (n, _), g in zip(named, actor_grads) if n.startswith("encoder."))


def test_shared_encoder_gets_the_value_gradient_without_the_option():
    model = _model(separate=False)
    obs, actions = _obs_actions(model)
    values = model.policy.evaluate_actions(obs, actions)[0]
    encoder = [p for n, p in model.policy.named_parameters() if n.startswith("encoder.")]
    grads = th.autograd.grad(values.square().sum(), encoder, allow_unused=True)
    assert any(g is not None and g.abs().sum() > 0 for g in grads)
    assert not hasattr(model.policy, "value_encoder")


def test_values_are_the_value_head_on_the_value_encoder_by_hand():
    model = _model()
    policy = model.policy
    obs, actions = _obs_actions(model)
    with th.no_grad():
        rep = policy.value_encoder(policy.value_obs_embed(obs) + policy.value_agent_embed)
        by_hand = policy.value_head(rep).squeeze(-1)
        shared = policy.value_head(policy.encoder(policy.obs_embed(obs) + policy.agent_embed)).squeeze(-1)
        th.testing.assert_close(policy.evaluate_actions(obs, actions)[0], by_hand)
        th.testing.assert_close(policy.predict_values(obs), by_hand)
        assert (by_hand - shared).abs().max() > 1e-3  # two encoders, two answers: the check can fail
        slow = policy.sample(obs, fast=False)[1]
        fast = policy.sample(obs, fast=True)[1]
    th.testing.assert_close(slow, by_hand)
    th.testing.assert_close(fast, by_hand, atol=1e-5, rtol=1e-5)


def test_value_norm_maps_the_separate_values():
    model = _model(value_norm=True)
    policy = model.policy
    policy.value_norm.running_mean.fill_(5.0)
    policy.value_norm.running_var.fill_(4.0)
    obs, _ = _obs_actions(model)
    with th.no_grad():
        raw = policy.separate_values(obs)
        th.testing.assert_close(policy.predict_values(obs), raw * 2.0 + 5.0)
        th.testing.assert_close(policy.sample(obs)[1], raw * 2.0 + 5.0, atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("separate", [True, False])
def test_learn_save_load_keeps_the_option_and_the_values(tmp_path, separate):
    model = _model(separate=separate)
    model.learn(32)
    model.save(tmp_path / "m.zip")
    loaded = MA2DBT.load(tmp_path / "m.zip", device="cpu")
    assert loaded.policy.separate_value_encoder is separate
    obs, _ = _obs_actions(model)
    with th.no_grad():
        th.testing.assert_close(loaded.policy.predict_values(obs), model.policy.predict_values(obs))
