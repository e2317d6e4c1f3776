"""SuperSuit 3.11.0's PettingZoo → SB3 traps (``docs/sb3_integration.md``, "SuperSuit → SB3: the traps", traps 1–6):
each test shows the raw behaviour of the standard recipe and that :func:`make_supersuit_vec_env` fixes it."""

import numpy as np
import pytest
import supersuit as ss
from stable_baselines3 import PPO

import envs.coordination as coordination
import torch as th

from sb3_ma2dbt.common.supersuit_vec import make_supersuit_vec_env
from tests.dummy_envs import DyingEnv

th.set_num_threads(1)


def raw(par_env, n_copies=2, num_cpus=0):
    """The ecosystem's standard recipe, untouched."""
    markov = ss.pettingzoo_env_to_vec_env_v1(par_env)
    return ss.concat_vec_envs_v1(markov, n_copies, num_cpus=num_cpus, base_class="stable_baselines3")


def rollout(venv, steps, seed=None):
    """Observations of every slot over ``steps`` steps of fixed actions (after a seeded reset)."""
    if seed is None:
        obs = venv.reset()
    else:
        venv.seed(seed)
        obs = venv.reset()
    frames = [obs]
    for _ in range(steps):
        obs, *_ = venv.step(np.zeros((venv.num_envs, 2), dtype=np.int64))
        frames.append(obs)
    return np.stack(frames, axis=1)  # (slots, steps + 1, obs_dim)


def test_trap1_seeding():
    venv = raw(coordination.parallel_env())
    calls = (lambda: venv.seed(0), lambda: venv.reset(seed=0), lambda: PPO("MlpPolicy", venv, seed=0, n_steps=8, batch_size=8))
    for call in calls:
        with pytest.raises(AttributeError, match="no attribute 'seed'"):
            call()
    fixed = make_supersuit_vec_env(coordination.parallel_env(), n_copies=2)
    assert fixed.seed(5) == [5, 5, 6, 6]  # copy c (slots c·n … c·n + n − 1) gets seed + c
    a = rollout(fixed, 12, seed=5)
    b = rollout(make_supersuit_vec_env(coordination.parallel_env(), n_copies=2), 12, seed=5)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a[:2], a[2:])  # the two copies differ
    PPO("MlpPolicy", fixed, seed=0, n_steps=8, batch_size=8).learn(32)


def test_trap2_truncation_flag():
    venv = raw(coordination.parallel_env(max_cycles=3))
    venv.reset()
    for _ in range(3):
        _, _, dones, infos = venv.step(np.zeros((4, 2), dtype=np.int64))
    assert dones.all() and not any("TimeLimit.truncated" in info for info in infos)  # a time limit looks like an end

    fixed = make_supersuit_vec_env(coordination.parallel_env(max_cycles=3), n_copies=2)
    fixed.reset()
    for _ in range(3):
        _, _, dones, infos = fixed.step(np.zeros((4, 2), dtype=np.int64))
    assert dones.all() and all(info["TimeLimit.truncated"] for info in infos)
    assert all("terminal_observation" in info for info in infos)  # what SB3 bootstraps from

    ends = make_supersuit_vec_env(DyingEnv(n_agents=2), n_copies=1)  # every agent terminates: a true end
    ends.reset()
    for _ in range(2):
        _, _, dones, infos = ends.step(np.zeros((2, 2), dtype=np.int64))
    assert dones.all() and not any(info["TimeLimit.truncated"] for info in infos)


def test_trap3_attributes_and_render_mode():
    venv = raw(coordination.parallel_env(render_mode="ansi"))
    with pytest.raises(AttributeError, match="get_attr"):
        venv.get_attr("render_mode")
    bare = coordination.parallel_env()
    del bare.render_mode
    with pytest.raises(AttributeError, match="render_mode"):
        raw(bare)
    multi = raw(coordination.parallel_env(render_mode="ansi"), n_copies=2, num_cpus=2)
    assert multi.render_mode is None  # lost across processes
    multi.close()

    fixed = make_supersuit_vec_env(coordination.parallel_env(render_mode="ansi", max_cycles=5), n_copies=2)
    assert fixed.render_mode == "ansi" and fixed.get_attr("render_mode") == ["ansi"] * 4
    assert fixed.get_attr("max_cycles") == [5] * 4 and fixed.has_attr("state")
    fixed.reset()
    assert len(fixed.env_method("state")) == 4
    fixed.set_attr("max_cycles", 7, indices=[2, 3])
    assert fixed.get_attr("max_cycles") == [5, 5, 7, 7]
    bare = coordination.parallel_env()
    del bare.render_mode
    assert make_supersuit_vec_env(bare).render_mode is None
    across = make_supersuit_vec_env(coordination.parallel_env(render_mode="ansi"), n_copies=2, num_cpus=2)
    try:
        assert across.render_mode == "ansi" and across.get_attr("render_mode") == ["ansi"] * 4
        with pytest.raises(AttributeError, match="other processes"):
            across.get_attr("max_cycles")
    finally:
        across.close()


def test_trap4_black_death_flags_the_real_last_step():
    # DyingEnv: agent i leaves after i + 1 steps with reward i + 1 per step; all have left after step 3.
    venv = ss.pettingzoo_env_to_vec_env_v1(ss.black_death_v3(DyingEnv(n_agents=3)))
    venv.reset()
    flags = []
    for _ in range(4):
        _, rewards, terms, truncs, _ = venv.step(np.zeros((3, 2), dtype=np.int64))
        flags.append((rewards.tolist(), (terms | truncs).tolist()))
    assert flags[2] == ([0.0, 0.0, 3.0], [False] * 3)  # the real last step is not flagged (AND instead of OR)
    assert flags[3] == ([0.0, 0.0, 0.0], [True] * 3)  # one extra all-zero step ends it

    fixed = make_supersuit_vec_env(DyingEnv(n_agents=3), n_copies=1, monitor=False)
    fixed.reset()
    steps = [fixed.step(np.zeros((3, 2), dtype=np.int64)) for _ in range(3)]
    assert [s[1].tolist() for s in steps] == [[1, 2, 3], [0, 2, 3], [0, 0, 3]]  # zero reward once an agent has left
    assert [s[2].tolist() for s in steps] == [[False] * 3, [False] * 3, [True] * 3]
    np.testing.assert_array_equal(steps[1][0][0], [0, 0])  # black death: a zero observation
    assert not any(info["TimeLimit.truncated"] for info in steps[2][3])

    cut = make_supersuit_vec_env(DyingEnv(n_agents=3, horizon=2), n_copies=1, monitor=False)
    cut.reset()
    cut.step(np.zeros((3, 2), dtype=np.int64))
    _, _, dones, infos = cut.step(np.zeros((3, 2), dtype=np.int64))
    assert dones.all()
    # agent 0 terminated at step 1, agent 1 at step 2 (and hit the horizon: termination wins), agent 2 was cut
    assert [info["TimeLimit.truncated"] for info in infos] == [False, False, True]


def test_trap5_distinct_seeds_across_processes():
    rawenv = raw(coordination.parallel_env(), n_copies=4, num_cpus=2)
    try:
        rawenv.venv.reset(seed=0)  # SuperSuit's own seeded reset: copies get seeds [0, 1, 1, 2]
        frames = [rawenv.venv.reset(seed=0)[0]]
        for _ in range(12):
            frames.append(rawenv.venv.step(np.zeros((8, 2), dtype=np.int64))[0])
    finally:
        rawenv.close()
    copies = np.stack(frames, axis=1)[:, :, :3].reshape(4, 2, 13, 3)[:, 0]  # context of agent 0 of each copy
    assert np.array_equal(copies[1], copies[2])  # two copies run identical trajectories

    across = make_supersuit_vec_env(coordination.parallel_env(), n_copies=4, num_cpus=2)
    try:
        multi = rollout(across, 12, seed=0)
    finally:
        across.close()
    single = rollout(make_supersuit_vec_env(coordination.parallel_env(), n_copies=4), 12, seed=0)
    np.testing.assert_array_equal(multi, single)  # copy c gets seed + c, whatever the process layout
    contexts = multi[:, :, :3].reshape(4, 2, 13, 3)[:, 0]
    assert len({c.tobytes() for c in contexts}) == 4


def test_trap6_slot_layout_is_copy_major():
    venv = make_supersuit_vec_env(coordination.parallel_env(n_agents=3), n_copies=2)
    obs = venv.reset()
    # the observation ends with the one-hot agent index: slot = copy · n_agents + agent
    np.testing.assert_array_equal(obs[:, 3:].argmax(axis=1), [0, 1, 2, 0, 1, 2])
