"""The team view: spaces, action layout, reward, termination, death masking, infos, bad input."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_util import make_vec_env

import sb3_ma2dbt  # noqa: F401  (registers the ids)
from envs.coordination import CoordinationGame
from sb3_ma2dbt import TeamEnv
from tests.dummy_envs import DyingEnv, NaNEnv


def test_check_env_and_registered_id():
    env = gym.make("CoordinationGame-v0", n_agents=3, n_sub=2)
    check_env(env.unwrapped, skip_render_check=True)
    assert env.observation_space.shape == (3, 6)
    assert env.action_space.nvec.tolist() == [3, 3, 3, 3, 3, 3]
    venv = make_vec_env("CoordinationGame-v0", n_envs=2, seed=0)
    obs = venv.reset()
    assert obs.shape == (2, 2, 5)


def test_action_layout_is_agent_major():
    par = DyingEnv(n_agents=3, nvec=(3, 2))
    env = TeamEnv(par)
    assert env.action_space.nvec.tolist() == [3, 2, 3, 2, 3, 2]
    env.reset(seed=0)
    env.step(np.array([2, 1, 0, 1, 1, 0]))
    received = par.received[-1]
    assert received["a0"].tolist() == [2, 1]
    assert received["a1"].tolist() == [0, 1]
    assert received["a2"].tolist() == [1, 0]


def test_discrete_agents_count_as_one_sub_action():
    par = DyingEnv(n_agents=2, nvec=(4,))
    env = TeamEnv(par)
    assert env.action_space.nvec.tolist() == [4, 4]
    env.reset()
    env.step(np.array([3, 1]))
    assert par.received[-1] == {"a0": 3, "a1": 1}


def test_reward_mean_and_sum():
    env = TeamEnv(DyingEnv(n_agents=3))
    env.reset()
    _, reward, *_ = env.step(env.action_space.sample())
    assert reward == pytest.approx((1 + 2 + 3) / 3)
    env = TeamEnv(DyingEnv(n_agents=3), reward_mode="sum")
    env.reset()
    _, reward, _, _, info = env.step(env.action_space.sample())
    assert reward == pytest.approx(6.0)
    np.testing.assert_allclose(info["agent_rewards"], [1, 2, 3])
    # Second step: agent a0 has left, so only a1 and a2 report rewards.
    _, reward, *_ = env.step(env.action_space.sample())
    assert reward == pytest.approx(5.0)


def test_death_masking_and_termination():
    par = DyingEnv(n_agents=3, nvec=(3, 2))
    env = TeamEnv(par)
    obs, info = env.reset()
    assert info["alive"].tolist() == [1, 1, 1]
    obs, _, terminated, truncated, info = env.step(np.array([1, 1, 1, 1, 1, 1]))
    assert not terminated and not truncated
    assert info["alive"].tolist() == [0, 1, 1]
    np.testing.assert_array_equal(obs[0], 0.0)  # dead agent's row is zero
    assert obs[1].tolist() == [1.0, 1.0]
    masks = env.action_masks()
    # agent 0 (dead): only option 0 of each sub-action; agents 1, 2: everything
    assert masks[:5].tolist() == [True, False, False, True, False]
    assert masks[5:].all()
    assert info["action_masks"].tolist() == masks.tolist()
    env.step(np.array([2, 1, 1, 1, 1, 1]))
    assert "a0" not in par.received[-1]  # a dead agent's action is ignored
    _, _, terminated, truncated, info = env.step(np.zeros(6, dtype=np.int64))
    assert terminated and not truncated  # every agent terminated


def test_truncation_is_flagged_for_bootstrapping():
    env = TeamEnv(DyingEnv(n_agents=3, horizon=2))
    env.reset()
    env.step(env.action_space.sample())
    _, _, terminated, truncated, _ = env.step(env.action_space.sample())
    # a1 terminated at step 2 but a2 was cut by the horizon
    assert truncated and not terminated
    # The truncated agent keeps its real final observation (for bootstrapping); the terminated ones are zero.
    env = TeamEnv(DyingEnv(n_agents=3, horizon=2))
    env.reset()
    env.step(np.zeros(6, dtype=np.int64))
    obs, _, _, truncated, info = env.step(np.zeros(6, dtype=np.int64))
    assert truncated and info["alive"].tolist() == [0, 0, 1]
    assert obs[2].tolist() == [2.0, 2.0] and not obs[:2].any()
    venv = make_vec_env(lambda: TeamEnv(DyingEnv(n_agents=3, horizon=2)), n_envs=1)
    venv.reset()
    venv.step(np.zeros((1, 6), dtype=np.int64))
    _, _, dones, infos = venv.step(np.zeros((1, 6), dtype=np.int64))
    assert dones[0] and infos[0]["TimeLimit.truncated"]


@pytest.mark.parametrize("masks", [True, "flat"])
def test_info_state_masks_and_shared_keys(masks):
    env = TeamEnv(DyingEnv(n_agents=2, masks=masks))  # Gymnasium's tuple form and sb3-contrib's flat form
    _, info = env.reset()
    assert info["state"].tolist() == [0.0]
    assert info["team_fact"] == 7  # equal in every agent's info: lifted
    assert "own" not in info  # differs between agents: only in agent_infos
    assert info["agent_infos"]["a1"]["own"] == 1
    assert env.provides_action_masks
    # nvec (3, 2), option 0 of each sub-action invalid: [F, T, T | F, T] per agent
    assert info["action_masks"].tolist() == [False, True, True, False, True] * 2
    assert env.action_masks().tolist() == info["action_masks"].tolist()


@pytest.mark.parametrize(
    "bad, match",
    [
        ((np.ones(3, dtype=np.int8),), "1 parts, expected one per sub-action"),
        ((np.ones(3, dtype=np.int8), np.ones(3, dtype=np.int8)), r"Sub-action 1's mask has shape \(3,\)"),
        (np.ones(4, dtype=np.int8), r"shape \(4,\), expected \(5,\)"),
    ],
)
def test_wrong_mask_shapes_name_the_agent(bad, match):
    base = DyingEnv(n_agents=2)
    original = base._infos
    base._infos = lambda: {a: {**info, "action_mask": bad} for a, info in original().items()}
    with pytest.raises(ValueError, match=f"Agent 'a0'.*{match}"):
        TeamEnv(base).reset()


def test_seeded_reset_is_reproducible():
    env = gym.make("CoordinationGame-v0")
    first = [env.reset(seed=3)[0]] + [env.step(env.action_space.sample())[0] for _ in range(3)]
    second = [env.reset(seed=3)[0]] + [env.step(env.action_space.sample())[0] for _ in range(3)]
    for a, b in zip(first, second):
        np.testing.assert_array_equal(a, b)


class _BoxActionEnv(DyingEnv):
    def action_space(self, agent):
        return spaces.Box(-1, 1, (2,))


class _UnequalEnv(DyingEnv):
    def action_space(self, agent):
        return spaces.MultiDiscrete([3, 2] if agent == "a0" else [3, 3])


class _UnequalObsEnv(DyingEnv):
    def observation_space(self, agent):
        return spaces.Box(-1, 1, (2 if agent == "a0" else 3,))


def test_bad_input_errors():
    with pytest.raises(TypeError, match="ParallelEnv"):
        TeamEnv(gym.make("CartPole-v1"))
    with pytest.raises(TypeError, match="Box action space"):
        TeamEnv(_BoxActionEnv())
    with pytest.raises(ValueError, match="share one action space"):
        TeamEnv(_UnequalEnv())
    with pytest.raises(ValueError, match="share one observation space"):
        TeamEnv(_UnequalObsEnv())
    with pytest.raises(ValueError, match="reward_mode"):
        TeamEnv(DyingEnv(), reward_mode="max")
    env = TeamEnv(DyingEnv(n_agents=2, nvec=(3, 2)))
    env.reset()
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(3, dtype=np.int64))
    with pytest.raises(ValueError, match="outside"):
        env.step(np.array([0, 2, 0, 0]))
    with pytest.raises(ValueError, match="integers"):
        env.step(np.array([0.5, 0, 0, 0]))
    env = TeamEnv(NaNEnv(n_agents=2))
    env.reset()
    with pytest.raises(ValueError, match="NaN"):
        env.step(env.action_space.sample())


def test_coordination_game_optimum():
    game = CoordinationGame(n_agents=3, n_sub=3)
    for c in range(3):
        assert game.team_reward(np.full(9, c), c) == pytest.approx(1.0)
    # The climbing game's safe equilibrium: every u = 2 earns 5/11.
    assert game.team_reward(np.full(9, 2), 0) == pytest.approx(5 / 11)
    # Miscoordination within agent 0 (u=0 then u=1) costs -30 on that edge.
    joint = np.zeros(9, dtype=np.int64)
    joint[1] = 1
    n_edges = len(game.edges)
    assert n_edges == 3 * 2 + 2
    assert game.team_reward(joint, 0) == pytest.approx((11 * (n_edges - 2) - 30 - 30) / (11 * n_edges))
