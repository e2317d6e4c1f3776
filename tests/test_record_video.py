"""``sb3_ma2dbt.record_video.record_episode`` plays its episode through the evaluation module's loop
(``common.evaluation.evaluate_actor``) and its videos hold the same frames as the loop it had before (written out
here): the reset's frame, then one per decision, up to ``max_steps``, with the same actions (the env and torch's and
numpy's generators seeded with the episode's seed). ffmpeg is replaced by a writer that keeps the frames."""

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch as th

import envs  # noqa: F401 - registers the ids
from sb3_ma2dbt import MA2DBT
from sb3_ma2dbt.common.evaluation import ModelActor, RandomActor, ScriptedActor
from sb3_ma2dbt.record_video import _even, record_episode
from sb3_ma2dbt.zoo import ZooInputError


def old_record_episode(actor, env, seed: int, max_steps: int) -> list[np.ndarray]:
    """The episode loop record_video had before it used the evaluation module (frames kept, not encoded)."""
    th.manual_seed(seed)
    np.random.seed(seed)
    obs, _ = env.reset(seed=seed)
    actor.reset(env)
    frames = [_even(env.render()).copy()]
    for _ in range(max_steps):
        obs, _, terminated, truncated, _ = env.step(actor(obs, env))
        frames.append(_even(env.render()).copy())
        if terminated or truncated:
            break
    return frames


@pytest.fixture
def kept_frames(monkeypatch):
    """Replace ffmpeg by a writer that keeps the frames (and the size it was opened with)."""
    import imageio_ffmpeg

    kept: dict = {"frames": [], "opened": []}

    def write_frames(path, size, fps, macro_block_size):
        kept["opened"].append((Path(path), size, fps))
        while True:
            frame = yield
            if frame is not None:
                kept["frames"].append(np.array(frame))

    monkeypatch.setattr(imageio_ffmpeg, "write_frames", write_frames)
    return kept


def _model(env_id: str, env_kwargs: dict | None = None) -> MA2DBT:
    th.set_num_threads(1)
    policy_kwargs = {"d_model": 16, "transformer_kwargs": {"delight_n_min": 2, "delight_n_max": 4}}
    env = gym.make(env_id, **(env_kwargs or {}))
    return MA2DBT("MlpPolicy", env, n_steps=8, batch_size=8, policy_kwargs=policy_kwargs, seed=0, device="cpu")


@pytest.mark.parametrize(
    ("env_id", "env_kwargs", "make_actor", "max_steps", "frames"),
    [
        ("GoTogether-v0", {}, lambda: ModelActor(_model("GoTogether-v0"), deterministic=False), 12, 13),  # -n stops it
        ("Cleaner-v0", {}, lambda: RandomActor(5), 7, 8),
        ("EscortEnv-v0", {"max_cycles": 5}, ScriptedActor, 1000, 6),  # the episode ends first
        ("EscortEnv-v0", {"max_cycles": 4}, lambda: ModelActor(_model("EscortEnv-v0", {"max_cycles": 4}), False), 9, 5),
    ],
)
def test_the_video_holds_the_frames_of_the_old_loop(tmp_path, kept_frames, env_id, env_kwargs, make_actor, max_steps, frames):
    # a fresh env each, so neither loop sees the other's env state
    old_env, env = (gym.make(env_id, render_mode="rgb_array", **env_kwargs) for _ in range(2))
    try:
        expected = old_record_episode(make_actor(), old_env, seed=3, max_steps=max_steps)
        n = record_episode(make_actor(), env, tmp_path / "sub" / "v.mp4", seed=3, max_steps=max_steps, fps=7)
    finally:
        old_env.close()
        env.close()
    assert n == len(expected) == len(kept_frames["frames"]) == frames
    height, width = expected[0].shape[:2]
    assert kept_frames["opened"] == [(tmp_path / "sub" / "v.mp4", (width, height), 7)]
    assert height % 2 == 0 and width % 2 == 0
    for got, want in zip(kept_frames["frames"], expected):
        np.testing.assert_array_equal(got, want)
    assert any(not np.array_equal(expected[0], f) for f in expected[1:])  # the frames show the episode moving


def test_no_frame_is_written_when_the_env_renders_no_rgb_array(tmp_path, kept_frames):
    env = gym.make("GoTogether-v0", render_mode="ansi")
    try:
        with pytest.raises(ZooInputError, match="not an \\(H, W, 3\\) rgb array"):
            record_episode(RandomActor(0), env, tmp_path / "v.mp4", seed=0, max_steps=3, fps=10)
    finally:
        env.close()
    assert kept_frames["opened"] == [] and not (tmp_path / "v.mp4").exists()


def test_zero_decisions_is_the_reset_frame(tmp_path, kept_frames):
    env = gym.make("GoTogether-v0", render_mode="rgb_array")
    try:
        assert record_episode(RandomActor(0), env, tmp_path / "v.mp4", seed=1, max_steps=0, fps=10) == 1
        env.reset(seed=1)
        np.testing.assert_array_equal(kept_frames["frames"][0], _even(env.render()))
    finally:
        env.close()
