"""``MA2DBT(rollout_device=...)``: the rollout decides with a copy of the policy there, refreshed every rollout.

On this CPU-only machine the copy lives on the training device itself, where it must change nothing at all (the same
weights decide, the seeded random stream is left as it was); ``tests/test_cuda.py`` trains with ``device="cuda"``
and ``rollout_device="cpu"`` where a GPU is present.
"""

import numpy as np
import pytest
import torch as th

from sb3_ma2dbt import MA2DBT
from sb3_ma2dbt.ma2dbt import MAT


def _train(**kwargs):
    model = MA2DBT("CoordinationGame-v0", n_steps=32, batch_size=32, n_epochs=2, seed=3, device="cpu", **kwargs)
    model.learn(96)
    return model


def test_a_rollout_copy_on_the_training_device_changes_nothing(tmp_path):
    plain, copied = _train(), _train(rollout_device="cpu")
    assert copied._rollout_policy is not None and copied._rollout_policy is not copied.policy
    for (name, a), (_, b) in zip(plain.policy.state_dict().items(), copied.policy.state_dict().items(), strict=True):
        assert th.equal(a, b), name
    assert np.array_equal(plain.rollout_buffer.actions, copied.rollout_buffer.actions)
    assert np.array_equal(plain.rollout_buffer.log_probs, copied.rollout_buffer.log_probs)


def test_with_a_critic_baseline_too():
    plain, copied = _train(baseline="counterfactual"), _train(baseline="counterfactual", rollout_device="cpu")
    for module in ("policy", "critic"):
        pairs = zip(getattr(plain, module).state_dict().items(), getattr(copied, module).state_dict().items(), strict=True)
        for (name, a), (_, b) in pairs:
            assert th.equal(a, b), (module, name)


def test_the_copy_decides_with_the_weights_of_the_rollout_start():
    model = MA2DBT("CoordinationGame-v0", n_steps=16, batch_size=16, n_epochs=1, seed=0, device="cpu", rollout_device="cpu")
    model.learn(16)  # one rollout, one update: the copy still holds the weights the rollout decided with
    copy = model._rollout_policy
    assert copy is not None and not copy.training
    changed = [k for k, v in model.policy.state_dict().items() if not th.equal(v, copy.state_dict()[k])]
    assert changed, "the update changed no weight"
    assert model._acting_policy() is copy  # the next rollout's start: refreshed in place
    for key, value in model.policy.state_dict().items():
        assert th.equal(value, copy.state_dict()[key]), key
    # the next rollout, without an update after it: what it stored is the trained policy's own distribution
    model.train = lambda: None
    model.learn(16, reset_num_timesteps=False)
    buffer = model.rollout_buffer
    obs = th.as_tensor(buffer.observations.reshape(16, *buffer.observations.shape[2:]))
    actions = th.as_tensor(buffer.actions.reshape(16, -1))
    masks = th.as_tensor(buffer.action_masks.reshape(16, -1))
    with th.no_grad():
        values, log_prob, _ = model.policy.evaluate_actions(obs, actions, masks)
    assert np.allclose(log_prob.numpy(), buffer.log_probs.reshape(16, -1), atol=1e-5)
    assert np.allclose(values.numpy(), buffer.values.reshape(16, -1), atol=1e-5)


def test_save_load_keeps_the_option_but_not_the_copy(tmp_path):
    model = _train(rollout_device="cpu")
    model.save(tmp_path / "m.zip")
    loaded = MA2DBT.load(tmp_path / "m.zip", device="cpu")
    assert loaded.rollout_device == "cpu" and loaded._rollout_policy is None
    loaded.set_env(model.get_env())
    loaded.learn(32, reset_num_timesteps=False)
    assert loaded._rollout_policy is not None


@pytest.mark.skipif(th.cuda.is_available(), reason="CUDA is present here: the zip's GPU is not absent")
def test_a_zip_naming_an_absent_gpu_is_a_clear_error_when_it_trains(tmp_path):
    model = _train(rollout_device="cpu")
    model.rollout_device = "cuda"  # as if saved on a GPU machine
    model.save(tmp_path / "gpu.zip")
    loaded = MA2DBT.load(tmp_path / "gpu.zip", env=model.get_env(), device="cpu")
    with pytest.raises(ValueError, match="CUDA is not available"):
        loaded.learn(32, reset_num_timesteps=False)


def test_presets_take_it_and_bad_devices_are_refused():
    assert MAT("CoordinationGame-v0", n_steps=8, device="cpu", rollout_device="cpu").rollout_device == "cpu"
    with pytest.raises(ValueError, match="ambiguous"):
        MA2DBT("CoordinationGame-v0", rollout_device="auto")
    if not th.cuda.is_available():
        with pytest.raises(ValueError, match="CUDA is not available"):
            MA2DBT("CoordinationGame-v0", rollout_device="cuda")
