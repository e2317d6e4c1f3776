"""``critic_bootstrap="expected"``: the Q critic's TD(λ) targets bootstrap from eq. 22's expectation over π of the
next step's Q̂ instead of the next taken joint action's.

Checked by hand on a small tensor, then on a rollout against a step-by-step loop in numpy over the target critic's
and the policy's outputs (the next state's expectation, the episode ends, the bootstrap after the last step).
"""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.callbacks import BaseCallback

from sb3_ma2dbt import MA2DBT
from sb3_ma2dbt.ma2dbt.baselines import expected_bootstrap

SMALL = {"d_model": 16, "transformer_kwargs": {"delight_n_min": 2, "delight_n_max": 4}}


def test_expected_bootstrap_by_hand():
    q = th.tensor([[[1.0, 3.0], [2.0, 4.0]]])  # one team-step, two tokens, two options
    probs = th.tensor([[[0.5, 0.5], [0.25, 0.75]]])
    # token 0: 0.5·1 + 0.5·3 = 2; token 1: 0.25·2 + 0.75·4 = 3.5
    assert expected_bootstrap(q, probs, "all").tolist() == [2.75]  # their mean
    assert expected_bootstrap(q, probs, "prefix").tolist() == [2.0]  # the first token's: V̂(s)
    masked = th.tensor([[[1.0, 0.0], [0.0, 1.0]]])  # a masked option has probability 0
    assert expected_bootstrap(q, masked, "all").tolist() == [2.5]


class _Check(BaseCallback):
    """At each rollout's end, the targets recomputed step by step from the target critic and the policy."""

    def __init__(self, lam: float) -> None:
        super().__init__()
        self.lam = lam
        self.checked = 0

    def _on_step(self) -> bool:
        return True

    def _expectation(self, states, obs, actions, masks) -> np.ndarray:
        model = self.model
        with th.no_grad():
            _, tokens, probs = model.policy.token_probs(obs, actions, masks)
            q = model.critic_target(states, tokens)
        per_token = (probs * q).sum(-1).numpy()  # (B, L)
        return per_token.mean(-1) if model.critic_target.context == "all" else per_token[:, 0]

    def _on_rollout_end(self) -> None:
        model, buffer = self.model, self.model.rollout_buffer
        steps, envs = buffer.buffer_size, buffer.n_envs
        expect = np.zeros((steps + 1, envs))
        for t in range(steps):
            masks = None if buffer.action_masks is None else th.as_tensor(buffer.action_masks[t])
            expect[t] = self._expectation(
                th.as_tensor(buffer.states[t]), th.as_tensor(buffer.observations[t]), th.as_tensor(buffer.actions[t]), masks
            )
        last_masks = self.locals["masks_tensor"]
        expect[steps] = self._expectation(
            th.as_tensor(model._last_states), self.locals["last_obs"], self.locals["next_actions"], last_masks
        )
        rewards = buffer.rewards.mean(-1)
        dones = np.concatenate([buffer.episode_starts[1:], np.asarray(self.locals["dones"], dtype=np.float32)[None]])
        targets = np.zeros((steps, envs))
        following = expect[steps]
        for t in reversed(range(steps)):
            nxt = expect[t + 1] if t == steps - 1 else (1 - self.lam) * expect[t + 1] + self.lam * following
            targets[t] = rewards[t] + model.gamma * (1.0 - dones[t]) * nxt
            following = targets[t]
        assert dones.sum() > 0  # the check covers episode ends
        np.testing.assert_allclose(buffer.critic_targets, targets, rtol=1e-5, atol=1e-5)
        self.checked += 1


@pytest.mark.parametrize("lam", [0.0, 0.8])
@pytest.mark.parametrize("baseline", ["counterfactual", "counterfactual_prefix"])
def test_rollout_targets_bootstrap_from_the_expectation(lam, baseline):
    model = MA2DBT(
        "CoordinationGame-v0",
        n_steps=16,
        batch_size=8,
        n_epochs=1,
        baseline=baseline,
        critic_bootstrap="expected",
        critic_lambda=lam,
        critic_tau=0.5,  # the target critic moves between rollouts: later rollouts check a changed one
        policy_kwargs=SMALL,
        device="cpu",
        seed=0,
    )
    check = _Check(lam)
    model.learn(64, callback=check)
    assert check.checked == 64 // (16 * model.n_envs)
    assert check.checked >= 2


def test_the_default_bootstraps_from_the_taken_action_and_bad_values_are_refused(tmp_path):
    model = MA2DBT("CoordinationGame-v0", baseline="counterfactual", policy_kwargs=SMALL, device="cpu")
    assert model.critic_bootstrap == "taken"
    with pytest.raises(ValueError, match="critic_bootstrap must be one of"):
        MA2DBT("CoordinationGame-v0", baseline="counterfactual", critic_bootstrap="mean", device="cpu")
    with pytest.raises(ValueError, match="baseline='gae' does not have"):
        MA2DBT("CoordinationGame-v0", critic_bootstrap="expected", device="cpu")
    model = MA2DBT("CoordinationGame-v0", baseline="counterfactual", critic_bootstrap="expected", policy_kwargs=SMALL)
    model.save(tmp_path / "m.zip")
    assert MA2DBT.load(tmp_path / "m.zip", device="cpu").critic_bootstrap == "expected"
