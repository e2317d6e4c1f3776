"""MA2DBT's KL estimates and ``target_kl`` over tokens or over the joint action (``kl_over``).

The estimator is checked by Monte Carlo against the closed-form KL of two factorised categorical policies;
the early stop by the epochs an update actually ran, read from SB3's CSV log.
"""

import csv

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.logger import configure

from sb3_ma2dbt import MA2DBT, TeamEnv
from sb3_ma2dbt.ma2dbt.ma2dbt import approx_kl
from tests.dummy_envs import DyingEnv


def test_estimates_match_the_closed_form_kl_of_factorised_policies():
    rng = np.random.default_rng(0)
    n_tokens, n_options, n_samples = 3, 4, 400_000
    old = rng.dirichlet(np.ones(n_options) * 3, size=n_tokens)  # (L, K) π_old per token
    new = 0.7 * old + 0.3 * rng.dirichlet(np.ones(n_options) * 3, size=n_tokens)  # a nearby π
    kl_per_token = np.sum(old * np.log(old / new), axis=1)  # KL(π_old ‖ π) per token, exact
    # Actions drawn from π_old, as a rollout's are.
    actions = np.stack([rng.choice(n_options, size=n_samples, p=old[t]) for t in range(n_tokens)], axis=1)
    log_ratio = np.log(new[np.arange(n_tokens), actions]) - np.log(old[np.arange(n_tokens), actions])  # (B, L)
    per_token, joint = approx_kl(th.as_tensor(log_ratio))

    # Standard errors of the two Monte Carlo means, from the samples themselves.
    k3_token = np.expm1(log_ratio) - log_ratio
    summed = log_ratio.sum(axis=1)
    k3_joint = np.expm1(summed) - summed
    assert abs(per_token - kl_per_token.mean()) < 5 * k3_token.mean(axis=1).std() / np.sqrt(n_samples)
    # The joint action's KL is the sum over its tokens (independent tokens here), not their mean.
    assert abs(joint - kl_per_token.sum()) < 5 * k3_joint.std() / np.sqrt(n_samples)
    assert joint > 2 * per_token


def test_no_change_has_zero_kl():
    assert approx_kl(th.zeros(5, 7)) == (0.0, 0.0)


def _progress(folder) -> list[dict[str, str]]:
    with open(folder / "progress.csv") as handle:
        return list(csv.DictReader(handle))


@pytest.mark.parametrize("kl_over", ["token", "joint"])
def test_target_kl_stops_the_update(tmp_path, kl_over):
    env = make_vec_env(lambda: TeamEnv(DyingEnv(n_agents=3, horizon=4)), n_envs=2, seed=0)
    model = MA2DBT(
        "MlpPolicy", env, n_steps=16, batch_size=8, n_epochs=4, learning_rate=1e-2, target_kl=1e-9, kl_over=kl_over, seed=0
    )
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn(64)
    rows = [row for row in _progress(tmp_path) if row.get("train/n_epochs_done")]
    assert rows, "no update was logged"
    # The first minibatch has ratio 1 (KL 0) and steps; the second sees KL > 1.5e-9 and ends the update in epoch 0.
    assert all(int(float(row["train/n_epochs_done"])) == 0 for row in rows)
    assert all(float(row["train/approx_kl_joint"]) >= float(row["train/approx_kl"]) for row in rows)


def test_without_target_kl_every_epoch_runs(tmp_path):
    env = make_vec_env(lambda: TeamEnv(DyingEnv(n_agents=3, horizon=4)), n_envs=2, seed=0)
    model = MA2DBT("MlpPolicy", env, n_steps=16, batch_size=8, n_epochs=3, kl_over="joint", seed=0)
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn(64)
    rows = [row for row in _progress(tmp_path) if row.get("train/n_epochs_done")]
    assert rows and all(int(float(row["train/n_epochs_done"])) == 3 for row in rows)


def test_unknown_kl_over_is_refused():
    env = make_vec_env(lambda: TeamEnv(DyingEnv(n_agents=3, horizon=4)), n_envs=1, seed=0)
    with pytest.raises(ValueError, match="kl_over"):
        MA2DBT("MlpPolicy", env, kl_over="tokens")


@pytest.mark.parametrize(("kl_over", "epochs_done"), [("token", 3), ("joint", 0)])
def test_kl_over_chooses_which_estimate_is_bounded(tmp_path, monkeypatch, kl_over, epochs_done):
    # Per-token KL 0, joint KL 1: only the joint bound can stop the update.
    monkeypatch.setattr("sb3_ma2dbt.ma2dbt.ma2dbt.approx_kl", lambda log_ratio: (0.0, 1.0))
    env = make_vec_env(lambda: TeamEnv(DyingEnv(n_agents=3, horizon=4)), n_envs=2, seed=0)
    model = MA2DBT("MlpPolicy", env, n_steps=16, batch_size=8, n_epochs=3, target_kl=0.1, kl_over=kl_over, seed=0)
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn(64)
    rows = [row for row in _progress(tmp_path) if row.get("train/n_epochs_done")]
    assert rows and all(int(float(row["train/n_epochs_done"])) == epochs_done for row in rows)
