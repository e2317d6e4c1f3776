"""``critic_value_norm``: the Q critic learns standardised TD(λ) targets and is read in return units.

Checked against numpy: the running moments over every rollout's targets, the critic loss against an explicit
MSE on hand-standardised targets, the advantages' scale (Q(a) − Σ π Q = σ (q̂(a) − Σ π q̂): the mean cancels),
and the statistics through save/load.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.callbacks import BaseCallback

from sb3_ma2dbt import MA2DBT

SMALL = {"d_model": 16, "transformer_kwargs": {"delight_n_min": 2, "delight_n_max": 4}}
N_STEPS = 16


def _model(**kwargs) -> MA2DBT:
    settings = {"n_steps": N_STEPS, "batch_size": 8, "n_epochs": 1, "baseline": "counterfactual", "seed": 0}
    settings.update(kwargs)
    return MA2DBT("CoordinationGame-v0", policy_kwargs=SMALL, device="cpu", critic_value_norm=True, **settings)


class _Targets(BaseCallback):
    """Copies every rollout's critic targets; on the first rollout, recomputes its advantages with set statistics."""

    def __init__(self) -> None:
        super().__init__()
        self.targets: list[np.ndarray] = []
        self.rescaled: tuple[np.ndarray, np.ndarray] | None = None

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        buffer = self.model.rollout_buffer
        self.targets.append(buffer.critic_targets.copy())
        if self.rescaled is None:
            before = buffer.token_advantages.copy()
            norm = self.model.q_norm
            saved = {k: v.clone() for k, v in norm.state_dict().items()}
            norm.running_mean.fill_(5.0)
            norm.running_var.fill_(4.0)
            self.model._critic_advantages_and_targets(buffer, self.locals["next_actions"], self.locals["dones"])
            self.rescaled = (before, buffer.token_advantages.copy())
            norm.load_state_dict(saved)  # and the rollout as it was, for the update
            self.model._critic_advantages_and_targets(buffer, self.locals["next_actions"], self.locals["dones"])


def test_the_running_moments_are_those_of_every_rollouts_targets():
    model, record = _model(), _Targets()
    model.learn(3 * N_STEPS, callback=record)
    data = np.concatenate([t.reshape(-1) for t in record.targets]).astype(np.float64)
    assert data.std() > 0.05
    assert float(model.q_norm.running_mean) == pytest.approx(data.mean(), rel=1e-6, abs=1e-9)
    assert float(model.q_norm.running_var) == pytest.approx(data.var(), rel=1e-5)


def test_the_advantages_are_in_return_units():
    model, record = _model(), _Targets()
    model.learn(N_STEPS, callback=record)
    before, after = record.rescaled  # statistics (0, 1) then (mean 5, std 2): the mean cancels, the std scales
    assert np.abs(before).max() > 1e-5
    np.testing.assert_allclose(after, 2.0 * before, rtol=1e-4, atol=1e-7)


def test_the_critic_regresses_on_hand_standardised_targets():
    model = _model()
    model.learn(N_STEPS)
    model.q_norm.running_mean.fill_(3.0)
    model.q_norm.running_var.fill_(9.0)
    data = next(model.rollout_buffer.get(8))
    with th.no_grad():
        q_taken = model.critic.taken(data.states, model.policy.actions_to_tokens(data.actions)).numpy()
    targets = (data.critic_targets.numpy()[:, None] - 3.0) / 3.0
    expected = float(np.mean((q_taken - targets) ** 2))
    assert model._critic_step(data) == pytest.approx(expected, rel=1e-5)


def test_the_statistics_survive_save_and_load(tmp_path):
    model = _model()
    model.learn(2 * N_STEPS)
    model.save(tmp_path / "m.zip")
    loaded = MA2DBT.load(tmp_path / "m.zip", device="cpu")
    assert loaded.critic_value_norm
    for key in ("running_mean", "running_var", "count"):
        assert th.equal(getattr(loaded.q_norm, key), getattr(model.q_norm, key))
    assert float(model.q_norm.count) > 2 * N_STEPS - 1


def test_without_a_q_baseline_it_is_refused_by_name():
    with pytest.raises(ValueError, match="critic_value_norm"):
        _model(baseline="gae")
