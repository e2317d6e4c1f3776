"""``normalize_advantage``: the per-token advantages of eq. 14 standardised per minibatch, raw, or divided by the
running standard deviation of the returns (``"returns"``), checked against numpy on the rollouts' own arrays."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env

from sb3_ma2dbt import MA2DBT, TeamEnv
from tests.dummy_envs import DyingEnv

SMALL = {"d_model": 16, "transformer_kwargs": {"delight_n_min": 2, "delight_n_max": 4}}
N_STEPS, N_ENVS = 8, 2


def _model(normalize_advantage, env_id: str | None = None, **kwargs) -> MA2DBT:
    # One epoch of one minibatch: the first (and only) minibatch sees ratio 1, so its surrogate is −mean(X̂).
    env = env_id or make_vec_env(lambda: TeamEnv(DyingEnv(n_agents=3, horizon=4)), n_envs=N_ENVS, seed=0)
    settings = {"n_steps": N_STEPS, "batch_size": N_STEPS * N_ENVS, "n_epochs": 1, "seed": 0, "device": "cpu"}
    settings.update(kwargs)
    return MA2DBT("MlpPolicy", env, normalize_advantage=normalize_advantage, policy_kwargs=SMALL, **settings)


class _Rollouts(BaseCallback):
    """Copies every rollout's returns and per-token advantages before the update that reads them."""

    def __init__(self) -> None:
        super().__init__()
        self.returns: list[np.ndarray] = []
        self.advantages: list[np.ndarray] = []

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        self.returns.append(self.model.rollout_buffer.returns.copy())
        self.advantages.append(self.model.rollout_buffer.token_advantages.copy())


def _pg_loss(model: MA2DBT) -> float:
    return float(model.logger.name_to_value["train/policy_gradient_loss"])


@pytest.mark.parametrize(
    ("env_id", "baseline"), [(None, "gae"), ("CoordinationGame-v0", "counterfactual")], ids=["gae", "counterfactual"]
)
def test_returns_mode_divides_by_the_std_of_every_return_so_far(env_id, baseline):
    model, record = _model("returns", env_id, baseline=baseline), _Rollouts()
    model.learn(3 * N_STEPS * model.n_envs, callback=record)
    assert len(record.returns) == 3
    every_return = np.concatenate([r.reshape(-1) for r in record.returns]).astype(np.float64)
    sigma = every_return.std()  # population std over all three rollouts, as the running moments hold it
    assert sigma > 0.05  # a real division, not by ~1
    assert float(model.logger.name_to_value["train/advantage_scale"]) == pytest.approx(sigma, rel=1e-5)
    last = record.advantages[-1].astype(np.float64)
    assert np.abs(last).max() > 1e-4
    assert _pg_loss(model) == pytest.approx(-(last / sigma).mean(), rel=1e-3, abs=1e-6)


def test_minibatch_mode_standardises_and_none_leaves_raw():
    for mode, expect in (("minibatch", lambda a: (a - a.mean()) / (a.std(ddof=1) + 1e-8)), ("none", lambda a: a)):
        model, record = _model(mode), _Rollouts()
        model.learn(N_STEPS * model.n_envs, callback=record)
        advantages = record.advantages[-1].astype(np.float64)
        assert _pg_loss(model) == pytest.approx(-expect(advantages).mean(), abs=1e-5)
        if mode == "none":
            assert abs(advantages.mean()) > 1e-3  # otherwise the two modes could not be told apart


@pytest.mark.parametrize(("alias", "name"), [(True, "minibatch"), (False, "none")])
def test_the_boolean_forms_train_exactly_as_their_names(alias, name):
    trained = []
    for value in (alias, name):
        model = _model(value)
        model.learn(2 * N_STEPS * model.n_envs)
        trained.append(th.nn.utils.parameters_to_vector(model.policy.parameters()).detach())
    assert th.equal(trained[0], trained[1])


def test_the_return_statistics_survive_save_and_load(tmp_path):
    model = _model("returns")
    model.learn(2 * N_STEPS * model.n_envs)
    model.save(tmp_path / "m.zip")
    loaded = MA2DBT.load(tmp_path / "m.zip", env=model.get_env(), device="cpu")
    assert loaded.normalize_advantage == "returns"
    for key in ("running_mean", "running_var", "count"):
        assert th.equal(getattr(loaded.return_stats, key), getattr(model.return_stats, key))
    assert float(model.return_stats.count) > 2 * N_STEPS * N_ENVS  # two rollouts folded in
    loaded.learn(N_STEPS * N_ENVS, reset_num_timesteps=False)  # and training goes on from them


@pytest.mark.parametrize("bad", [2, "std", "Returns", None, [True]])
def test_an_unknown_advantage_scale_is_refused_by_name(bad):
    with pytest.raises(ValueError, match="normalize_advantage must be"):
        _model(bad)
