"""EscortVecEnv (envs/escort/vec_env.py): the same trajectories as make_vec_env("EscortEnv-v0") on the same seeds,
SB3's VecEnv API, sb3-contrib's masks, the lazy import and the numpy fallback."""

import subprocess
import sys

import numpy as np
import pytest
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecEnv, VecMonitor

import envs  # noqa: F401 - registers EscortEnv-v0
from envs import native
from envs.escort import EscortVecEnv, fast_step

needs_compiler = pytest.mark.skipif(fast_step.load_library() is None, reason="no C compiler: the compiled step is unavailable")

# Each UAV leans toward one flight direction (north at the radars, south and sideways to the map's edges);
# NORTH sends the whole swarm at the radars.
LEAN = [3, 2, 3, 0, 3, 1]
NORTH = [3]
# A scenario where blue sees and shoots UAVs from far away: deaths, dead UAVs' masks, whole teams lost (terminated).
LOSSES = {"uav_rcs_m2": 5.0, "track_confirm_looks": 1, "fire_kill_probability": 1.0, "fire_reload_s": 2.0}


def _actions(nvec_agent, n_agents, n_envs, rng, lean, heading):
    act = rng.integers(0, nvec_agent, size=(n_envs, n_agents, len(nvec_agent)))
    for i in range(n_agents):
        act[rng.random(n_envs) < lean, i, 0] = heading[i % len(heading)]
    return act.reshape(n_envs, -1)


def _assert_same_info(ref, got, where):
    assert set(ref) - {"agent_infos", "episode"} == set(got), (where, set(ref) ^ set(got))
    for key, value in got.items():
        expected = ref[key]
        if key == "episode_metrics":
            assert value == expected, where
        elif key == "TimeLimit.truncated":
            assert value is expected, where
        else:
            assert isinstance(value, np.ndarray) and value.dtype == expected.dtype and value.shape == expected.shape
            assert np.array_equal(value, expected), (where, key)


def _compare(n_envs, seed, steps, with_state=True, lean=0.6, heading=LEAN, **env_kwargs):
    """Step make_vec_env's DummyVecEnv of team views and an EscortVecEnv side by side; return what happened."""
    ref = make_vec_env("EscortEnv-v0", n_envs=n_envs, seed=seed, env_kwargs=env_kwargs)
    vec = EscortVecEnv(n_envs, seed=seed, with_state=with_state, **env_kwargs)
    assert vec.observation_space == ref.observation_space and vec.action_space == ref.action_space
    obs_ref, obs = ref.reset(), vec.reset()
    assert obs.dtype == np.float32 and np.array_equal(obs, obs_ref)
    for info_ref, info in zip(ref.reset_infos, vec.reset_infos):
        _assert_same_info({k: v for k, v in info_ref.items() if with_state or k != "state"}, info, "reset")
    rng = np.random.default_rng(seed)
    nvec, n_agents = vec.nvec_agent, vec.n_agents
    seen = {"truncated": 0, "terminated": 0, "deaths": 0}
    for t in range(steps):
        actions = _actions(nvec, n_agents, n_envs, rng, lean, heading)
        obs_ref, rew_ref, done_ref, infos_ref = ref.step(actions)
        obs, rew, done, infos = vec.step(actions)
        where = f"{env_kwargs} seed {seed} step {t}"
        assert obs.dtype == np.float32 and np.array_equal(obs, obs_ref), where
        assert rew.dtype == rew_ref.dtype and np.array_equal(rew, rew_ref), where
        assert done.dtype == done_ref.dtype and np.array_equal(done, done_ref), where
        for info_ref, info in zip(infos_ref, infos):
            if not with_state:
                info_ref.pop("state")
            assert ("terminal_observation" in info) == ("terminal_observation" in info_ref), where
            _assert_same_info(
                {k: v for k, v in info_ref.items() if k != "terminal_observation"},
                {k: v for k, v in info.items() if k != "terminal_observation"},
                where,
            )
            if "terminal_observation" in info_ref:
                assert np.array_equal(info["terminal_observation"], info_ref["terminal_observation"]), where
                seen["truncated" if info["TimeLimit.truncated"] else "terminated"] += 1
            seen["deaths"] += int(np.count_nonzero(info["alive"] == 0) > 0)
        masks = vec.action_masks()
        assert masks.shape == (n_envs, n_agents * int(nvec.sum())) and masks.dtype == bool
        assert np.array_equal(masks, np.stack(ref.env_method("action_masks")))
    if with_state:
        assert np.array_equal(vec.states(), np.stack([env.state() for env in ref.get_attr("par_env")]))
    ref.close()
    vec.close()
    return seen


@needs_compiler
@pytest.mark.parametrize("variant", ["paper", "reduced"])
@pytest.mark.parametrize(("level", "n_agents"), [("full", 6), ("recon", 3), ("jam3", 1), ("full", 1), ("jam3", 6)])
def test_same_trajectories_as_make_vec_env(level, variant, n_agents):
    """Observations, rewards, dones, infos, masks, terminal observations and states, over several episodes."""
    seen = _compare(3, 7, 500, level=level, variant=variant, n_agents=n_agents, max_cycles=120)
    assert seen["truncated"] >= 6


@needs_compiler
@pytest.mark.parametrize(("level", "n_agents"), [("full", 6), ("jam3", 3), ("recon", 6)])
def test_same_trajectories_with_deaths_and_terminations(level, n_agents):
    seen = _compare(4, 3, 500, lean=0.8, heading=NORTH, level=level, n_agents=n_agents, max_cycles=300, **LOSSES)
    assert seen["deaths"] > 0 and seen["terminated"] > 0


@pytest.mark.parametrize(
    ("level", "variant", "n_agents"), [("full", "paper", 6), ("recon", "reduced", 3), ("jam3", "paper", 1)]
)
def test_same_trajectories_with_the_numpy_step(level, variant, n_agents):
    kwargs = {"level": level, "variant": variant, "n_agents": n_agents, "max_cycles": 250, "fast": False, **LOSSES}
    seen = _compare(2, 11, 300, lean=0.8, heading=NORTH, **kwargs)
    assert seen["truncated"] + seen["terminated"] >= 2 and seen["deaths"] > 0


@needs_compiler
def test_without_state_info_and_switching_it_on():
    vec = EscortVecEnv(2, seed=0, max_cycles=50)
    vec.reset()
    act = np.zeros((2, vec.action_space.shape[0]), dtype=np.int64)
    assert "state" not in vec.step(act)[3][0]
    vec.set_attr("with_state", True)
    assert vec.get_attr("with_state") == [True, True]
    info = vec.step(act)[3][0]
    assert info["state"].shape == vec.state_space.shape and info["state"].dtype == np.float32
    copies = vec.get_attr("par_env")  # (their Python-side scalars brought up to date)
    assert np.array_equal(info["state"], copies[0].state())
    assert np.array_equal(vec.env_method("state", indices=[1])[0], copies[1].state())
    with pytest.raises(ValueError, match="every copy"):
        vec.set_attr("with_state", False, indices=[0])
    vec.with_state = False
    assert "state" not in vec.step(act)[3][0]


@needs_compiler
def test_sb3_api_seeds_masks_and_attributes():
    from sb3_contrib.common.maskable.utils import get_action_masks

    vec = EscortVecEnv(3, n_agents=2, level="jam3", max_cycles=30)
    assert isinstance(vec, VecEnv) and vec.num_envs == 3
    assert vec.seed(100) == [100, 101, 102]
    first = vec.reset()
    vec.seed(100)
    assert np.array_equal(vec.reset(), first)  # the seeds are used once, per reset, as DummyVecEnv uses them
    masks = get_action_masks(vec)
    assert masks.shape == (3, 2 * int(vec.nvec_agent.sum())) and masks.dtype == bool
    assert np.array_equal(masks, vec.action_masks())
    assert vec.has_attr("action_masks") and all(vec.get_attr("provides_action_masks"))
    assert np.array_equal(vec.get_attr("action_masks")[1](), masks[1])
    assert vec.get_attr("state_space")[0].shape == vec.envs[0].state_space.shape
    assert vec.get_attr("level", indices=[0, 2]) == ["jam3", "jam3"]
    assert vec.get_attr("par_env", indices=1) == [vec.envs[1]]
    assert vec.env_is_wrapped(VecMonitor) == [False, False, False]
    with pytest.raises(AttributeError):
        vec.get_attr("no_such_attribute")
    with pytest.raises(ValueError, match="out of step"):
        vec.env_method("reset")
    with pytest.raises(ValueError, match="shape"):
        vec.step(np.zeros((3, 5), dtype=np.int64))
    with pytest.raises(ValueError, match="outside"):
        vec.step(np.full((3, vec.action_space.shape[0]), 9, dtype=np.int64))
    with pytest.raises(ValueError, match="integers"):
        vec.step(np.full((3, vec.action_space.shape[0]), 0.5))
    # Scalars read through get_attr follow the C step; the step count restarts at each episode.
    act = np.zeros((3, vec.action_space.shape[0]), dtype=np.int64)
    for t in range(1, 31):
        _, _, dones, infos = vec.step(act)
        assert vec.get_attr("t") == ([t] * 3 if t < 30 else [0] * 3)
    assert dones.all() and all(info["TimeLimit.truncated"] for info in infos)
    assert infos[0]["episode_metrics"]["episode_length"] == 30.0


@needs_compiler
def test_vec_monitor_gives_the_monitor_episode_infos():
    ref = make_vec_env("EscortEnv-v0", n_envs=2, seed=1, env_kwargs={"n_agents": 2, "max_cycles": 40})
    vec = VecMonitor(EscortVecEnv(2, seed=1, n_agents=2, max_cycles=40))
    ref.reset(), vec.reset()
    rng = np.random.default_rng(0)
    for _ in range(80):
        act = rng.integers(0, vec.action_space.nvec, size=(2, vec.action_space.shape[0]))
        infos_ref, infos = ref.step(act)[3], vec.step(act)[3]
        for info_ref, info in zip(infos_ref, infos):
            assert ("episode" in info) == ("episode" in info_ref)
            if "episode" in info:
                assert info["episode"]["l"] == info_ref["episode"]["l"]
                assert info["episode"]["r"] == pytest.approx(
                    info_ref["episode"]["r"], rel=1e-5, abs=1e-6
                )  # Monitor rounds to 6 digits


def test_without_a_compiler_the_vec_env_uses_numpy(monkeypatch):
    monkeypatch.setattr(native, "compiler", lambda: None)
    monkeypatch.setattr(fast_step, "_LIBRARY", None)
    monkeypatch.setattr(fast_step, "_LOAD_TRIED", False)
    monkeypatch.setattr(fast_step, "_ERROR", "")
    with pytest.warns(RuntimeWarning, match="numpy step") as record:
        vec = EscortVecEnv(3, seed=0, n_agents=2, max_cycles=20, with_state=True)
    assert len([w for w in record if issubclass(w.category, RuntimeWarning)]) == 1
    assert not any(env.fast for env in vec.envs)
    vec.reset()
    for _ in range(25):
        obs, _, _, infos = vec.step(np.zeros((3, vec.action_space.shape[0]), dtype=np.int64))
    assert obs.shape == (3, 2, vec.obs_dim) and infos[0]["state"].shape == vec.state_space.shape


def test_step_before_reset_and_bad_arguments():
    vec = EscortVecEnv(1, n_agents=1, fast=False)
    with pytest.raises(RuntimeError, match="reset"):
        vec.step(np.zeros((1, vec.action_space.shape[0]), dtype=np.int64))
    with pytest.raises(ValueError, match="n_envs"):
        EscortVecEnv(0)
    with pytest.raises(ValueError, match="rgb_array"):
        EscortVecEnv(1, render_mode="human")


def test_import_envs_escort_stays_light():
    code = (
        "import sys, envs.escort\n"
        "assert 'envs.escort.vec_env' not in sys.modules\n"
        "heavy = {'torch', 'stable_baselines3', 'sb3_ma2dbt'}\n"
        "print(sorted({m.split('.')[0] for m in sys.modules} & heavy))\n"
        "from envs.escort import EscortVecEnv\n"
        "print(EscortVecEnv.__module__)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["[]", "envs.escort.vec_env"]


# ---------------------------------------------------------------------------------------------- the default
def test_ma2dbt_on_the_escort_id_trains_on_the_batched_vec_env_with_state_for_its_critic():
    from stable_baselines3.common.vec_env import VecMonitor

    from sb3_ma2dbt import MA2DBT

    small = {"d_model": 16, "transformer_kwargs": {"delight_n_min": 2, "delight_n_max": 4}}
    for baseline, with_state in (("gae", False), ("counterfactual", True)):
        model = MA2DBT("EscortEnv-v0", baseline=baseline, n_steps=8, batch_size=8, n_epochs=1, policy_kwargs=small, seed=0)
        assert isinstance(model.env, VecMonitor) and isinstance(model.env.venv, EscortVecEnv)
        assert model.env.venv.with_state is with_state  # the state is built only for a critic that reads it
        model.learn(16)
        assert model.num_timesteps == 16 and len(model.ep_info_buffer) == 0  # no episode has ended yet


def test_the_zoo_trains_and_evaluates_the_escort_on_the_batched_vec_env(tmp_path):
    import argparse

    from sb3_ma2dbt import zoo

    zoo.register()
    manager = zoo.ZooExperimentManager(argparse.Namespace(), "ma2dbt", "EscortEnv-v0", str(tmp_path), n_timesteps=16, seed=3)
    manager.save_path = str(tmp_path / "run")
    manager.env_kwargs = {"max_cycles": 50}
    train_env = manager.create_envs(2)
    eval_env = manager.create_envs(1, eval_env=True)
    for venv in (train_env, eval_env):
        assert isinstance(venv.unwrapped, EscortVecEnv)
    assert train_env.unwrapped.num_envs == 2 and train_env.unwrapped.get_attr("max_cycles") == [50, 50]
    assert (tmp_path / "run" / "0.monitor.csv").is_file()


def test_every_critic_of_the_state_gets_it_from_a_new_env_and_from_set_env():
    """MAPPO's critic and MA2DBT's Q critic read ``info["state"]``: the batched vec env is asked for it at setup and
    by ``set_env`` (a loaded model, the curriculum's next level); a model that does not read it leaves it off.
    (``python -m sb3_ma2dbt.train --algo mappo --env EscortEnv-v0`` stopped at its first step without it.)"""
    from sb3_ma2dbt import MA2DBT, MAPPO

    small = {"d_model": 16, "transformer_kwargs": {"delight_n_min": 2, "delight_n_max": 4}}
    makers = {
        "mappo": lambda env, **kw: MAPPO("MlpPolicy", env, n_steps=8, batch_size=8, n_epochs=1, seed=0, **kw),
        "ma2dbt counterfactual": lambda env, **kw: MA2DBT(
            "MlpPolicy", env, baseline="counterfactual", n_steps=8, batch_size=8, n_epochs=1, policy_kwargs=small, seed=0, **kw
        ),
    }
    for name, make in makers.items():
        env = EscortVecEnv(2, seed=0, n_agents=2, max_cycles=30)
        assert env.with_state is False
        model = make(env)
        assert env.with_state is True, name
        model.learn(32)
        other = EscortVecEnv(2, seed=5, n_agents=2, max_cycles=30)
        model.set_env(other)
        assert other.with_state is True, name
        model.learn(32, reset_num_timesteps=False)
        assert model.num_timesteps == 64, name
    for model in (
        MAPPO("MlpPolicy", EscortVecEnv(2, seed=0, n_agents=2), n_steps=8, policy_kwargs={"state_dim": 0}),
        MA2DBT("MlpPolicy", EscortVecEnv(2, seed=0, n_agents=2), baseline="gae", n_steps=8, policy_kwargs=small),
    ):
        assert model.get_env().get_attr("with_state") == [False, False]
        model.set_env(EscortVecEnv(2, seed=0, n_agents=2))
        assert model.get_env().get_attr("with_state") == [False, False]


@needs_compiler
@pytest.mark.parametrize(("level", "n_agents"), [("recon", 6), ("full", 3)])
def test_reward_terms_make_up_the_reward_and_add_up_to_the_episode_metrics(level, n_agents):
    """Each step's terms, weighed, are its team reward, on the compiled and the numpy step alike; over an episode
    the ``losses`` term adds up to ``uav_losses``, ``recon`` to ``located_radars`` and ``success`` is the metric's."""
    from envs.escort.reward import TERMS

    kwargs = {"level": level, "n_agents": n_agents, "max_cycles": 200, **LOSSES}
    fast, slow = EscortVecEnv(3, seed=5, **kwargs), EscortVecEnv(3, seed=5, fast=False, **kwargs)
    fast.reset(), slow.reset()
    assert np.array_equal(fast.reward_terms(), np.zeros((3, len(TERMS))))
    rng = np.random.default_rng(5)
    column = {name: TERMS.index(name) for name in ("losses", "recon", "success")}
    sums, episodes = np.zeros((3, len(TERMS))), []
    for t in range(600):
        actions = _actions(fast.nvec_agent, n_agents, 3, rng, 0.8, NORTH)
        _, rew, done, infos = fast.step(actions)
        slow.step(actions)
        terms, weighted = fast.reward_terms(), fast.reward_terms(weighted=True)
        assert np.allclose(terms, slow.reward_terms(), atol=1e-9), t
        assert np.allclose(weighted.sum(axis=1), rew, rtol=1e-5, atol=1e-5), t  # the float32 team reward
        assert np.allclose(weighted, terms * fast._reward_weights)
        sums += terms
        for i in np.flatnonzero(done):
            m = infos[i]["episode_metrics"]
            assert sums[i, column["losses"]] == m["uav_losses"], (t, i)
            assert sums[i, column["recon"]] == m["located_radars"], (t, i)
            assert terms[i, column["success"]] == m["success"], (t, i)
            episodes.append(m)
            sums[i] = 0.0
    assert len(episodes) >= 4 and any(m["uav_losses"] > 0 for m in episodes)
    assert any(m["located_radars"] > 0 for m in episodes)
