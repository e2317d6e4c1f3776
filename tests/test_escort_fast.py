"""EscortEnv's compiled step (envs/escort/fast_step.py): same trajectories as the numpy step, fallbacks, determinism."""

import copy
import pickle

import numpy as np
import pytest

from envs.escort import EscortEnv, fast_step, parallel_env
from envs.escort.reward import TERMS
from envs import native

needs_compiler = pytest.mark.skipif(fast_step.load_library() is None, reason="no C compiler: the compiled step is unavailable")

# State arrays compared exactly (integers, booleans, and floats whose arithmetic is exact: sums of table values).
EXACT = (
    "uav_pos heading alive jam_target jam_band jam_effective track_streak tracked warned captured_now captures "
    "_buf_uav _buf_used _buf_valid _buf_next _fix_count located band_known ranked rank_order _rank_lookup bomber_pos "
    "fire_reload"
).split()
# Float state compared to 1e-12 (libm functions and sums that numpy might order differently on other CPUs).
CLOSE = "scan_dir _scan_u jam_power jam_effect pd_point pd_bomber estimate coverage _fix_sum _buf_pos _buf_u _nearest".split()
SCALARS = "t point_safe safe_streak max_streak bomber_phase _all_alive _any_alive _any_jamming _reloading _at_edge".split()
# Reward weights unlike the defaults and unlike each other, so that a term wired to the wrong weight shows.
ODD_WEIGHTS = {
    "reward_closing": 0.037,
    "reward_hold": 0.0071,
    "reward_recon": 1.9,
    "reward_jam": 0.023,
    "reward_safe": 0.11,
    "reward_loss": 3.3,
    "reward_success": 7.7,
    "reward_blind": 0.29,
}
# Each UAV leans toward one flight direction (north at the radars; south and sideways to the map's edges).
LEAN = [2, 3, 3, 0, 3, 1]


def _actions(env, rng, lean=0.6):
    actions = {}
    for i, a in enumerate(env.agents):
        act = rng.integers(0, env.nvec)
        if rng.random() < lean:
            act[0] = LEAN[i % len(LEAN)]
        actions[a] = act
    return actions


def _assert_same_outputs(out_a, out_b, where):
    obs_a, rew_a, term_a, trunc_a, info_a = out_a
    obs_b, rew_b, term_b, trunc_b, info_b = out_b
    assert obs_a.keys() == obs_b.keys() and rew_a.keys() == rew_b.keys(), where
    for agent in obs_a:
        assert obs_b[agent].dtype == np.float32 and obs_b[agent].shape == obs_a[agent].shape
        if not np.array_equal(obs_b[agent], obs_a[agent]):  # float32: at most one float32 rounding apart
            np.testing.assert_allclose(obs_b[agent], obs_a[agent], rtol=1e-6, atol=1e-7, err_msg=f"{where} {agent}")
        assert rew_b[agent] == pytest.approx(rew_a[agent], rel=1e-12, abs=1e-12), (where, agent)
    assert term_a == term_b and trunc_a == trunc_b, where
    assert info_a.keys() == info_b.keys(), where
    for agent, info in info_a.items():
        other = info_b[agent]
        assert info.keys() == other.keys(), where
        assert all(part.dtype == np.int8 for part in other["action_mask"])
        assert np.array_equal(np.concatenate(other["action_mask"]), np.concatenate(info["action_mask"])), (where, agent)
        assert other["alive"] is info["alive"], where
        if "episode_metrics" in info:
            assert info["episode_metrics"].keys() == other["episode_metrics"].keys()
            for key, value in info["episode_metrics"].items():
                assert other["episode_metrics"][key] == pytest.approx(value, rel=1e-12, abs=1e-12), (where, key)


def _assert_same_reward_terms(ref, fast, where):
    """The step's reward terms (``envs/escort/reward.py``): the numpy step's and the ones C wrote (``SD_TERM_*``)."""
    terms_c = fast._fast.sd[fast_step.SD_TERMS]
    np.testing.assert_allclose(terms_c, ref._reward_terms, rtol=1e-12, atol=1e-12, err_msg=where)
    discrete = [TERMS.index(name) for name in ("recon", "safe", "losses", "success", "blind")]
    assert np.array_equal(terms_c[discrete], ref._reward_terms[discrete]), where


def _assert_same_state(env_a, env_b, where):
    for name in EXACT:
        a, b = getattr(env_a, name), getattr(env_b, name)
        if not (a.dtype == b.dtype and np.array_equal(a, b)):  # np.testing only to explain a failure (it is slow)
            assert a.dtype == b.dtype, (where, name)
            np.testing.assert_array_equal(b, a, err_msg=f"{where} {name}")
    for name in CLOSE:
        a, b = getattr(env_a, name), getattr(env_b, name)
        if not np.array_equal(a, b):
            np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-14, err_msg=f"{where} {name}")
    for name in SCALARS:
        assert getattr(env_b, name) == getattr(env_a, name), (where, name)
    assert dict(env_b._m) == pytest.approx(dict(env_a._m), rel=1e-12, abs=1e-12), where
    state_a, state_b = env_a.state(), env_b.state()
    if not np.array_equal(state_a, state_b):
        np.testing.assert_allclose(state_b, state_a, rtol=1e-6, atol=1e-7, err_msg=where)


def _compare(steps, seed, lean=0.6, **kwargs):
    """Step a numpy env and a compiled env side by side with the same random actions; return what happened."""
    ref, fast = parallel_env(fast=False, **kwargs), parallel_env(fast=True, **kwargs)
    assert not ref.fast and fast.fast
    rng = np.random.default_rng(seed)
    out_a, out_b = ref.reset(seed=seed), fast.reset(seed=seed)
    for agent in out_a[0]:
        np.testing.assert_array_equal(out_b[0][agent], out_a[0][agent])
    seen = {"episodes": 0, "losses": 0, "captures": 0, "ranked": 0, "edge": 0, "jamming": 0, "success": 0}
    for t in range(steps):
        if not ref.agents:
            assert not fast.agents
            out_a, out_b = ref.reset(), fast.reset()
            for agent in out_a[0]:
                np.testing.assert_array_equal(out_b[0][agent], out_a[0][agent])
            seen["episodes"] += 1
        actions = _actions(ref, rng, lean)
        out_a, out_b = ref.step(actions), fast.step(actions)
        where = f"{kwargs} seed {seed} step {t}"
        _assert_same_outputs(out_a, out_b, where)
        _assert_same_state(ref, fast, where)
        _assert_same_reward_terms(ref, fast, where)
        seen["captures"] += int(ref.captured_now.any())
        seen["edge"] += int(ref._at_edge)
        seen["jamming"] += int(ref._any_jamming)
        first = next(iter(out_a[4].values()))
        if "episode_metrics" in first:
            seen["losses"] += int(first["episode_metrics"]["uav_losses"])
            seen["ranked"] += int(first["episode_metrics"]["located_radars"])
            seen["success"] += int(first["episode_metrics"]["success"])
    return seen


CASES = [("full", 6), ("recon", 3), ("jam3", 1), ("jam6", 6), ("full", 1), ("jam3", 3)]


@needs_compiler
@pytest.mark.parametrize("variant", ["paper", "reduced"])
@pytest.mark.parametrize(("level", "n_agents"), CASES)
def test_compiled_step_matches_numpy(level, variant, n_agents):
    """Every output and every piece of state, step by step, over whole episodes (the default scenario)."""
    for seed in (0, 1):
        seen = _compare(900, seed, level=level, variant=variant, n_agents=n_agents, max_cycles=400)
        assert seen["episodes"] >= 2 and seen["edge"] > 0
        if level.startswith("jam") or (level == "full" and n_agents > 1):  # (one UAV that flies south finds nothing)
            assert seen["jamming"] > 0
        if level in ("full", "recon") and n_agents > 1:
            assert seen["captures"] > 0


@needs_compiler
@pytest.mark.parametrize(
    "kwargs",
    [
        {"level": "full", "n_agents": 6},
        {"level": "jam3", "n_agents": 6, "variant": "reduced"},
        {"level": "jam6", "n_agents": 3, "smooth_gain": True},
        {"level": "full", "n_agents": 12, "recon_buffer": 3, "smooth_gain": True},
    ],
)
def test_compiled_step_matches_numpy_with_losses(kwargs):
    """A scenario where blue sees and shoots UAVs from far away: deaths, dead UAVs' masks, whole teams lost."""
    seen = {"losses": 0, "episodes": 0}
    for seed in (0, 1):
        out = _compare(1500, seed, lean=0.8, uav_rcs_m2=5.0, track_confirm_looks=1, max_cycles=400, **kwargs)
        seen = {k: seen[k] + out[k] for k in seen}
    assert seen["losses"] >= 5 and seen["episodes"] >= 4


@needs_compiler
@pytest.mark.parametrize("weights", [{}, ODD_WEIGHTS], ids=["default-weights", "odd-weights"])
def test_compiled_step_matches_numpy_through_ranking_and_success(weights):
    """The scripted policy ranks radars, jams the covering ones and releases: the full path, both implementations."""
    from envs.escort import ScriptedPolicy

    for seed in (1000, 1001):
        ref, fast = parallel_env(fast=False, **weights), parallel_env(fast=True, **weights)
        policy = ScriptedPolicy(ref)
        out_a, out_b = ref.reset(seed=seed), fast.reset(seed=seed)
        obs = out_a[0]
        while ref.agents:
            actions = policy(obs)
            out_a, out_b = ref.step(actions), fast.step(actions)
            _assert_same_outputs(out_a, out_b, f"scripted seed {seed} step {ref.t}")
            _assert_same_state(ref, fast, f"scripted seed {seed} step {ref.t}")
            obs = out_a[0]
        assert fast.ranked.sum() >= 3
        assert next(iter(out_b[4].values()))["episode_metrics"] == next(iter(out_a[4].values()))["episode_metrics"]


@needs_compiler
def test_compiled_step_is_the_default_and_fast_false_uses_numpy(monkeypatch):
    assert parallel_env().fast and EscortEnv(fast=None).fast and EscortEnv(fast=True).fast
    env = parallel_env(fast=False)
    assert not env.fast

    def fail(*args, **kwargs):
        raise AssertionError("the compiled step ran")

    monkeypatch.setattr(fast_step.FastStep, "step", fail)
    env.reset(seed=0)
    env.step({a: np.zeros(len(env.nvec), dtype=np.int64) for a in env.agents})  # numpy: never calls FastStep
    with pytest.raises(AssertionError, match="compiled step ran"):
        fast = parallel_env()
        fast.reset(seed=0)
        fast.step({a: np.zeros(len(fast.nvec), dtype=np.int64) for a in fast.agents})


def test_without_a_compiler_fast_true_raises_and_default_falls_back(monkeypatch):
    monkeypatch.setattr(native, "compiler", lambda: None)
    monkeypatch.setattr(fast_step, "_LIBRARY", None)
    monkeypatch.setattr(fast_step, "_LOAD_TRIED", False)
    monkeypatch.setattr(fast_step, "_ERROR", "")
    with pytest.warns(RuntimeWarning, match="numpy step"):
        env = parallel_env()
    assert not env.fast
    with pytest.raises(RuntimeError, match=r"fast=True: the compiled step could not be built .*no C compiler"):
        parallel_env(fast=True)
    obs, _ = env.reset(seed=0)
    assert obs["uav_0"].shape == (env.obs_dim,)
    env.step({a: np.zeros(len(env.nvec), dtype=np.int64) for a in env.agents})
    assert not parallel_env(fast=False).fast


@needs_compiler
def test_compiled_outputs_are_fresh_arrays_and_state_is_live():
    env = parallel_env()
    obs, infos = env.reset(seed=2)
    rng = np.random.default_rng(2)
    first_obs, first_mask = obs["uav_0"].copy(), np.concatenate(infos["uav_0"]["action_mask"])
    pos = env.uav_pos
    obs2, *_ = env.step(_actions(env, rng))
    np.testing.assert_array_equal(obs["uav_0"], first_obs)  # earlier outputs are not overwritten
    np.testing.assert_array_equal(np.concatenate(infos["uav_0"]["action_mask"]), first_mask)
    assert not np.shares_memory(obs2["uav_0"], obs2["uav_1"])
    assert env.uav_pos is pos  # the state is updated in place
    env._m["blue_guided_fire"] += 2  # the counters are a live view of the kernel's
    assert env.episode_metrics()["blue_guided_fire"] == 2.0 and len(dict(env._m)) == 12


@needs_compiler
def test_compiled_env_survives_copy_and_pickle():
    env = parallel_env(fast=True)
    rng = np.random.default_rng(4)
    env.reset(seed=4)
    for _ in range(50):
        env.step(_actions(env, rng))
    clone, pickled = copy.deepcopy(env), pickle.loads(pickle.dumps(env))
    assert clone.fast and pickled.fast and clone.uav_pos is not env.uav_pos
    actions = [_actions(env, rng) for _ in range(100)]
    outs = [[e.step(a) for a in actions] for e in (env, clone, pickled)]
    for out_b, out_c, out_a in zip(outs[1], outs[2], outs[0]):
        _assert_same_outputs(out_a, out_b, "deepcopy")
        _assert_same_outputs(out_a, out_c, "pickle")
    for other in (clone, pickled):
        np.testing.assert_array_equal(other.uav_pos, env.uav_pos)
        np.testing.assert_array_equal(other.track_streak, env.track_streak)
        assert dict(other._m) == dict(env._m) and other.t == env.t == 150


@pytest.mark.parametrize("fast", [False, pytest.param(True, marks=needs_compiler)])
def test_state_of_a_copied_env_follows_the_copy(fast: bool):
    """``state()`` of a deep copy or an unpickled env reflects that env's own steps (its parts view its buffer)."""
    env = parallel_env(fast=fast)
    rng = np.random.default_rng(5)
    env.reset(seed=5)
    for _ in range(20):
        env.step(_actions(env, rng))
    for other in (copy.deepcopy(env), pickle.loads(pickle.dumps(env))):
        np.testing.assert_array_equal(other.state(), env.state())
        before = other.state()
        for _ in range(30):
            other.step(_actions(other, rng))
        after = other.state()
        assert not np.array_equal(after, before)  # the UAVs moved: the copy's state changed
        uav = after[: other.n_agents * (9 + other.cfg.n_radars)].reshape(other.n_agents, -1)
        np.testing.assert_allclose(uav[:, 0:2], (other.uav_pos / other._map_diag).astype(np.float32))


@needs_compiler
@pytest.mark.parametrize("variant", ["paper", "reduced"])
@pytest.mark.parametrize("level", ["full", "recon", "jam3", "jam6"])
def test_both_steps_give_the_same_reward(level, variant):
    """Both steps measure the reward terms (numpy: ``EscortEnv._step_numpy``; C: ``fast_step.c``, "metrics and the
    reward terms") and ``envs/escort/reward.py`` weighs them: equal terms (``_compare`` checks each step) and equal
    rewards with every weight odd, on every level and variant, from random seeds, with UAV losses."""
    seen = {"losses": 0, "jamming": 0, "captures": 0}
    for i, seed in enumerate(np.random.default_rng([12, len(level), len(variant)]).integers(0, 2**31, size=2)):
        potential = i == 1  # the closing term both ways
        out = _compare(400, int(seed), lean=0.8, level=level, variant=variant, max_cycles=200, uav_rcs_m2=5.0,
                       closing_potential=potential, **ODD_WEIGHTS)  # fmt: skip
        seen = {k: seen[k] + out[k] for k in seen}
    assert seen["losses"] > 0
    assert (seen["jamming"] > 0) == (level != "recon")
    if level in ("full", "recon"):
        assert seen["captures"] > 0
