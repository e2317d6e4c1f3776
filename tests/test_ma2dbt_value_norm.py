"""MA2DBT's value normalisation (``policy_kwargs={"value_norm": True}``), checked against hand computations.

The running moments against numpy over every rollout's returns, the values the policy hands out against the
value head's raw output mapped by hand, the value loss against an explicit Huber of hand-standardised
targets, and the statistics through save/load.
"""

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env

from sb3_ma2dbt import MA2DBT, TeamEnv
from tests.dummy_envs import DyingEnv


def _env(n_envs: int = 2):
    return make_vec_env(lambda: TeamEnv(DyingEnv(n_agents=3, horizon=4)), n_envs=n_envs, seed=0)


def _model(value_norm: bool = True, **kwargs) -> MA2DBT:
    settings = {"n_steps": 8, "batch_size": 16, "n_epochs": 1, "seed": 0, "device": "cpu"}
    settings.update(kwargs)
    return MA2DBT("MlpPolicy", _env(), policy_kwargs={"value_norm": value_norm, "d_model": 16}, **settings)


class _Returns(BaseCallback):
    """Copies every rollout's value targets (computed before the update that folds them in)."""

    def __init__(self) -> None:
        super().__init__()
        self.returns: list[np.ndarray] = []

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        self.returns.append(self.model.rollout_buffer.returns.copy())


def test_running_moments_are_those_of_every_rollout_return():
    model, record = _model(), _Returns()
    model.learn(48, callback=record)
    assert len(record.returns) == 3
    data = np.concatenate([r.reshape(-1) for r in record.returns]).astype(np.float64)
    norm = model.policy.value_norm
    assert float(norm.running_mean) == pytest.approx(data.mean(), rel=1e-6)
    assert float(norm.running_var) == pytest.approx(data.var(), rel=1e-5)
    assert data.std() > 0.5  # the rewards 1, 2, 3 make the check meaningful


def test_every_value_handed_out_is_in_return_units():
    model = _model()
    policy = model.policy
    policy.value_norm.running_mean.fill_(5.0)
    policy.value_norm.running_var.fill_(4.0)
    obs = th.as_tensor(_env(1).reset())  # (1, n, obs_dim)
    with th.no_grad():
        raw = policy.value_head(policy.encoder(policy.obs_embed(obs.float()) + policy.agent_embed)).squeeze(-1)
        expected = raw * 2.0 + 5.0
        th.testing.assert_close(policy.predict_values(obs), expected)
        for fast in (False, True):
            th.testing.assert_close(policy.sample(obs, fast=fast)[1], expected, rtol=1e-5, atol=1e-5)
        actions = policy.sample(obs)[0]
        th.testing.assert_close(policy.token_probs(obs, actions)[0], expected)
        th.testing.assert_close(policy.evaluate_actions(obs, actions)[0], raw)  # standardised, for the loss


@pytest.mark.parametrize("value_norm", [True, False])
def test_value_loss_compares_the_head_with_standardised_targets(value_norm):
    # lr 0 and one minibatch: the logged value loss is the loss of the rollout's own parameters.
    model = _model(value_norm=value_norm, learning_rate=0.0, n_steps=8, batch_size=16, vf_coef=1.0, huber_delta=0.5)
    model.learn(16)
    buffer = model.rollout_buffer
    obs = th.as_tensor(buffer.observations)
    returns = buffer.returns.astype(np.float64)
    with th.no_grad():
        raw = model.policy.encode(obs)[1].double().numpy()
    target = (returns - returns.mean()) / returns.std() if value_norm else returns
    error = np.abs(raw - target)
    huber = np.where(error <= 0.5, 0.5 * error**2, 0.5 * (error - 0.25))  # δ = 0.5
    assert model.logger.name_to_value["train/value_loss"] == pytest.approx(huber.mean(), rel=1e-4)


def test_statistics_survive_save_and_load(tmp_path):
    model = _model()
    model.learn(32)
    model.save(tmp_path / "m.zip")
    loaded = MA2DBT.load(tmp_path / "m.zip", device="cpu")
    assert loaded.policy.use_value_norm
    for name in ("running_mean", "running_var", "count"):
        th.testing.assert_close(getattr(loaded.policy.value_norm, name), getattr(model.policy.value_norm, name))
    obs = np.asarray(_env(1).reset())  # (1, n, obs_dim)
    np.testing.assert_array_equal(loaded.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0])
    obs_t = th.as_tensor(obs)
    th.testing.assert_close(loaded.policy.predict_values(obs_t), model.policy.predict_values(obs_t))


def test_without_value_norm_the_policy_has_no_statistics():
    policy = _model(value_norm=False).policy
    assert not policy.use_value_norm and not hasattr(policy, "value_norm")
    assert not any("value_norm" in key for key in policy.state_dict())
