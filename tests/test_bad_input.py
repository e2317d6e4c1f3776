"""Bad input, for every registered algorithm: envs and spaces it cannot train on, NaN and misshapen observations.

The team-view algorithms take a team view (``TeamEnv``) and refuse anything else; IPPO takes a ParallelEnv or an
id and refuses a team view. Each algorithm's own arguments are checked in its own test file.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

from sb3_ma2dbt import TeamEnv
from tests.dummy_envs import DyingEnv, NaNEnv


class UnequalTeam(gym.Env):
    """A team view whose two agents have different sub-action spaces."""

    observation_space = spaces.Box(-1, 1, (2, 3))
    action_space = spaces.MultiDiscrete([3, 2, 3, 3])


class OddTeam(UnequalTeam):
    """A 'team view' whose action space does not split into one block per agent."""

    action_space = spaces.MultiDiscrete([3, 2, 3])


class DictObs(DyingEnv):
    """A ParallelEnv with Dict observations (IPPO's black death needs Box ones)."""

    def observation_space(self, agent):
        return spaces.Dict({"x": spaces.Box(0, 1, (2,))})


def test_env_of_the_wrong_kind_is_refused(algorithm):
    cls = algorithm.load()
    if algorithm.team_view:  # a single-agent env is no team view
        with pytest.raises(TypeError, match=rf"{cls.__name__} needs a team view"):
            cls("MlpPolicy", "CartPole-v1")
    else:  # a team view is no ParallelEnv: the error points to the team-view algorithm
        with pytest.raises(TypeError, match=rf"{cls.__name__} needs a PettingZoo ParallelEnv.*use MAPPO"):
            cls("MlpPolicy", gym.make("CoordinationGame-v0"))


def test_unknown_env_id_is_refused(algorithm):
    cls = algorithm.load()
    phrase = "is neither a policy" if algorithm.team_view else "is not an env id of this package"
    with pytest.raises(ValueError, match=rf"'NoSuchEnv-v9' {phrase}"):
        cls("NoSuchEnv-v9")


def test_missing_env_is_refused(algorithm):
    cls = algorithm.load()
    with pytest.raises(ValueError, match=rf"{cls.__name__} needs an env: {cls.__name__}\("):
        cls("MlpPolicy")


def test_spaces_it_cannot_train_on_are_refused(algorithm):
    cls = algorithm.load()
    if not algorithm.team_view:
        with pytest.raises(TypeError, match="Box observations"):
            cls(DictObs())
        return
    with pytest.raises(ValueError, match="unequal sub-action spaces"):
        cls("MlpPolicy", UnequalTeam())
    with pytest.raises(ValueError, match="equal agent blocks"):
        cls("MlpPolicy", OddTeam())
    with pytest.raises(TypeError, match=rf"{cls.__name__} needs discrete sub-actions.*Box action space"):
        cls("MlpPolicy", "Pendulum-v1")


def test_predict_refuses_misshapen_observations(algorithm, make_model):
    model = make_model(algorithm.name)
    # the team view's error, or (IPPO: SB3's predict on one agent's observation) SB3's
    message = "does not fit the team view" if algorithm.team_view else "Unexpected observation shape"
    with pytest.raises(ValueError, match=message):
        model.predict(np.zeros((3, 3), dtype=np.float32))


def test_predict_refuses_nan_observations(algorithm, make_model):
    model = make_model(algorithm.name)
    shape = model.observation_space.shape
    with pytest.raises(ValueError, match="NaN"):
        model.predict(np.full(shape, np.nan, dtype=np.float32))
    with pytest.raises(ValueError, match="NaN or infinite"):
        model.predict(np.full((3, *shape), np.inf, dtype=np.float32))


def test_nan_observations_from_the_env_are_refused(algorithm, make_model, rollout_steps):
    env = TeamEnv(NaNEnv(n_agents=2)) if algorithm.team_view else NaNEnv(n_agents=2)
    model = make_model(algorithm.name, env=env)
    with pytest.raises(ValueError, match="NaN"):
        model.learn(rollout_steps(model))
