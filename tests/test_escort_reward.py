"""The escort team reward (``envs/escort/reward.py``), recomputed from the env's state by hand.

Each step's reward is checked against the thesis' terms (eq. 3-13 and 3.2.3) evaluated here, independently of both
implementations of a step: nearest-radar distances from the true UAV and radar positions, losses from ``alive``,
new radars from ``ranked``, the safe flag and the covering radars' jam effect, weighed in plain Python.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from envs.escort import fast_step, parallel_env
from envs.escort.reward import TERMS, team_reward, weights
from envs.escort.scripted import ScriptedPolicy
from tests.test_escort_fast import ODD_WEIGHTS, _actions

needs_compiler = pytest.mark.skipif(fast_step.load_library() is None, reason="no C compiler: the compiled step is unavailable")
FAST = [False, pytest.param(True, marks=needs_compiler)]


def _nearest(env) -> np.ndarray:
    """Each UAV's distance to its nearest radar (km), from the positions."""
    gaps = env.uav_pos[None, :, :] - env.radar_pos[:, None, :]  # (r, n, 2)
    return np.sqrt((gaps**2).sum(axis=-1)).min(axis=0)


def _hand_reward(env, before: dict, success: bool) -> tuple[float, dict]:
    """The step's reward as the thesis writes it, from the state before (``before``) and after the step."""
    cfg, w = env.cfg, ODD_WEIGHTS
    near, alive = _nearest(env), np.asarray(env.alive, dtype=bool)
    dj = cfg.jam_range_km
    terms = {"closing_km": 0.0, "hold": 0.0}
    for j in range(env.n_agents):
        if not alive[j]:
            continue
        if cfg.closing_potential:  # the decrease of max(d, d_j), negative for a retreat
            terms["closing_km"] += max(before["near"][j], dj) - max(near[j], dj)
        elif near[j] > dj:
            terms["closing_km"] += max(before["near"][j] - near[j], 0.0)
        if near[j] <= dj:
            terms["hold"] += min(near[j] / (0.6 * dj), 1.0)
    terms["jam"] = float(sum(e for e, c in zip(env.jam_effect, env.covers) if c)) if env._any_jamming else 0.0
    terms["recon"] = int(np.count_nonzero(env.ranked)) - before["ranked"]
    terms["safe"] = int(env.point_safe)
    terms["losses"] = before["alive"] - int(np.count_nonzero(alive))
    terms["success"] = int(success)
    terms["blind"] = int(sum(pd < cfg.safe_pd for pd, c in zip(env.pd_point, env.covers) if c))
    # a covering radar sees the point unjammed (its nominal range reaches it), so only jamming blinds one, and the
    # point is safe exactly when every covering radar is blind (the others do not see it)
    assert terms["blind"] == 0 or env._any_jamming
    assert bool(terms["safe"]) == (terms["blind"] == int(np.count_nonzero(env.covers)))
    reward = (
        w["reward_closing"] * terms["closing_km"]
        + w["reward_hold"] * terms["hold"]
        + w["reward_jam"] * terms["jam"]
        + w["reward_recon"] * terms["recon"]
        + w["reward_safe"] * terms["safe"]
        - w["reward_loss"] * terms["losses"]
        + w["reward_success"] * terms["success"]
        + w["reward_blind"] * terms["blind"]
    )
    return reward, terms


def _run(env, act, seed: int, steps: int, one_episode: bool = False) -> dict[str, float]:
    """Step ``env`` with ``act(observations)`` and check every step's reward by hand; return the summed terms.

    :param one_episode: stop at the end of the first episode (else reset and go on for ``steps`` steps)
    """
    seen = dict.fromkeys(TERMS, 0.0)
    observations, _ = env.reset(seed=seed)
    for t in range(steps):
        if not env.agents:
            if one_episode:
                break
            observations, _ = env.reset()
        before = {
            "near": _nearest(env),
            "ranked": int(np.count_nonzero(env.ranked)),
            "alive": int(np.count_nonzero(env.alive)),
        }
        observations, rewards, terms, _, infos = env.step(act(observations))
        metrics = next(iter(infos.values())).get("episode_metrics", {})
        success = bool(metrics.get("success", 0)) and any(terms.values())
        expected, parts = _hand_reward(env, before, success)
        got = set(rewards.values())
        assert len(got) == 1, got  # one team reward
        (reward,) = got
        assert math.isclose(reward, expected, rel_tol=1e-9, abs_tol=1e-9), (seed, t, reward, expected, parts)
        # ``reward_terms()`` reports the same terms (the episode's last step too), and weighed they are the reward
        assert np.allclose(env.reward_terms(), [parts[name] for name in TERMS], rtol=1e-9, atol=1e-9), (seed, t)
        assert math.isclose(float(env.reward_terms(weighted=True).sum()), reward, rel_tol=1e-9, abs_tol=1e-9)
        for name, value in parts.items():
            seen[name] += abs(value)
    return seen


@pytest.mark.parametrize("fast", FAST)
@pytest.mark.parametrize("level,potential", [("full", False), ("jam3", False), ("recon", False), ("jam3", True)])
def test_random_steps_reward_every_term_as_written(level, potential, fast):
    """Random flights that lose UAVs (a large radar cross-section), jam and scout: every step's reward by hand."""
    env = parallel_env(fast=fast, level=level, max_cycles=150, uav_rcs_m2=5.0, closing_potential=potential, **ODD_WEIGHTS)
    rng = np.random.default_rng([7, len(level)])
    seen = dict.fromkeys(TERMS, 0.0)
    for seed in (3, 4):
        for name, value in _run(env, lambda obs: _actions(env, rng, 0.8), seed, 300).items():
            seen[name] += value
    assert seen["losses"] > 0 and seen["closing_km"] > 0 and seen["hold"] > 0
    assert (seen["jam"] > 0) == (level != "recon")
    if level != "jam3":  # jam3 knows its radars from the start: nothing to locate
        assert seen["recon"] > 0


@pytest.mark.parametrize("fast", FAST)
def test_scripted_episodes_reward_safety_and_success_as_written(fast):
    """The scripted policy makes the point safe and releases the bomber: the safe and success terms by hand."""
    env = parallel_env(fast=fast, **ODD_WEIGHTS)
    policy = ScriptedPolicy(env)
    seen = dict.fromkeys(TERMS, 0.0)
    for seed in (2000, 2001):
        policy.reset()
        for name, value in _run(env, policy, seed, env.max_cycles, one_episode=True).items():
            seen[name] += value
    assert seen["safe"] > 0 and seen["success"] >= 1 and seen["jam"] > 0 and seen["blind"] > seen["safe"]


def test_weights_follow_the_config_and_a_batch_adds_up_as_one_step():
    env = parallel_env(**ODD_WEIGHTS)
    w = weights(env.cfg)
    expected = [0.037, 0.0071, 0.023, 1.9, 0.11, -3.3, 7.7, 0.29]  # ODD_WEIGHTS in TERMS order, the loss negated
    assert TERMS == ("closing_km", "hold", "jam", "recon", "safe", "losses", "success", "blind")
    assert w.tolist() == expected
    rng = np.random.default_rng(0)
    batch = rng.uniform(0.0, 3.0, size=(5, len(TERMS)))
    sums = team_reward(batch, w)
    assert sums.shape == (5,)
    for row, total in zip(batch, sums):
        assert team_reward(row, w) == total  # bit for bit: the same additions in the same order
        assert total == pytest.approx(sum(x * v for x, v in zip(row, expected)), rel=1e-12)
    with pytest.raises(ValueError, match="8 reward terms"):
        team_reward(batch[:, :3], w)


def test_the_blind_term_is_off_by_default_and_leaves_the_thesis_reward_bit_for_bit():
    w = weights(parallel_env().cfg)
    assert w[TERMS.index("blind")] == 0.0 and TERMS[-1] == "blind"
    rng = np.random.default_rng(1)
    for row in rng.uniform(0.0, 5.0, size=(20, len(TERMS))):
        thesis = row[0] * w[0]
        for i in range(1, len(TERMS) - 1):  # the seven terms of the thesis' reward, in order
            thesis += row[i] * w[i]
        assert team_reward(row, w) == thesis


@pytest.mark.parametrize("fast", FAST)
@pytest.mark.parametrize("level", ["jam3", "full"])
def test_blinded_radar_metrics_by_hand(level, fast):
    """``covering_radars``, ``blinded_radars`` and ``max_blinded`` against a count over the steps' P_d at the point;
    a released bomber means every covering radar was blind at once."""
    env = parallel_env(fast=fast, level=level)
    policy = ScriptedPolicy(env)
    released = episodes = 0
    for seed in range(2000, 2016):  # jam3 releases only on layouts with 3 covering radars
        if released and episodes >= 3:
            break
        episodes += 1
        observations, _ = env.reset(seed=seed)
        policy.reset()
        counts, infos = [], {}
        while env.agents:
            observations, _, _, _, infos = env.step(policy(observations))
            counts.append(sum(1 for pd, c in zip(env.pd_point, env.covers) if c and pd < env.cfg.safe_pd))
        metrics = next(iter(infos.values()))["episode_metrics"]
        assert metrics["covering_radars"] == sum(bool(c) for c in env.covers) >= 3
        assert metrics["blinded_radars"] == pytest.approx(sum(counts) / len(counts), rel=1e-12)
        assert metrics["max_blinded"] == max(counts)
        if metrics["success"]:
            released += 1
            assert metrics["max_blinded"] == metrics["covering_radars"]
    assert released >= 1


@pytest.mark.parametrize("fast", FAST)
def test_flying_to_and_fro_farms_the_closing_reward_unless_it_is_a_potential(fast):
    """A swarm that flies 40 steps toward the radars and 40 back, again and again, beyond d_j: the thesis' closing
    term pays every approach; as a potential (``closing_potential``) the sum is the net approach, 0 after each loop."""
    totals = {}
    for potential in (False, True):
        env = parallel_env(fast=fast, level="jam3", jam_range_km=20.0, closing_potential=potential)
        env.reset(seed=5)
        start = env.uav_pos.copy()
        closing = []
        for _loop in range(3):
            for direction in (3, 2):  # north (toward the radars), then south, at the low speed
                for _ in range(40):
                    env.step({a: np.array([direction, 0, 2, 0, 0]) for a in env.agents})
                    closing.append(env.reward_terms()[TERMS.index("closing_km")])
        assert np.allclose(env.uav_pos, start, atol=1e-9)  # back where they started
        totals[potential] = float(np.sum(closing))
    # thesis form: 3 loops x 6 UAVs x at most 40 steps x 0.1 km of approach; potential: the net, zero
    assert 0.5 * 3 * 6 * 40 * 0.1 < totals[False] <= 3 * 6 * 40 * 0.1 + 1e-9
    assert totals[True] == pytest.approx(0.0, abs=1e-9)
