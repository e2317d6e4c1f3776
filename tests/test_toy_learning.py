"""Learning checks on the comparison envs (issue 5): MA2DBT beats a uniformly random policy clearly.

The slow checks (``python -m pytest -m slow tests/test_toy_learning.py``) train MA2DBT with the budgets and
hyperparameters of :mod:`sb3_ma2dbt.benchmarks.toy_learning` (one training seed) on each env at k = 1 and k = 3
(split view) and compare its stochastic return on the evaluation seeds with the random policy's return on the same
seeds: the trained policy must be better by the env's stated ``margin``. The football stand-in at k = 4
(19^4 = 130,321 options per decision) checks that MA2DBT's split view (4 tokens of 19) trains and predicts, and that
MAT's product view (one token over all 130,321) builds, decides and updates, with a head of 130,321 outputs.
The unmarked smoke test runs MA2DBT end to end on go together at k = 3 for a few thousand steps; the unmarked
settings tests pin what the benchmark builds from ``zoo_configs/toy_learning.yml`` against values written out by
hand (those of the benchmark's earlier Python dict), and that a bad key in that file is an error naming it.
"""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch as th
import yaml
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

from sb3_ma2dbt import MAT
from sb3_ma2dbt.benchmarks import toy_learning
from sb3_ma2dbt.benchmarks.toy_learning import CONFIGS, EVAL_SEEDS, evaluate, make_model, random_returns, train
from sb3_ma2dbt.zoo import CONFIG_DIR, ZooInputError

TRAIN_SEED = 0
FOOTBALL_OPTIONS_K4 = 19**4  # 130,321


@pytest.fixture(autouse=True)
def _one_thread():
    """One torch thread (the machines are shared); restore the previous count afterwards."""
    before = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(before)


def test_eval_seeds_are_separate_from_training_seeds() -> None:
    """The evaluation episodes never reuse a training seed (make_vec_env seeds copies seed, seed + 1, ...)."""
    n_envs = 8
    assert min(EVAL_SEEDS) > TRAIN_SEED + n_envs
    assert len(set(EVAL_SEEDS)) == len(EVAL_SEEDS) >= 20


def test_smoke_go_together_k3_end_to_end() -> None:
    """MA2DBT (default critic baseline) learns for a few rollouts at k = 3 and its policy decides valid chunks."""
    model = make_model("ma2dbt", "GoTogether-v0", 3, seed=TRAIN_SEED, n_envs=4, n_steps=32, n_epochs=2)
    model.learn(2 * 4 * 32)
    assert model.num_timesteps == 2 * 4 * 32
    assert model.policy.n_tokens == 2 * 3  # 2 agents x 3 sub-actions
    returns = evaluate(model, "GoTogether-v0", 3, seeds=EVAL_SEEDS[:2])
    assert returns.shape == (2,) and np.all(np.isfinite(returns))
    env = gym.make("GoTogether-v0", steps_per_decision=3)
    obs, _ = env.reset(seed=EVAL_SEEDS[0])
    action = model.predict(obs, deterministic=True)[0]
    assert action.shape == (6,) and env.action_space.contains(action)


# The settings the benchmark trained with before they moved to zoo_configs/toy_learning.yml, written out by hand:
# MA2DBT's shared settings, then per env what replaces them.
_MA2DBT = {"n_steps": 64, "batch_size": 128, "n_epochs": 10, "learning_rate": 2e-4, "baseline": "gae"}
_REWARD_SCALING = {"norm_obs": False, "norm_reward": True, "gamma": 0.99}
EXPECTED_SETTINGS = {
    ("ma2dbt", "GoTogether-v0", 1): {"n_envs": 8, "policy": "MlpPolicy", **_MA2DBT, "policy_kwargs": {"d_model": 32}},
    ("ma2dbt", "GoTogether-v0", 3): {
        "n_envs": 8,
        "policy": "MlpPolicy",
        **_MA2DBT,
        "learning_rate": 1e-3,
        "policy_kwargs": {"d_model": 32},
    },
    ("ma2dbt", "GoTogether-v0", 4): {"n_envs": 8, "policy": "MlpPolicy", **_MA2DBT, "policy_kwargs": {"d_model": 32}},
    ("ma2dbt", "Cleaner-v0", 1): {
        "n_envs": 8,
        "policy": "MlpPolicy",
        **_MA2DBT,
        "learning_rate": 3e-4,
        "policy_kwargs": {"d_model": 64},
    },
    ("ma2dbt", "EmptyGoal-v0", 4): {
        "n_envs": 8,
        "policy": "MlpPolicy",
        **_MA2DBT,
        "learning_rate": 3e-4,
        "policy_kwargs": {"d_model": 64},
    },
    ("ma2dbt", "FireFighter-v0", 3): {
        "n_envs": 8,
        "policy": "MlpPolicy",
        **_MA2DBT,
        "learning_rate": 3e-4,
        "policy_kwargs": {"d_model": 32},
        "normalize": _REWARD_SCALING,
    },
    ("mat", "GoTogether-v0", 3): {"n_envs": 8, "policy": "MlpPolicy", "n_steps": 64},
    ("mat", "EmptyGoal-v0", 4): {"n_envs": 8, "policy": "MlpPolicy", "n_steps": 64},
    ("mat", "FireFighter-v0", 1): {"n_envs": 8, "policy": "MlpPolicy", "n_steps": 64, "normalize": _REWARD_SCALING},
}


@pytest.mark.parametrize(("algo", "env_id", "k"), list(EXPECTED_SETTINGS), ids=lambda v: str(v))
def test_the_settings_are_those_written_by_hand(algo: str, env_id: str, k: int) -> None:
    assert toy_learning.settings(algo, env_id, k) == EXPECTED_SETTINGS[(algo, env_id, k)]


def test_the_models_are_built_with_those_settings() -> None:
    """The models themselves: Go Together at k = 3 (its own learning rate), Fire Fighter (reward scaling), MAT."""
    model = make_model("ma2dbt", "GoTogether-v0", 3, seed=0)
    assert isinstance(model.env, DummyVecEnv) and model.n_envs == 8
    assert model.policy.n_tokens == 2 * 3  # 2 agents, k = 3 sub-actions each
    assert (model.n_steps, model.batch_size, model.n_epochs, model.learning_rate) == (64, 128, 10, 1e-3)
    assert model.baseline == "gae" and model.policy.d_model == 32 and model.policy.split_actions
    assert model.seed == 0 and model.device.type == "cpu"

    model = make_model("ma2dbt", "FireFighter-v0", 1, seed=2, n_envs=2, n_steps=16)
    assert isinstance(model.env, VecNormalize) and model.n_envs == 2
    assert not model.env.norm_obs and model.env.norm_reward and model.env.gamma == 0.99
    assert (model.n_steps, model.batch_size, model.n_epochs, model.learning_rate) == (16, 128, 10, 3e-4)
    assert model.policy.d_model == 32 and model.seed == 2

    model = make_model("mat", "Cleaner-v0", 3, seed=0)
    assert type(model) is MAT and isinstance(model.env, DummyVecEnv) and model.n_envs == 8
    assert (model.n_steps, model.n_epochs, model.learning_rate) == (64, 15, 5e-4)  # MAT's own epochs and lr
    assert not model.policy.split_actions and model.policy.d_model == 64


def test_the_settings_file_is_a_zoo_config() -> None:
    assert toy_learning.SETTINGS_FILE == CONFIG_DIR / "toy_learning.yml" and toy_learning.SETTINGS_FILE.is_file()
    assert set(toy_learning.SETTINGS) == {"ma2dbt", "mat"}
    assert all(set(section) == set(CONFIGS) for section in toy_learning.SETTINGS.values())


class _NoAliases(yaml.SafeDumper):
    def ignore_aliases(self, data) -> bool:
        return True


def _bad_file(tmp_path: Path, change) -> Path:
    """A copy of the settings file with ``change(document)`` applied to one entry (its anchors written out)."""
    document = yaml.safe_load(yaml.dump(yaml.safe_load(toy_learning.SETTINGS_FILE.read_text()), Dumper=_NoAliases))
    change(document)
    path = tmp_path / "toy_learning.yml"
    path.write_text(yaml.safe_dump(document))
    return path


@pytest.mark.parametrize(
    ("change", "needles"),
    [
        (lambda d: d["ma2dbt"]["Cleaner-v0"].update(n_stpes=8), ["ma2dbt/Cleaner-v0", "'n_stpes'", "did you mean 'n_steps'"]),
        (
            lambda d: d["ma2dbt"]["GoTogether-v0"]["per_k"][3].update(learnig_rate=1e-3),
            ["ma2dbt/GoTogether-v0 at k = 3", "'learnig_rate'", "'learning_rate'"],
        ),
        (
            lambda d: d["mat"]["EmptyGoal-v0"].update(policy_kwargs={"d_modle": 32}),
            ["mat/EmptyGoal-v0", "unknown policy_kwargs key 'd_modle'", "'d_model'"],
        ),
        (
            lambda d: d["mat"]["FireFighter-v0"]["normalize"].update(norm_rewards=True),
            ["mat/FireFighter-v0", "normalize key 'norm_rewards'", "'norm_reward'"],
        ),
        (lambda d: d["ma2dbt"]["Cleaner-v0"].update(n_timesteps=100), ["'n_timesteps'", "budgets"]),
        (lambda d: d["ma2dbt"]["Cleaner-v0"].update(frame_stack=2), ["'frame_stack'", "not read by the toy benchmark"]),
        (lambda d: d["ma2dbt"]["Cleaner-v0"].update(seed=3), ["'seed'"]),
        (lambda d: d["ma2dbt"]["Cleaner-v0"].update(policy="CnnPolicy"), ["unknown policy 'CnnPolicy'"]),
        (lambda d: d["ma2dbt"]["Cleaner-v0"].update(per_k={"3": {}}), ["per_k must map k"]),
        (lambda d: d.update(mappo={}), ["unknown algorithm section 'mappo'"]),
        (lambda d: d["mat"].update({"GoTogther-v0": {}}), ["unknown env 'GoTogther-v0'", "'GoTogether-v0'"]),
        (lambda d: d["mat"].pop("Cleaner-v0"), ["mat/Cleaner-v0: missing"]),
    ],
)
def test_a_bad_settings_file_is_an_error_naming_the_key(tmp_path: Path, change, needles: list[str]) -> None:
    path = _bad_file(tmp_path, change)
    with pytest.raises(ZooInputError) as excinfo:
        toy_learning.load_settings(path)
    assert str(path) in str(excinfo.value)
    for needle in needles:
        assert needle in str(excinfo.value), (needle, str(excinfo.value))


@pytest.mark.slow
@pytest.mark.parametrize("k", [1, 3])
@pytest.mark.parametrize("env_id", list(CONFIGS))
def test_ma2dbt_beats_random(env_id: str, k: int) -> None:
    """MA2DBT's mean return on the eval seeds exceeds the random policy's on the same seeds by the env's margin."""
    model = train("ma2dbt", env_id, k, seed=TRAIN_SEED)
    learned = evaluate(model, env_id, k)
    rand = random_returns(env_id, k)
    margin = CONFIGS[env_id].margin
    assert learned.mean() >= rand.mean() + margin, (
        f"{env_id} k={k}: MA2DBT {learned.mean():.2f} vs random {rand.mean():.2f}; needed a margin of {margin}"
    )


@pytest.mark.slow
def test_ma2dbt_football_k4_split_view_trains_and_predicts() -> None:
    """At k = 4 the split view is 4 tokens of 19 options: it learns a small budget and predicts valid chunks."""
    model = make_model("ma2dbt", "EmptyGoal-v0", 4, seed=TRAIN_SEED, n_envs=4, n_steps=64)
    policy = model.policy
    assert policy.split_actions and policy.n_tokens == 4 and policy.m_max == 19
    assert policy.action_head.out_features == 4 * 19  # one 19-way head per sub-action position
    model.learn(2 * 4 * 64)
    assert model.num_timesteps == 2 * 4 * 64 and len(model.ep_info_buffer) > 0
    env = gym.make("EmptyGoal-v0", steps_per_decision=4)
    obs, _ = env.reset(seed=EVAL_SEEDS[0])
    for _ in range(5):
        action = model.predict(obs)[0]
        assert action.shape == (4,) and env.action_space.contains(action)
        obs, _, terminated, truncated, info = env.step(action)
        assert 1 <= info["executed_steps"] <= 4
        if terminated or truncated:
            break
    returns = evaluate(model, "EmptyGoal-v0", 4, seeds=EVAL_SEEDS[:3])
    assert np.all((returns == 0) | (returns == 1))


@pytest.mark.slow
def test_mat_football_k4_product_view_builds_decides_and_updates() -> None:
    """MAT's product view at k = 4: one token per decision over 19^4 = 130,321 options; it decides and updates.

    Measured facts (peak memory, time per decision and per update) are in ``docs/results/toy_envs.md``, written by
    ``python -m sb3_ma2dbt.benchmarks.toy_learning``; this test pins what they rest on.
    """
    model = make_model("mat", "EmptyGoal-v0", 4, seed=TRAIN_SEED, n_envs=1, n_steps=16, n_epochs=1)
    policy = model.policy
    assert not policy.split_actions and policy.n_tokens == 1
    assert policy.m_max == FOOTBALL_OPTIONS_K4 and policy.action_head.out_features == FOOTBALL_OPTIONS_K4
    assert policy.option_embed.num_embeddings == FOOTBALL_OPTIONS_K4 + 1  # every option, then the start token
    head_and_embedding = (policy.d_model + 1) * FOOTBALL_OPTIONS_K4 + policy.d_model * (FOOTBALL_OPTIONS_K4 + 1)
    n_params = sum(p.numel() for p in policy.parameters())
    assert head_and_embedding > 0.95 * n_params  # the 130,321-way head and embedding are nearly the whole model
    env = gym.make("EmptyGoal-v0", steps_per_decision=4)
    obs, _ = env.reset(seed=EVAL_SEEDS[0])
    action = model.predict(obs)[0]
    assert action.shape == (4,) and env.action_space.contains(action)  # the product option, decoded to 4 primitives
    before = policy.action_head.weight.detach().clone()
    model.learn(16)  # one rollout, one update
    assert model.num_timesteps == 16
    assert not th.equal(before, policy.action_head.weight.detach())
