"""Evaluation keeps the env's action masks: sb3-contrib's maskable evaluate_policy, TeamEvalCallback, the zoo's callbacks."""

import functools

import numpy as np
import pytest
from sb3_contrib.common.maskable.evaluation import evaluate_policy as maskable_evaluate_policy
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env

from sb3_ma2dbt import MA2DBT, TeamEnv, registry
from sb3_ma2dbt.common.callbacks import TeamEvalCallback, predict_takes_masks
from sb3_ma2dbt.common.team_policies import TeamPredict
from tests.dummy_envs import DyingEnv

SMALL = {"d_model": 16, "transformer_kwargs": {"delight_n_min": 2, "delight_n_max": 4}}


def _env():
    # option 0 of every sub-action is masked for live agents (tests/dummy_envs.py)
    return make_vec_env(lambda: TeamEnv(DyingEnv(n_agents=3, horizon=4, masks=True)), n_envs=1, seed=0)


def _record_predict(model):
    """Wrap ``model.predict`` so that each call's masks and actions are recorded."""
    calls = []
    predict = model.predict

    @functools.wraps(predict)  # keeps predict's signature (action_masks included)
    def recording(observation, *args, **kwargs):
        actions, state = predict(observation, *args, **kwargs)
        calls.append((kwargs.get("action_masks"), np.asarray(actions)))
        return actions, state

    model.predict = recording
    return calls


def _taken_options_allowed(masks, actions):
    """Every action of a (B, 6) batch picks an allowed option of the (B, 15) flat masks (nvec (3, 2) x 3 agents)."""
    offsets = np.array([0, 3, 5, 8, 10, 13])
    return bool(masks[np.arange(len(actions))[:, None], offsets + actions.reshape(len(actions), -1)].all())


def test_team_eval_callback_passes_the_env_masks(tmp_path):
    model = MA2DBT("MlpPolicy", _env(), policy_kwargs=SMALL, n_steps=8, batch_size=8, n_epochs=1, seed=0)
    callback = TeamEvalCallback(_env(), n_eval_episodes=2, eval_freq=8, deterministic=False, log_path=str(tmp_path))
    calls = _record_predict(model)
    model.learn(16, callback=callback)
    assert callback.masked and len(callback.evaluations_results) == 2  # it evaluated twice, with masks
    assert calls and all(masks is not None and masks.shape == (1, 15) for masks, _ in calls)
    assert all(_taken_options_allowed(masks, actions) for masks, actions in calls)


def test_maskable_evaluate_policy_masks_our_models():
    model = MA2DBT("MlpPolicy", _env(), policy_kwargs=SMALL, n_steps=8, batch_size=8, n_epochs=1, seed=0)
    calls = _record_predict(model)
    maskable_evaluate_policy(model, _env(), n_eval_episodes=3, deterministic=False)
    assert calls and all(masks is not None and _taken_options_allowed(masks, actions) for masks, actions in calls)


def test_team_eval_callback_without_mask_support_evaluates_as_sb3(tmp_path):
    model = PPO("MlpPolicy", _env(), n_steps=8, batch_size=8, n_epochs=1, seed=0)
    assert not predict_takes_masks(model)
    callback = TeamEvalCallback(_env(), n_eval_episodes=2, eval_freq=8, log_path=str(tmp_path))
    model.learn(16, callback=callback)
    assert not callback.masked and callback.evaluations_results and (tmp_path / "evaluations.npz").is_file()


def test_the_zoo_evaluates_with_masks():
    rl_zoo3 = pytest.importorskip("rl_zoo3", reason="the zoo extra")  # CI installs it: this runs there
    from rl_zoo3 import exp_manager

    from sb3_ma2dbt import zoo

    zoo.register()
    assert exp_manager.EvalCallback is TeamEvalCallback  # --eval-freq
    assert issubclass(exp_manager.TrialEvalCallback, TeamEvalCallback)  # -optimize's trials
    assert issubclass(exp_manager.TrialEvalCallback, rl_zoo3.callbacks.TrialEvalCallback)  # still reports to Optuna


@pytest.mark.parametrize("name", [name for name, entry in registry.ALGORITHMS.items() if entry.team_view])
def test_every_team_policy_predicts_through_one_implementation(name, make_model):
    """MA2DBT's transformer, MAPPO's and MADDPG's policies share ``TeamPredict.predict``: one observation or a
    batch, masks one row per observation, each honoured (a mask allowing one option per sub-action forces it)."""
    model = make_model(name)
    assert type(model.policy).predict is TeamPredict.predict
    nvec = np.asarray(model.action_space.nvec)
    rng = np.random.default_rng(0)
    obs = rng.uniform(-1, 1, (4, *model.observation_space.shape)).astype(np.float32)
    forced = rng.integers(0, nvec, size=(4, len(nvec)))  # one allowed option per sub-action, per observation
    masks = np.zeros((4, int(nvec.sum())), dtype=bool)
    for row in range(4):
        masks[row, np.cumsum(np.r_[0, nvec[:-1]]) + forced[row]] = True
    for deterministic in (True, False):
        batch, state = model.predict(obs, deterministic=deterministic, action_masks=masks)
        assert state is None and batch.shape == (4, len(nvec))
        np.testing.assert_array_equal(batch, forced)
        single, _ = model.policy.predict(obs[2], deterministic=deterministic, action_masks=masks[2])
        np.testing.assert_array_equal(single, forced[2])
    first, _ = model.predict(obs, deterministic=True)
    again = np.stack([model.predict(o, deterministic=True)[0] for o in obs])
    np.testing.assert_array_equal(first, again)  # a batch decides as its rows one by one
