"""Batched held-out evaluation (``sb3_ma2dbt.common.evaluation.evaluate_batch``) against hand counts and single-env loops."""

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecEnv

import envs  # noqa: F401
from sb3_ma2dbt.common.evaluation import evaluate_batch, model_batch_act, random_batch_act


class _Counting(VecEnv):
    """Copy i's episodes last ``lengths[i]`` steps, reward 1 per step; the last info names the copy."""

    def __init__(self, lengths):
        self.lengths = list(lengths)
        self.t = np.zeros(len(lengths), dtype=int)
        self.render_mode = None
        super().__init__(len(lengths), gym.spaces.Box(0, 1, (1, 1)), gym.spaces.MultiDiscrete([2]))
        self.masks_seen = []

    def reset(self):
        self.t[:] = 0
        return np.zeros((self.num_envs, 1, 1), dtype=np.float32)

    def step_async(self, actions):
        self.actions = actions

    def step_wait(self):
        self.t += 1
        dones = self.t >= np.array(self.lengths)
        infos = [{"episode_metrics": {"copy": float(i)}} if d else {} for i, d in enumerate(dones)]
        self.t[dones] = 0  # auto-reset: the next episode of a finished copy must not count
        return np.zeros((self.num_envs, 1, 1), dtype=np.float32), np.ones(self.num_envs), dones, infos

    def action_masks(self):
        mask = np.ones((self.num_envs, 2), dtype=bool)
        self.masks_seen.append(mask)
        return mask

    def close(self):
        pass

    def get_attr(self, name, indices=None):
        raise AttributeError(name)

    def set_attr(self, name, value, indices=None):
        raise AttributeError(name)

    def env_method(self, name, *args, indices=None, **kwargs):
        raise AttributeError(name)

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False] * self.num_envs


def test_only_each_copys_first_episode_counts():
    venv = _Counting([2, 5, 3])
    results = evaluate_batch(lambda obs, masks: np.zeros((3, 1), dtype=np.int64), venv)
    assert [r["return"] for r in results] == [2.0, 5.0, 3.0]
    assert [r["length"] for r in results] == [2.0, 5.0, 3.0]
    assert [r["copy"] for r in results] == [0.0, 1.0, 2.0]
    assert len(venv.masks_seen) == 5  # one mask query per step, until the longest episode ends


def test_returns_match_one_env_per_seed():
    seed, copies = 1_000, 3
    action = np.zeros(4, dtype=np.int64)  # CoordinationGame-v0: 2 agents x 2 sub-actions, always option 0
    results = evaluate_batch(
        lambda obs, masks: np.tile(action, (obs.shape[0], 1)), make_vec_env("CoordinationGame-v0", copies, seed=seed)
    )
    for i, result in enumerate(results):
        env = gym.make("CoordinationGame-v0")
        env.reset(seed=seed + i)
        total, done, steps = 0.0, False, 0
        while not done:
            _, reward, terminated, truncated, _ = env.step(action)
            total, steps, done = total + float(reward), steps + 1, terminated or truncated
        assert result["return"] == pytest.approx(total) and result["length"] == steps


def test_random_batch_act_is_uniform_over_the_allowed_options():
    nvec = np.array([4, 3])
    act = random_batch_act(nvec, n_agents=2, seed=0)
    masks = np.zeros((1, 2 * 7), dtype=bool)
    masks[0, [1, 3]] = True  # agent 0, sub-action 0: options 1 and 3
    masks[0, [4, 5, 6]] = True  # agent 0, sub-action 1: all three
    masks[0, 7 + 2] = True  # agent 1, sub-action 0: only option 2
    masks[0, 7 + 4 + 0] = masks[0, 7 + 4 + 2] = True  # agent 1, sub-action 1: options 0 and 2
    draws = np.stack([act(np.zeros((1, 2, 1)), masks)[0] for _ in range(4000)])  # (4000, 4)
    expected = [({1: 0.5, 3: 0.5}), ({0: 1 / 3, 1: 1 / 3, 2: 1 / 3}), ({2: 1.0}), ({0: 0.5, 2: 0.5})]
    for column, probabilities in enumerate(expected):
        values, counts = np.unique(draws[:, column], return_counts=True)
        assert set(values) == set(probabilities)  # never a masked option
        for value, count in zip(values, counts):
            p = probabilities[int(value)]
            assert abs(count / 4000 - p) < 4 * np.sqrt(p * (1 - p) / 4000) + 1e-9  # within 4 standard errors


def test_model_batch_act_passes_masks_to_a_maskable_predict():
    seen = {}

    class Model:
        def predict(self, obs, deterministic=False, action_masks=None):
            seen["masks"], seen["deterministic"] = action_masks, deterministic
            return np.zeros((obs.shape[0], 1), dtype=np.int64), None

    masks = np.ones((2, 2), dtype=bool)
    model_batch_act(Model(), deterministic=True)(np.zeros((2, 1, 1)), masks)
    assert seen["masks"] is masks and seen["deterministic"] is True
