"""The escort levels in the full action space, and the curriculum callback that moves one model through them."""

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor

import envs  # noqa: F401
from envs.escort import EscortVecEnv
from sb3_ma2dbt import MA2DBT
from sb3_ma2dbt.common.curriculum import CurriculumCallback, FullActionSpace, Stage

FULL_PAPER = [5, 3, 3, 7, 4, 3]


def _venv(level, copies=2, variant="paper", seed=3, max_cycles=25):
    return EscortVecEnv(copies, seed=seed, level=level, variant=variant, max_cycles=max_cycles)


@pytest.mark.parametrize("level", ["recon", "jam3", "jam6", "full"])
def test_a_level_through_the_full_space_plays_the_levels_own_actions(level):
    wrapped, plain = FullActionSpace(_venv(level)), _venv(level)
    assert wrapped.action_space.nvec.tolist() == FULL_PAPER * 6
    columns = {"recon": [0, 1, 2], "jam3": [0, 1, 3, 4, 5], "jam6": [0, 1, 3, 4, 5], "full": [0, 1, 2, 3, 4, 5]}[level]
    rng = np.random.default_rng(0)
    np.testing.assert_array_equal(wrapped.reset(), plain.reset())
    for _ in range(30):
        full = np.stack([wrapped.action_space.sample() for _ in range(2)]).reshape(2, 6, 6)
        masks = plain.action_masks().reshape(2, 6, -1)
        level_actions = full[:, :, columns]
        # keep the level's choices valid: the masked options of the level are replaced by its first valid one
        nvec = plain.nvec_agent
        offsets = np.concatenate([[0], np.cumsum(nvec)])
        for j in range(len(nvec)):
            allowed = masks[:, :, offsets[j] : offsets[j + 1]]
            bad = ~np.take_along_axis(allowed, np.minimum(level_actions[:, :, j : j + 1], nvec[j] - 1), -1)[..., 0]
            bad |= level_actions[:, :, j] >= nvec[j]
            level_actions[:, :, j] = np.where(bad, allowed.argmax(-1), level_actions[:, :, j])
        full[:, :, columns] = level_actions
        full[:, :, [c for c in range(6) if c not in columns]] = rng.integers(0, 3, (2, 6, 6 - len(columns)))  # ignored
        a = wrapped.step(full.reshape(2, -1))
        b = plain.step(level_actions.reshape(2, -1))
        for x, y in zip(a[:3], b[:3]):
            np.testing.assert_array_equal(x, y)


def test_masks_in_the_full_space_by_hand():
    wrapped, plain = FullActionSpace(_venv("jam3")), _venv("jam3")
    wrapped.reset(), plain.reset()
    level = plain.action_masks().reshape(2, 6, -1).astype(bool)  # per agent: flight 5, speed 3, slot 3, power 4, band 3
    expected = np.concatenate(
        [
            level[:, :, 0:8],  # flight and speed
            np.broadcast_to([True, False, False], (2, 6, 3)),  # scan: unused, only option 0
            level[:, :, 8:11],
            np.zeros((2, 6, 4), dtype=bool),  # jam-target slots 4-7: jam3 knows three radars
            level[:, :, 11:18],  # power and band
        ],
        axis=-1,
    )
    np.testing.assert_array_equal(wrapped.action_masks(), expected.reshape(2, -1))
    np.testing.assert_array_equal(np.stack(wrapped.env_method("action_masks")), expected.reshape(2, -1))

    recon = FullActionSpace(_venv("recon", variant="reduced"))
    recon.reset()
    per_agent = recon.action_masks().reshape(2, 6, -1)
    assert per_agent.shape[-1] == 5 + 3 + 3 + 22
    np.testing.assert_array_equal(per_agent[:, :, 11:], np.broadcast_to([True] + [False] * 21, (2, 6, 22)))


def test_the_gym_make_team_view_works_too():
    wrapped = FullActionSpace(DummyVecEnv([lambda: gym.make("EscortEnv-v0", level="recon", max_cycles=10)]))
    assert wrapped.get_attr("nvec_agent")[0].tolist() == FULL_PAPER and wrapped.action_masks().shape == (1, 6 * 25)
    wrapped.reset()
    wrapped.step(np.zeros((1, 36), dtype=np.int64))


def _make(copies=2):
    return lambda level: VecMonitor(FullActionSpace(_venv(level, copies=copies, max_cycles=20)))


def test_a_schedule_moves_one_model_through_the_levels():
    make = _make()
    callback = CurriculumCallback([Stage("recon", max_steps=64), Stage("jam3", max_steps=96), Stage("full")], make)
    model = MA2DBT("MlpPolicy", make("recon"), n_steps=16, batch_size=32, n_epochs=1, seed=0, device="cpu")
    policy, before = model.policy, [p.detach().clone() for p in model.policy.parameters()]
    model.learn(256, callback=callback)
    assert callback.history == [(0, "recon"), (64, "jam3"), (160, "full")]
    assert model.policy is policy and model.num_timesteps == 256  # the same model, carried on
    assert any(not np.allclose(a.numpy(), b.detach().numpy()) for a, b in zip(before, model.policy.parameters()))
    assert model.get_env().get_attr("par_env")[0].level == "full"


def test_a_threshold_moves_on_only_once_reached():
    make = _make()
    # episodes of 20 steps: after 32 team-steps two episodes ended; recon success ≥ 0 always holds
    reached = CurriculumCallback([Stage("recon", threshold=0.0, window=2, min_steps=32), Stage("full")], make)
    model = MA2DBT("MlpPolicy", make("recon"), n_steps=16, batch_size=32, n_epochs=1, seed=0, device="cpu")
    model.learn(128, callback=reached)
    assert reached.history == [(0, "recon"), (64, "full")]  # the first rollout end with two finished episodes
    never = CurriculumCallback([Stage("recon", threshold=1.5), Stage("full")], make)
    model = MA2DBT("MlpPolicy", make("recon"), n_steps=16, batch_size=32, n_epochs=1, seed=0, device="cpu")
    model.learn(128, callback=never)
    assert never.history == [(0, "recon")]


def test_bad_curricula_are_refused():
    with pytest.raises(ValueError, match="unknown level"):
        Stage("jam4")
    with pytest.raises(ValueError, match="at least one stage"):
        CurriculumCallback([], _make())
    callback = CurriculumCallback([Stage("recon", max_steps=16), Stage("full")], _make(copies=3))
    model = MA2DBT("MlpPolicy", _make(2)("recon"), n_steps=16, batch_size=32, n_epochs=1, seed=0, device="cpu")
    with pytest.raises(ValueError, match="3 envs, the model 2"):
        model.learn(64, callback=callback)


def test_a_stage_that_ran_out_between_learn_calls_ends_when_training_starts_again():
    """A run resumed from a checkpoint taken inside a stage whose team-steps were used up by then (the escort
    benchmark saves at evaluation points, before the rollout's end switches): the next ``learn`` switches first."""
    make = _make()
    model = MA2DBT("MlpPolicy", make("recon"), n_steps=16, batch_size=32, n_epochs=1, seed=0, device="cpu")
    model.learn(64)
    resumed = CurriculumCallback([Stage("recon", max_steps=64), Stage("full")], make)
    resumed.history = [(0, "recon")]  # as benchmarks.escort_learning restores a stopped run's stage
    model.learn(32, callback=resumed, reset_num_timesteps=False)
    assert resumed.history == [(0, "recon"), (64, "full")]
    assert model.get_env().get_attr("par_env")[0].level == "full"
    running = CurriculumCallback([Stage("recon", max_steps=640), Stage("full")], make)
    running.history = [(0, "recon")]
    model = MA2DBT("MlpPolicy", make("recon"), n_steps=16, batch_size=32, n_epochs=1, seed=0, device="cpu")
    model.learn(64, callback=running)
    assert running.history == [(0, "recon")]  # not over: nothing switches at the start
