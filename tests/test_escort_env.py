"""EscortEnv (envs/escort): PettingZoo API, spaces, masks, death masking, bad input, calibration, scripted policy."""

import gymnasium
import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

from envs.escort import EscortEnv, ScriptedPolicy, parallel_env, physics, run_episode

METRIC_KEYS = {
    "located_radars",
    "located_fraction",
    "recon_results",
    "scout_efficiency",
    "recon_cooperation",
    "blue_guided_fire",
    "jamming_efficiency",
    "jamming_cooperation",
    "access_time",
    "completion",
    "success",
    "uav_losses",
}


def _random_rollout(env, steps, seed, use_masks=True):
    """Random (masked) actions for ``steps`` steps, resetting as needed; yields every step's outputs."""
    rng = np.random.default_rng(seed)
    obs, infos = env.reset(seed=seed)
    for _ in range(steps):
        if not env.agents:
            obs, infos = env.reset()
        actions = {}
        for a in env.agents:
            if use_masks:
                parts = [np.asarray(p, dtype=bool) for p in infos[a]["action_mask"]]
                actions[a] = np.array([rng.choice(np.flatnonzero(p)) for p in parts])
            else:
                actions[a] = rng.integers(0, env.nvec)
        obs, rewards, terms, truncs, infos = env.step(actions)
        yield obs, rewards, terms, truncs, infos


def _hold(env):
    return {a: np.array([4, 0] + [0] * (len(env.nvec) - 2)) for a in env.agents}


# ------------------------------------------------------------------------------------------------
# PettingZoo API and spaces
# ------------------------------------------------------------------------------------------------


def test_parallel_api():
    parallel_api_test(parallel_env(), num_cycles=1000)


@pytest.mark.parametrize(
    "kwargs",
    [{"variant": "reduced"}, {"n_agents": 1}]
    + [{"level": level, "variant": variant} for level in ("recon", "jam3", "jam6") for variant in ("paper", "reduced")],
)
def test_parallel_api_other_configurations(kwargs):
    parallel_api_test(parallel_env(**kwargs), num_cycles=300)


@pytest.mark.parametrize("level", ["recon", "jam3", "jam6", "full"])
@pytest.mark.parametrize("variant", ["paper", "reduced"])
def test_masks_sample_valid_actions_in_every_level(level, variant):
    """Gymnasium's ``sample(mask=...)`` with the env's masks draws only actions the masks allow."""
    env = parallel_env(level=level, variant=variant)
    _, infos = env.reset(seed=1)
    for _ in range(40):
        actions = {}
        for a in env.agents:
            mask = infos[a]["action_mask"]
            action = env.action_space(a).sample(mask=mask)
            assert all(part[choice] == 1 for part, choice in zip(mask, action))
            actions[a] = action
        *_, infos = env.step(actions)
        if not env.agents:
            _, infos = env.reset()


def test_parallel_seed():
    parallel_seed_test(parallel_env, num_cycles=300)


def test_defaults_and_spaces():
    env = parallel_env()
    assert env.possible_agents == [f"uav_{i}" for i in range(6)]
    assert env.action_space("uav_0").nvec.tolist() == [5, 3, 3, 7, 4, 3]
    assert int(np.prod(env.action_space("uav_0").nvec)) == 3780
    space = env.observation_space("uav_3")
    assert space.shape == (101,) and space.dtype == np.float32 and space.low.min() == -1 and space.high.max() == 1
    assert env.state_space.shape == (202,)
    assert env.max_cycles == 1000
    # The spec's figures: the 10 m^2 bomber at ~128 km, a UAV at ~34 km; the low-observable bomber at ~60 km.
    cfg = env.cfg
    assert 58 < env.bomber_detection_range_km < 63 and 33 < env.uav_detection_range_km < 35
    big = parallel_env(bomber_rcs_m2=10.0).bomber_detection_range_km
    assert 125 < big < 131
    assert env.bomber_detection_range_km == pytest.approx(big * (cfg.bomber_rcs_m2 / 10.0) ** 0.25)


@pytest.mark.parametrize(
    ("level", "variant", "nvec"),
    [
        ("full", "paper", [5, 3, 3, 7, 4, 3]),
        ("full", "reduced", [5, 3, 3, 22]),
        ("recon", "reduced", [5, 3, 3]),
        ("recon", "paper", [5, 3, 3]),
        ("jam3", "reduced", [5, 3, 10]),
        ("jam6", "reduced", [5, 3, 19]),
        ("jam3", "paper", [5, 3, 3, 4, 3]),
        ("jam6", "paper", [5, 3, 6, 4, 3]),
    ],
)
def test_levels_and_variants(level, variant, nvec):
    env = parallel_env(level=level, variant=variant)
    assert env.action_space("uav_0").nvec.tolist() == nvec
    _, infos = env.reset(seed=3)
    assert [len(part) for part in infos["uav_0"]["action_mask"]] == nvec
    if level.startswith("jam"):
        k = int(level[3:])
        assert len(env.rank_order) == k and env.ranked.sum() == k
        assert np.all(env.covers[env.rank_order[: env.covers.sum()]])  # the known ones include every covering radar
    else:
        assert len(env.rank_order) == 0
    for _ in _random_rollout(env, 50, seed=3):
        pass


def test_reduced_sizes_match_the_thesis():
    sizes = {lvl: int(np.prod(parallel_env(level=lvl, variant="reduced").nvec)) for lvl in ("recon", "jam3", "jam6", "full")}
    assert sizes == {"recon": 45, "jam3": 150, "jam6": 285, "full": 990}


def test_any_number_of_agents():
    for n in (1, 2, 9):
        env = parallel_env(n_agents=n)
        assert len(env.possible_agents) == n
        for obs, *_ in _random_rollout(env, 30, seed=n):
            assert set(obs) == set(env.possible_agents)


def test_observations_and_state_inside_their_spaces_short_soak():
    env = parallel_env()
    steps = 0
    for obs, rewards, *_ in _random_rollout(env, 5000, seed=11, use_masks=False):
        for a, o in obs.items():
            assert o.dtype == np.float32 and env.observation_space(a).contains(o), (a, o)
        assert np.isfinite(list(rewards.values())).all()
        if steps % 50 == 0:
            state = env.state()
            assert state.dtype == np.float32 and env.state_space.contains(state)
        steps += 1
    assert steps == 5000


@pytest.mark.slow
def test_random_soak_100k_steps():
    for kwargs, seed in (({}, 0), ({"variant": "reduced"}, 1), ({"level": "jam3"}, 2), ({"level": "recon"}, 3)):
        env = parallel_env(**kwargs)
        for obs, rewards, *_ in _random_rollout(env, 25_000, seed=seed, use_masks=False):
            stacked = np.stack(list(obs.values()))
            assert np.isfinite(stacked).all() and stacked.min() >= -1.0 and stacked.max() <= 1.0
            assert np.isfinite(list(rewards.values())).all()
            assert env.state_space.contains(env.state())


# ------------------------------------------------------------------------------------------------
# Determinism, rewards, metrics
# ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("fast", [False, None], ids=["numpy", "default"])
def test_determinism_per_seed(fast):
    """Same seed, same layout and trajectory (numpy step and the default, compiled when a compiler exists)."""

    def trace(seed):
        env = parallel_env(fast=fast)
        out = []
        for obs, rewards, *_ in _random_rollout(env, 300, seed=seed):
            out.append((np.stack(list(obs.values())).copy(), rewards["uav_0"], env.state().copy()))
        return env.radar_pos.copy(), out

    layout_a, a = trace(5)
    layout_b, b = trace(5)
    layout_c, _ = trace(6)
    np.testing.assert_array_equal(layout_a, layout_b)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x[0], y[0])
        assert x[1] == y[1]
        np.testing.assert_array_equal(x[2], y[2])
    assert not np.allclose(layout_a, layout_c)


def _reference_state(env):
    """``state()`` computed from scratch (the layout of the module docstring), to pin the buffered one."""
    cfg, n, r, diag = env.cfg, env.n_agents, env.cfg.n_radars, env.map_diagonal_km
    uav = np.zeros((n, 9 + r))
    uav[:, 0:2] = env.uav_pos / diag
    scan = np.radians(env.scan_dir)
    uav[:, 2], uav[:, 3] = np.sin(scan), np.cos(scan)
    uav[:, 4], uav[:, 5] = env.alive, env.speed / max(cfg.uav_speeds_kms)
    uav[:, 6], uav[:, 7], uav[:, 8] = env.jam_power / max(cfg.jam_powers_w), env.tracked, env.warned
    uav[:, 9:] = env.jam_effective
    rad = np.zeros((r, 13))
    rad[:, 0:2] = env.radar_pos / diag
    rad[np.arange(r), 2 + env.radar_band] = 1.0
    rad[:, 5], rad[:, 6], rad[:, 7], rad[:, 8] = env.covers, env.located, env.band_known, env.ranked
    rad[:, 9] = np.minimum(env.captures / cfg.captures_for_band, 1.0)
    rad[:, 10], rad[:, 11] = env.jam_effect, env.pd_point
    rad[:, 12] = np.where(env.located, np.hypot(*(env.estimate - env.radar_pos).T) / diag, 0.0)
    fire = np.zeros((cfg.n_fire_units, 3))
    fire[:, 0:2] = env.fire_pos / diag
    fire[:, 2] = env.fire_reload / cfg.fire_reload_s
    bomber = np.zeros(8)
    bomber[0:2] = env.bomber_pos / diag
    bomber[2 + env.bomber_phase] = 1.0
    bomber[6], bomber[7] = env.point_safe, min(env.safe_streak / cfg.release_safe_time_s, 1.0)
    parts = [uav.ravel(), rad.ravel(), fire.ravel(), bomber, [min(env.t / env.max_cycles, 1.0)]]
    return np.concatenate(parts).astype(np.float32)


@pytest.mark.parametrize("kwargs", [{}, {"level": "jam3", "n_agents": 3}])
def test_buffered_state_and_fast_lookup_match_the_reference(kwargs):
    """The step's speed-ups (preallocated state buffer, errstate-free eq. 7 lookup) change no value."""
    env = parallel_env(**kwargs)
    rng = np.random.default_rng(3)
    env.reset(seed=3)
    for t in range(600):
        if not env.agents:
            env.reset(seed=t)
        np.testing.assert_array_equal(env.state(), _reference_state(env))
        env.step({a: rng.integers(0, env.nvec) for a in env.agents})
    s = np.geomspace(1e-5, 1e6, 500)
    np.testing.assert_array_equal(env._pd_positive(s), env.pd_from_sjr(s))


def test_team_reward_is_shared_and_metrics_at_the_end():
    env = parallel_env(max_cycles=120)
    last = None
    for _, rewards, terms, truncs, infos in _random_rollout(env, 120, seed=1):
        assert len(set(rewards.values())) == 1
        last = (terms, truncs, infos)
    terms, truncs, infos = last
    assert all(truncs.values()) and not any(terms.values())
    assert env.agents == []
    for a in env.possible_agents:
        metrics = infos[a]["episode_metrics"]
        assert METRIC_KEYS <= set(metrics)
        assert metrics["episode_length"] == 120
        assert 0 <= metrics["scout_efficiency"] <= 1 and 0 <= metrics["jamming_efficiency"] < 1
        assert metrics["completion"] == min(1.0, metrics["access_time"] / 10)
    with pytest.raises(RuntimeError, match="reset"):
        env.step({})


def test_reconnaissance_reward_and_ranking():
    # Scripted scouting: every newly located-and-band-known radar pays reward_recon once.
    env = parallel_env(reward_recon=1000.0)
    policy = ScriptedPolicy(env)
    obs, _ = env.reset(seed=2)
    big_steps = 0
    for _ in range(250):
        before = int(env.ranked.sum())
        obs, rewards, *_ = env.step(policy(obs))
        gained = int(env.ranked.sum()) - before
        assert (rewards["uav_0"] > 500) == (gained > 0)
        big_steps += gained > 0
    assert env.ranked.sum() >= 3 and big_steps >= 1
    # Ranking: by coverage of the release area, then by estimated distance to the point.
    cov = env.coverage[env.rank_order]
    dist = np.hypot(*(env.estimate[env.rank_order] - env.release_point).T)
    for i in range(len(cov) - 1):
        assert cov[i] > cov[i + 1] or (cov[i] == cov[i + 1] and dist[i] <= dist[i + 1])
    assert np.all(env.captures[env.ranked] >= 3)


# ------------------------------------------------------------------------------------------------
# Masks and death masking
# ------------------------------------------------------------------------------------------------


def _sub_masks(env, mask):
    assert isinstance(mask, tuple) and len(mask) == len(env.nvec)  # Gymnasium's MultiDiscrete form
    return [np.asarray(part, dtype=bool) for part in mask]


def test_masks_shape_and_never_empty():
    for variant in ("paper", "reduced"):
        env = parallel_env(variant=variant)
        _, infos = env.reset(seed=0)
        mask = infos["uav_0"]["action_mask"]
        assert all(part.dtype == np.int8 for part in mask) and [len(part) for part in mask] == env.nvec.tolist()
        jam = _sub_masks(env, mask)[3]
        # Nothing ranked yet: in "paper" only slot 1 (a no-op) stays valid, in "reduced" only "no jamming".
        assert jam.tolist() == [True] + [False] * (len(jam) - 1)
        for *_, infos in _random_rollout(env, 300, seed=0):
            for info in infos.values():
                assert all(p.any() for p in _sub_masks(env, info["action_mask"]))


def test_masked_slots_follow_the_ranking_and_do_nothing():
    env = parallel_env(level="jam3")
    _, infos = env.reset(seed=4)
    assert _sub_masks(env, infos["uav_0"]["action_mask"])[2].all()  # 3 known radars -> 3 valid slots
    env = parallel_env()
    _, infos = env.reset(seed=4)
    # Jamming slot 4 with nothing ranked has no effect, like every masked option.
    actions = {a: np.array([4, 0, 2, 4, 3, 0]) for a in env.agents}
    env.step(actions)
    assert not env.jam_effective.any() and env.jam_effect.max() == 0.0


def test_map_edge_masks_flight():
    env = parallel_env(map_half_size_km=121.0, start_distance_km=120.0)
    _, infos = env.reset(seed=0)
    for _ in range(5):
        _, _, _, _, infos = env.step({a: np.array([2, 2, 2, 0, 0, 0]) for a in env.agents})  # south, fast
    assert np.allclose(env.uav_pos[:, 1], -121.0)
    flight = _sub_masks(env, infos["uav_0"]["action_mask"])[0]
    assert flight.tolist() == [True, True, False, True, True]


def _dive(env, uav, radar_pos):
    """Fly ``uav`` straight (axis steps) at ``radar_pos``, fast, never jamming; the others hover."""
    actions = _hold(env)
    delta = radar_pos - env.uav_pos[uav]
    if abs(delta[0]) > abs(delta[1]):
        actions[f"uav_{uav}"] = np.array([0 if delta[0] > 0 else 1, 2, 2, 0, 0, 0])
    else:
        actions[f"uav_{uav}"] = np.array([3 if delta[1] > 0 else 2, 2, 2, 0, 0, 0])
    return actions


def test_calibration_d_diving_at_an_unjammed_radar_gets_shot():
    """(d): over many seeds a UAV diving at the nearest radar is tracked and shot before it gets there,
    soon after it enters a radar's detection range (that radar's, or one on the way)."""
    env = parallel_env()
    for seed in range(20):
        env.reset(seed=seed)
        target = env.radar_pos[np.argmin(np.hypot(*(env.radar_pos - env.uav_pos[0]).T))]
        first_inside = None
        while env.agents and env.alive[0]:
            d = float(np.hypot(*(env.uav_pos[0] - target)))
            assert d > 1.0, f"seed {seed}: the diving UAV reached the radar"
            nearest = float(np.hypot(*(env.radar_pos - env.uav_pos[0]).T).min())
            if first_inside is None and nearest < 1.5 * env.uav_detection_range_km:
                first_inside = env.t  # near some radar's unjammed detection range (Swerling I's tail reaches beyond)
            env.step(_dive(env, 0, target))
        assert not env.alive[0], f"seed {seed}: the diving UAV survived"
        assert first_inside is not None and env.t - first_inside < 150, (seed, env.t - first_inside)
        assert env._m["blue_guided_fire"] >= 1


def test_dead_uav_is_masked_and_has_no_effect():
    env = parallel_env()
    env.reset(seed=0)
    target = env.radar_pos[np.argmin(np.hypot(*(env.radar_pos - env.uav_pos[0]).T))]
    infos = None
    while env.alive[0]:
        _, rewards, _, _, infos = env.step(_dive(env, 0, target))
    assert "uav_0" in env.agents and len(env.agents) == 6
    assert infos["uav_0"]["alive"] is False and infos["uav_1"]["alive"] is True
    pos = env.uav_pos[0].copy()
    actions = {a: np.array([3, 2, 0, 0, 3, 0]) for a in env.agents}
    obs, rewards, _, _, infos = env.step(actions)
    assert np.all(obs["uav_0"] == 0.0) and obs["uav_1"][7] == 1.0  # zero observation, alive flag 0
    np.testing.assert_array_equal(env.uav_pos[0], pos)  # no effect
    assert not env.jam_effective[0].any() and env.jam_power[0] == 0
    assert len(set(rewards.values())) == 1
    for sub in _sub_masks(env, infos["uav_0"]["action_mask"]):
        assert sub.tolist() == [True] + [False] * (len(sub) - 1)
    assert env.state()[0 * (9 + 7) + 4] == 0.0  # alive flag in the state


# ------------------------------------------------------------------------------------------------
# Bad input
# ------------------------------------------------------------------------------------------------


def test_bad_actions_raise():
    env = parallel_env()
    env.reset(seed=0)
    good = {a: np.zeros(6, dtype=np.int64) for a in env.agents}
    with pytest.raises(ValueError, match="outside"):
        env.step({**good, "uav_2": np.array([5, 0, 0, 0, 0, 0])})
    with pytest.raises(ValueError, match="outside"):
        env.step({**good, "uav_2": np.array([0, 0, 0, 0, -1, 0])})
    with pytest.raises(ValueError, match="shape"):
        env.step({**good, "uav_2": np.array([0, 0, 0])})
    with pytest.raises(ValueError, match="shape"):
        env.step({**good, "uav_2": np.array([0, 0, 0, 0, 0, 0, 0])})
    with pytest.raises(ValueError, match="integers"):
        env.step({**good, "uav_2": np.array([0.5, 0, 0, 0, 0, 0])})
    with pytest.raises(KeyError, match="missing"):
        env.step({a: v for a, v in good.items() if a != "uav_5"})
    with pytest.raises(KeyError, match="unknown"):
        env.step({**good, "uav_9": np.zeros(6, dtype=np.int64)})
    assert env.t == 0  # nothing was stepped
    env.step({a: v.astype(np.float64) for a, v in good.items()})  # integral floats are fine
    assert env.t == 1


def test_bad_configuration_raises():
    with pytest.raises(ValueError, match="unknown level"):
        parallel_env(level="jam9")
    with pytest.raises(ValueError, match="unknown variant"):
        parallel_env(variant="thesis")
    with pytest.raises(TypeError, match="unknown scenario"):
        parallel_env(n_radar=7)
    with pytest.raises(ValueError, match="n_agents"):
        parallel_env(n_agents=0)
    with pytest.raises(ValueError, match="render_mode"):
        parallel_env(render_mode="ansi")
    with pytest.raises(ValueError, match="recon_probability"):
        parallel_env(recon_probability=0.0)
    with pytest.raises(ValueError, match="needs at least 6 radars"):
        parallel_env(level="jam6", n_radars=5, min_covering_radars=3, max_covering_radars=4)


def test_unsatisfiable_scenario_raises_after_bounded_retries():
    env = parallel_env(min_covering_radars=7, max_covering_radars=7, max_layout_tries=20)
    with pytest.raises(ValueError, match="no layout satisfies the scenario after 20 tries"):
        env.reset(seed=0)


# ------------------------------------------------------------------------------------------------
# Physics inside the env, calibration
# ------------------------------------------------------------------------------------------------


def test_env_pd_table_matches_eq7():
    env = parallel_env()
    rng = np.random.default_rng(0)
    s = physics.db_to_linear(rng.uniform(-35.0, 65.0, 2000))
    direct = physics.detection_probability(s, env.cfg.n_pulses, env._threshold, env.cfg.pfa)
    assert np.max(np.abs(env.pd_from_sjr(s) - direct)) < 1e-6


def test_spec_jamming_figures():
    """One 15 W spot jammer 30 km out shrinks the 10 m^2 bomber's range to ~8/15/24/34/48 km at 0/2/5/10/20 degrees."""
    env = parallel_env(bomber_rcs_m2=10.0)
    cfg = env.cfg
    got = []
    for theta in (0.0, 2.0, 5.0, 10.0, 20.0):
        gain = physics.antenna_gain(theta, cfg.radar_beamwidth_deg, env._g_t, cfg.sidelobe_k)
        jam = env._c_jam * 15.0 * gain / 30.0**2
        got.append(env.bomber_detection_range_km * (env._noise / (env._noise + jam)) ** 0.25)
    np.testing.assert_allclose(got, [8, 15, 24, 34, 48], rtol=0.08)


def test_calibration_a_radars_covering_the_release_point():
    """(a): 3-4 of the 7 radars cover the release point (independent eq. 7 evaluation), never fewer than 3."""
    env = parallel_env()
    cfg = env.cfg
    lam = cfg.wavelength_m
    counts = []
    for seed in range(200):
        env.reset(seed=seed)
        r_m = 1e3 * np.hypot(*(env.radar_pos - env.release_point).T)
        signal = physics.radar_signal_power(
            cfg.radar_peak_power_w,
            physics.db_to_linear(cfg.radar_gain_dbi),
            lam,
            cfg.bomber_rcs_m2,
            r_m,
            physics.db_to_linear(cfg.system_loss_db),
        )
        noise = physics.noise_power(cfg.radar_bandwidth_hz, physics.db_to_linear(cfg.noise_figure_db))
        y0 = physics.detection_threshold(cfg.pfa, cfg.n_pulses)
        pd = physics.detection_probability(signal / noise, cfg.n_pulses, y0, cfg.pfa)
        covering = int(np.sum(pd >= 0.5))
        assert covering == int(env.covers.sum())
        counts.append(covering)
        assert np.hypot(*(env.radar_pos[:, None] - env.start_positions[None]).transpose(2, 0, 1)).min() >= 45.0
    assert min(counts) >= 3 and max(counts) <= 4 and 3 in counts and 4 in counts


def _stack_at_point(env, band_shift, intensity=3):
    """Every UAV at the release point, jamming the covering radars (band shifted by ``band_shift``)."""
    env.uav_pos[:] = env.release_point  # test set-up: place the swarm
    covering = [s for s, r in enumerate(env.rank_order) if env.covers[r]]
    actions = {}
    for i, a in enumerate(env.agents):
        slot = covering[i % len(covering)]
        band = (int(env.radar_band[env.rank_order[slot]]) + band_shift) % 3
        actions[a] = np.array([4, 0, slot, intensity, band])
    return actions


def test_calibration_c_jamming_needs_the_right_band():
    """(c): with the swarm on every covering radar's line, only right-band jamming makes the point safe."""
    env = parallel_env(level="jam6")
    for seed in range(60):
        env.reset(seed=seed)
        env.step(_stack_at_point(env, 0))
        assert env.point_safe, f"seed {seed}: right-band main-lobe jamming left the point unsafe"
        for shift in (1, 2):
            env.reset(seed=seed)
            env.step(_stack_at_point(env, shift))
            assert not env.point_safe and env.jam_effect.max() == 0.0
        env.reset(seed=seed)
        env.step(_stack_at_point(env, 0, intensity=0))
        assert not env.point_safe


def _disabled_jamming(policy, mode):
    def act(obs):
        actions = policy(obs)
        for a in actions.values():
            if mode == "none":
                a[4] = 0
            else:
                a[5] = (a[5] + 1) % 3
        return actions

    return act


@pytest.mark.parametrize("mode", ["none", "wrong_band"])
def test_calibration_c_scripted_without_working_jamming_never_succeeds(mode):
    env = parallel_env(max_cycles=700)
    policy = ScriptedPolicy(env)
    for seed in (1000, 1001):
        assert run_episode(env, _disabled_jamming(policy, mode), seed)["success"] == 0.0


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["none", "wrong_band"])
def test_calibration_c_over_many_seeds(mode):
    env = parallel_env()
    policy = ScriptedPolicy(env)
    assert sum(run_episode(env, _disabled_jamming(policy, mode), seed)["success"] for seed in range(30)) == 0


# ------------------------------------------------------------------------------------------------
# Scripted policy
# ------------------------------------------------------------------------------------------------


def test_scripted_policy_is_observation_only_and_succeeds():
    env = parallel_env()
    policy = ScriptedPolicy(env)
    results = [run_episode(env, policy, seed) for seed in range(2000, 2005)]
    assert sum(r["success"] for r in results) >= 2  # >= 30% (the full rate is in docs/results/escort_env.md)
    assert all(METRIC_KEYS <= set(r) for r in results)


@pytest.mark.slow
def test_scripted_success_rate_over_50_seeds():
    env = parallel_env()
    policy = ScriptedPolicy(env)
    rate = np.mean([run_episode(env, policy, seed)["success"] for seed in range(3000, 3050)])
    assert rate >= 0.3


def test_scripted_in_other_levels_and_variants():
    for kwargs in ({"variant": "reduced"}, {"level": "jam6"}, {"level": "recon"}):
        env = parallel_env(max_cycles=300, **kwargs)
        metrics = run_episode(env, ScriptedPolicy(env), 7)
        assert METRIC_KEYS <= set(metrics)


# ------------------------------------------------------------------------------------------------
# Rendering and the team view
# ------------------------------------------------------------------------------------------------


def test_render_rgb_array():
    env = parallel_env(render_mode="rgb_array")
    obs, _ = env.reset(seed=0)
    policy = ScriptedPolicy(env)
    for _ in range(200):
        obs, *_ = env.step(policy(obs))
    image = env.render()
    assert image.dtype == np.uint8 and image.ndim == 3 and image.shape[2] == 3 and image.std() > 0
    env.close()
    with pytest.warns(UserWarning, match="render_mode"):
        assert parallel_env().render() is None


def test_a_frame_depends_only_on_the_state_drawn():
    """The same episode drawn twice on one env gives the same frames (the layout does not drift)."""
    env = parallel_env(render_mode="rgb_array")
    recordings = []
    for _ in range(2):
        obs, _ = env.reset(seed=3)
        policy = ScriptedPolicy(env)
        frames = [env.render()]
        for _ in range(3):
            obs, *_ = env.step(policy(obs))
            frames.append(env.render())
        recordings.append(frames)
    env.close()
    assert all(np.array_equal(a, b) for a, b in zip(*recordings))


@pytest.mark.filterwarnings("ignore:.*non-interactive:UserWarning")
def test_render_human_draws_every_step_and_closes(monkeypatch):
    """``render_mode="human"``: every step redraws the window's figure (here on the headless Agg backend)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pauses = []
    monkeypatch.setattr(plt, "pause", lambda interval: pauses.append(interval))
    env = parallel_env(render_mode="human")
    obs, _ = env.reset(seed=0)
    policy = ScriptedPolicy(env)
    for _ in range(3):
        obs, *_ = env.step(policy(obs))
    assert len(pauses) == 3 and pauses[0] == pytest.approx(1.0 / env.metadata["render_fps"])  # one redraw per step
    figure = env._renderer.fig
    assert figure.axes[0].get_title().startswith("t = 3 s")  # the last frame shows the current step
    assert env.render() is None  # human mode shows, it returns nothing
    assert plt.fignum_exists(figure.number)
    env.close()
    assert not plt.fignum_exists(figure.number) and env._renderer is None


def test_gymnasium_team_view_passes_check_env():
    import envs  # noqa: F401 - registers the ids
    from gymnasium.utils.env_checker import check_env

    env = gymnasium.make("EscortEnv-v0")
    check_env(env.unwrapped)
    obs, info = env.reset(seed=0)
    assert obs.shape == (6, 101)
    assert info["action_masks"].shape == (6 * 25,)
    *_, info = env.step(env.action_space.sample())
    assert "state" in info and info["state"].shape == (202,)
    reduced = gymnasium.make("EscortEnv-v0", variant="reduced", level="jam3")
    assert reduced.action_space.nvec.tolist() == [5, 3, 10] * 6


def test_env_class_is_exported():
    assert isinstance(parallel_env(), EscortEnv)


def test_ma2dbt_learns_on_the_escort_env_tiny_budget():
    from sb3_ma2dbt import MA2DBT

    model = MA2DBT(
        "EscortEnv-v0", baseline="counterfactual", n_steps=16, batch_size=16, n_epochs=1, seed=0, policy_kwargs={"d_model": 32}
    )
    assert model.policy.n_tokens == 36 and model.state_source == "state"
    model.learn(32)
    env = gymnasium.make("EscortEnv-v0")
    obs, _ = env.reset(seed=0)
    action, _ = model.predict(obs, action_masks=env.unwrapped.action_masks())
    assert env.action_space.contains(action)
    masks = env.unwrapped.action_masks()
    offsets = np.concatenate([[0], np.cumsum(env.action_space.nvec)[:-1]])
    assert masks[offsets + action].all()  # a masked (no-op) jam slot is never chosen
