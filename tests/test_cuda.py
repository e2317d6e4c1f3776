"""Training on a GPU end to end (issue 13 item 4). Skipped without CUDA: CI and the 2-core machine have none; the
prepared device script ``benchmarks/device/gpu_check.sh`` runs this file on a GPU machine."""

import numpy as np
import pytest
import torch as th

from sb3_ma2dbt import MA2DBT
from sb3_ma2dbt.ma2dbt import MAT
from sb3_ma2dbt.mappo import MAPPO

pytestmark = pytest.mark.skipif(not th.cuda.is_available(), reason="needs CUDA (run by benchmarks/device/gpu_check.sh)")

SMALL = {"n_steps": 32, "batch_size": 64, "n_epochs": 2, "seed": 0}


def _escort():
    from stable_baselines3.common.vec_env import VecMonitor

    from envs.escort import EscortVecEnv

    return VecMonitor(EscortVecEnv(4, seed=0, max_cycles=64))


@pytest.mark.parametrize("rollout_device", [None, "cpu"])
def test_ma2dbt_trains_on_the_gpu(rollout_device):
    model = MA2DBT("MlpPolicy", _escort(), device="cuda", rollout_device=rollout_device, **SMALL)
    before = {k: v.clone() for k, v in model.policy.state_dict().items()}
    model.learn(256)
    assert all(p.device.type == "cuda" for p in model.policy.parameters())
    assert any(not th.equal(before[k], v) for k, v in model.policy.state_dict().items())
    if rollout_device == "cpu":
        assert all(p.device.type == "cpu" for p in model._rollout_policy.parameters())


@pytest.mark.parametrize("rollout_device", [None, "cpu"])
def test_the_rollout_stores_the_gpu_policys_own_log_probs(rollout_device):
    """PPO's ratio needs the rollout's log π to be the trained policy's: decided on the GPU, or by the refreshed CPU
    copy (whose float32 arithmetic differs from the GPU's only by rounding)."""
    model = MA2DBT("MlpPolicy", _escort(), device="cuda", rollout_device=rollout_device, **SMALL)
    model.learn(128)  # one rollout and an update
    model.train = lambda: None  # the next rollout, kept as it was stored
    model.learn(128, reset_num_timesteps=False)
    buffer = model.rollout_buffer
    steps = buffer.observations.shape[0] * buffer.observations.shape[1]
    obs = th.as_tensor(buffer.observations.reshape(steps, *buffer.observations.shape[2:]), device="cuda")
    actions = th.as_tensor(buffer.actions.reshape(steps, -1), device="cuda")
    masks = th.as_tensor(buffer.action_masks.reshape(steps, -1), device="cuda")
    with th.no_grad():
        values, log_prob, _ = model.policy.evaluate_actions(obs, actions, masks)
    assert np.allclose(log_prob.cpu().numpy(), buffer.log_probs.reshape(steps, -1), atol=1e-4)
    assert np.allclose(values.cpu().numpy(), buffer.values.reshape(steps, -1), atol=1e-4)


def test_a_gpu_model_saves_and_loads_on_the_cpu(tmp_path):
    env = _escort()
    model = MA2DBT("MlpPolicy", env, device="cuda", **SMALL)
    model.learn(128)
    model.save(tmp_path / "m.zip")
    loaded = MA2DBT.load(tmp_path / "m.zip", device="cpu")
    obs = env.reset()
    masks = env.venv.action_masks()
    gpu_actions, _ = model.predict(obs, deterministic=True, action_masks=masks)
    cpu_actions, _ = loaded.predict(obs, deterministic=True, action_masks=masks)
    assert np.array_equal(gpu_actions, cpu_actions)


@pytest.mark.parametrize("cls", [MAT, MAPPO])
def test_the_other_learners_train_on_the_gpu(cls):
    model = cls("MlpPolicy", _escort(), device="cuda", **SMALL)
    model.learn(128)
    assert all(p.device.type == "cuda" for p in model.policy.parameters())
