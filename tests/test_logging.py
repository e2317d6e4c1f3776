"""Logging, for every registered algorithm: SB3's keys (PPO's for the on-policy algorithms), with a progress bar."""

from __future__ import annotations

import csv

from stable_baselines3.common.logger import configure
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm

#: What every algorithm logs (SB3's rollout and time keys).
COMMON_KEYS = {"rollout/ep_rew_mean", "time/fps"}
#: SB3's PPO keys, logged by every on-policy algorithm.
PPO_KEYS = {
    "train/policy_gradient_loss",
    "train/value_loss",
    "train/entropy_loss",
    "train/approx_kl",
    "train/clip_fraction",
    "train/explained_variance",
}
#: The off-policy algorithms' keys (MADDPG: SB3's TD3/DDPG names); a new off-policy algorithm gets its row here.
OFF_POLICY_KEYS = {"maddpg": {"train/actor_loss", "train/critic_loss", "train/n_updates"}}
#: New quantities, under new keys.
EXTRA_KEYS = {"mappo": {"train/value_norm_mean"}}


def test_logging_keys_and_progress_bar(algorithm, make_model, rollout_steps, tmp_path):
    model = make_model(algorithm.name)
    model.set_logger(configure(str(tmp_path), ["csv"]))
    # log_interval=1: every rollout on-policy, every episode off-policy (CoordinationGame's episodes: 8 steps)
    model.learn(3 * rollout_steps(model), log_interval=1, progress_bar=True)
    with open(tmp_path / "progress.csv") as f:
        header = set(next(csv.reader(f)))
    own = PPO_KEYS if isinstance(model, OnPolicyAlgorithm) else OFF_POLICY_KEYS[algorithm.name]
    missing = (COMMON_KEYS | own | EXTRA_KEYS.get(algorithm.name, set())) - header
    assert not missing, f"not logged: {sorted(missing)}"
