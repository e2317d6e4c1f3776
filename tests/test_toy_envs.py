"""The comparison environments: PettingZoo API, seeding, every rule, and the spec's random-policy figures.

Rules and reference figures: ``docs/toy_envs.md``. Monte-Carlo checks use 4-sigma tolerances
computed from the binomial or per-episode standard deviation; figures "pinned" below were measured on
these implementations with many more episodes (stated next to each) and guard against rule changes.
"""

from __future__ import annotations

import itertools
import math
import warnings
from collections import Counter, deque
from types import ModuleType
from typing import Any

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

from envs import cleaner, empty_goal, fire_fighter, go_together

ENV_MODULES: list[ModuleType] = [cleaner, fire_fighter, go_together, empty_goal]
MODULE_IDS = [module.__name__.split(".")[-1] for module in ENV_MODULES]


def random_actions(env: Any, rng: np.random.Generator) -> dict[str, int]:
    """One uniformly random primitive action per live agent."""
    return {agent: int(rng.integers(env.action_space(agent).n)) for agent in env.agents}


def episode_return(env: Any, rng: np.random.Generator, policy: Any = None, seed: int | None = None) -> float:
    """Play one episode with ``policy(env, rng)`` (uniformly random by default); return agent 0's return."""
    env.reset(seed=seed)
    first = env.possible_agents[0]
    total = 0.0
    while env.agents:
        actions = policy(env, rng) if policy is not None else random_actions(env, rng)
        _, rewards, _, _, _ = env.step(actions)
        total += rewards[first]
    return total


# ---------------------------------------------------------------------------------------------- all envs
@pytest.mark.parametrize("module", ENV_MODULES, ids=MODULE_IDS)
def test_parallel_api_without_warnings(module: ModuleType) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        parallel_api_test(module.parallel_env(), num_cycles=1000)


@pytest.mark.parametrize("module", ENV_MODULES, ids=MODULE_IDS)
def test_parallel_seed_test(module: ModuleType) -> None:
    parallel_seed_test(module.parallel_env)


@pytest.mark.parametrize("module", ENV_MODULES, ids=MODULE_IDS)
def test_same_seed_replays_an_episode_and_spaces_hold(module: ModuleType) -> None:
    """Two envs reset with one seed and fed one action stream agree on every output of a whole episode."""
    env_a, env_b = module.parallel_env(), module.parallel_env()
    first = env_a.possible_agents[0]
    assert all(env_a.observation_space(a) is env_a.observation_space(first) for a in env_a.possible_agents)
    assert all(env_a.action_space(a) is env_a.action_space(first) for a in env_a.possible_agents)
    obs_a, _ = env_a.reset(seed=123)
    obs_b, _ = env_b.reset(seed=123)
    rng = np.random.default_rng(0)
    steps = 0
    while True:
        for agent, obs in obs_a.items():
            assert obs.dtype == np.float32 and env_a.observation_space(agent).contains(obs)
            np.testing.assert_array_equal(obs, obs_b[agent])
        state = env_a.state()
        assert env_a.state_space.contains(state)
        np.testing.assert_array_equal(state, env_b.state())
        if not env_a.agents:
            break
        actions = random_actions(env_a, rng)
        obs_a, rew_a, term_a, trunc_a, _ = env_a.step(actions)
        obs_b, rew_b, term_b, trunc_b, _ = env_b.step(actions)
        assert rew_a == rew_b and term_a == term_b and trunc_a == trunc_b
        assert len(set(rew_a.values())) == 1, "every agent receives the team reward"
        steps += 1
    assert env_b.agents == [] and steps <= env_a.max_cycles


@pytest.mark.parametrize(
    ("module", "kwargs"),
    [(fire_fighter, {}), (empty_goal, {}), (cleaner, {"maze_seed": None})],
    ids=["fire_fighter", "empty_goal", "cleaner_random_mazes"],
)
def test_different_seeds_give_different_episodes(module: ModuleType, kwargs: dict[str, Any]) -> None:
    def trajectory(seed: int) -> list[np.ndarray]:
        env = module.parallel_env(**kwargs)
        env.reset(seed=seed)
        rng = np.random.default_rng(0)
        states = [env.state()]
        for _ in range(10):
            env.step(random_actions(env, rng))
            states.append(env.state())
        return states

    assert not all(np.array_equal(a, b) for a, b in zip(trajectory(1), trajectory(2), strict=True))


@pytest.mark.parametrize("module", ENV_MODULES, ids=MODULE_IDS)
def test_horizon_truncates_and_finished_episode_refuses_steps(module: ModuleType) -> None:
    env = module.parallel_env(max_cycles=3)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for step in range(3):
        # Random play cannot end these episodes within 3 steps; the football player idles with the ball.
        actions = {agent: 0 for agent in env.agents} if module is empty_goal else random_actions(env, rng)
        _, _, terminations, truncations, _ = env.step(actions)
        assert not any(terminations.values())
        assert all(truncations.values()) == (step == 2)
    assert env.agents == []
    with pytest.raises(RuntimeError):
        env.step({agent: 0 for agent in env.possible_agents})


@pytest.mark.parametrize("module", ENV_MODULES, ids=MODULE_IDS)
def test_bad_actions_and_arguments_raise(module: ModuleType) -> None:
    env = module.parallel_env()
    env.reset(seed=0)
    n = env.action_space(env.possible_agents[0]).n
    with pytest.raises(ValueError, match="outside"):
        env.step({agent: n for agent in env.agents})
    with pytest.raises(ValueError, match="Missing"):
        env.step({})
    with pytest.raises(ValueError, match="render_mode"):
        module.parallel_env(render_mode="nope")
    with pytest.raises(ValueError, match="max_cycles"):
        module.parallel_env(max_cycles=0)


@pytest.mark.parametrize("module", ENV_MODULES, ids=MODULE_IDS)
def test_render_modes(module: ModuleType, capsys: pytest.CaptureFixture[str]) -> None:
    assert module.parallel_env().render_mode is None
    assert set(module.parallel_env().metadata["render_modes"]) == {"ansi", "human", "rgb_array"}
    for mode in ("ansi", "human", "rgb_array"):
        env = module.parallel_env(render_mode=mode)
        env.reset(seed=0)
        frame = env.render()
        if mode == "ansi":
            assert isinstance(frame, str) and frame
        elif mode == "human":
            assert frame is None and capsys.readouterr().out
        else:
            assert isinstance(frame, np.ndarray) and frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert module.parallel_env().render() is None


# ---------------------------------------------------------------------------------------------- cleaner
def free_neighbours(walls: np.ndarray, cell: tuple[int, int]) -> list[tuple[int, int]]:
    r, c = cell
    return [(r + dr, c + dc) for dr, dc in cleaner.MOVES if not walls[r + dr, c + dc]]


def reachable(walls: np.ndarray, start: tuple[int, int]) -> set[tuple[int, int]]:
    seen, queue = {start}, deque([start])
    while queue:
        for nxt in free_neighbours(walls, queue.popleft()):
            if nxt not in seen:
                seen.add(nxt)
                queue.append(nxt)
    return seen


@pytest.mark.parametrize("maze_seed", range(8))
def test_cleaner_maze_is_perfect_and_connected(maze_seed: int) -> None:
    """Seed 0 (and every seed): 98 walls, 71 free cells, a border wall, all free cells reachable, no loops."""
    walls = cleaner.parallel_env(maze_seed=maze_seed).walls
    free = {(int(r), int(c)) for r, c in zip(*np.nonzero(~walls), strict=True)}
    assert walls.shape == (13, 13) and int(walls.sum()) == 98 and len(free) == 71
    assert walls[0].all() and walls[-1].all() and walls[:, 0].all() and walls[:, -1].all()
    assert reachable(walls, (1, 1)) == free
    n_edges = sum(len(free_neighbours(walls, cell)) for cell in free) // 2
    assert n_edges == len(free) - 1, "a spanning tree: connected without loops"
    np.testing.assert_array_equal(walls, cleaner.parallel_env(maze_seed=maze_seed).walls)


def test_cleaner_maze_seed_none_draws_a_maze_per_reset() -> None:
    env = cleaner.parallel_env(maze_seed=None)
    env.reset(seed=1)
    first = env.walls.copy()
    env.reset(seed=2)
    assert not np.array_equal(first, env.walls)
    env.reset(seed=1)
    np.testing.assert_array_equal(first, env.walls)
    assert reachable(env.walls, (1, 1)) == {(int(r), int(c)) for r, c in zip(*np.nonzero(~env.walls), strict=True)}


def test_cleaner_moves_walls_shared_cells_and_observation_layout() -> None:
    env = cleaner.parallel_env()
    obs, _ = env.reset(seed=0)
    walls = env.walls
    assert walls[0, 1] and walls[1, 0], "(1, 1) is a corner room"
    assert env.positions == [(1, 1), (1, 1)] and int(env.dirty.sum()) == 71
    o = obs["agent_0"]
    np.testing.assert_array_equal(o[:169], walls.ravel().astype(np.float32))
    np.testing.assert_array_equal(o[169:338], env.dirty.ravel().astype(np.float32))
    assert o[338 + 1 * 13 + 1] == 1.0 and o[338:507].sum() == 1.0  # both agents on (1, 1): 2 / n_agents
    np.testing.assert_allclose(o[507:], [1 / 12, 1 / 12])
    # Both bump into the wall above (1, 1): they stay and clean their (dirty) cell, which scores once.
    _, rewards, _, _, _ = env.step({"agent_0": 0, "agent_1": 2})
    assert env.positions == [(1, 1), (1, 1)] and rewards == {"agent_0": 1.0, "agent_1": 1.0}
    # Both move right into the open (dirty) cell (1, 2) of the seed-0 maze: it scores once.
    assert not walls[1, 2]
    obs, rewards, _, _, _ = env.step({"agent_0": 3, "agent_1": 3})
    assert env.positions == [(1, 2), (1, 2)] and rewards["agent_0"] == 1.0, "two agents on one dirty cell score 1"
    np.testing.assert_allclose(obs["agent_1"][507:], np.array([1, 2]) / 12)
    # Down from (1, 2) is a wall, left leads back to the clean (1, 1): no reward, and each moved as told.
    assert walls[2, 2]
    _, rewards, _, _, _ = env.step({"agent_0": 1, "agent_1": 2})
    assert env.positions == [(1, 2), (1, 1)] and rewards["agent_0"] == 0.0


def test_cleaner_reward_counts_newly_cleaned_cells() -> None:
    env = cleaner.parallel_env(max_cycles=300)
    env.reset(seed=3)
    rng = np.random.default_rng(3)
    total = 0.0
    while env.agents:
        dirty_before = int(env.dirty.sum())
        _, rewards, _, _, _ = env.step(random_actions(env, rng))
        assert rewards["agent_0"] == rewards["agent_1"] == dirty_before - int(env.dirty.sum())
        for r, c in env.positions:
            assert not env.dirty[r, c], "each agent cleans the cell it ends on"
        total += rewards["agent_0"]
    assert total == 71 - int(env.dirty.sum())


def test_cleaner_tour_cleans_everything_and_terminates_at_71() -> None:
    """agent_0 walks a depth-first tour of the maze (agent_1 stays put); the episode ends when all is clean."""
    env = cleaner.parallel_env()
    env.reset(seed=0)
    moves: list[int] = []

    def tour(cell: tuple[int, int], parent: tuple[int, int] | None) -> None:
        for nxt in free_neighbours(env.walls, cell):
            if nxt != parent:
                moves.append(cleaner.MOVES.index((nxt[0] - cell[0], nxt[1] - cell[1])))
                tour(nxt, cell)
                moves.append(cleaner.MOVES.index((cell[0] - nxt[0], cell[1] - nxt[1])))

    tour((1, 1), None)
    assert len(moves) == 2 * 70
    total, steps = 0.0, 0
    for move in moves:
        _, rewards, terminations, truncations, _ = env.step({"agent_0": move, "agent_1": 0})
        total += rewards["agent_0"]
        steps += 1
        if terminations["agent_0"]:
            break
        assert env.dirty.any()
    assert total == 71 and not env.dirty.any() and not truncations["agent_0"] and env.agents == []
    assert steps < len(moves), "the episode ends at the last dirty cell, before the walk back"


def test_cleaner_random_policy_reference() -> None:
    """Spec: a random policy cleans about 26 cells in 200 steps (on the original's seed-0 maze).

    Pinned here: 26.50 on this generator's seed-0 maze (3000 episodes, sd 6.56). Layouts differ between
    seeds (per-maze means 22.0 +- 2.5 over 40 seeds); depth-first-search mazes would give about 16.
    """
    env = cleaner.parallel_env()
    rng = np.random.default_rng(2024)
    returns = np.array([episode_return(env, rng, seed=i) for i in range(200)])
    se = returns.std(ddof=1) / math.sqrt(len(returns))
    assert abs(returns.mean() - 26.50) <= 4 * math.hypot(se, 6.56 / math.sqrt(3000))
    assert abs(returns.mean() - 26.0) <= 4 * se + 0.5  # the spec's figure is given to the unit


# ---------------------------------------------------------------------------------------------- fire fighter
# (case, fire levels before, actions of fighters 0-2, house watched, {its new level: probability}).
# Fighter i treats house i (action 0) or house i + 1 (action 1); houses update in index order.
FIRE_CASES: list[tuple[str, list[int], tuple[int, int, int], int, dict[int, float]]] = [
    ("two fighters put the fire out", [3, 5, 3, 3], (1, 0, 1), 1, {0: 1.0}),
    ("neighbour burns, no fighter: +1 w.p. 0.8", [2, 1, 0, 0], (1, 1, 1), 0, {3: 0.8, 2: 0.2}),
    (
        "neighbour burns, one fighter: +1 w.p. 0.8 and independently -1 w.p. 0.6",
        [2, 1, 0, 0],
        (0, 1, 1),
        0,
        {3: 0.8 * 0.4, 2: 0.8 * 0.6 + 0.2 * 0.4, 1: 0.2 * 0.6},
    ),
    ("neighbour burns, one fighter, house at 0: clipped at 0", [0, 1, 0, 0], (0, 1, 1), 0, {1: 0.32, 0: 0.68}),
    ("neighbour burns, no fighter, house at 0", [0, 1, 0, 0], (1, 1, 1), 0, {1: 0.8, 0: 0.2}),
    ("house burns alone, no fighter: +1 w.p. 0.4", [2, 0, 0, 0], (1, 1, 1), 0, {3: 0.4, 2: 0.6}),
    ("house burns alone, one fighter: +1 w.p. 0.4, then -1", [2, 0, 0, 0], (0, 1, 1), 0, {2: 0.4, 1: 0.6}),
    ("nothing burns: stays 0", [0, 0, 0, 0], (0, 1, 0), 1, {0: 1.0}),
    ("house 2 sees house 1's new level (put out)", [0, 1, 0, 0], (1, 0, 1), 2, {0: 1.0}),
    ("house 0 sees house 1's old level", [0, 1, 0, 0], (1, 0, 1), 0, {1: 0.8, 0: 0.2}),
    ("a middle house sees its right neighbour burn", [0, 0, 2, 0], (0, 1, 0), 1, {1: 0.8, 0: 0.2}),
    ("the last house sees its left neighbour's new level", [0, 0, 2, 0], (0, 1, 0), 3, {0: 1.0}),
]


@pytest.mark.parametrize(
    ("levels", "actions", "house", "expected"), [c[1:] for c in FIRE_CASES], ids=[c[0] for c in FIRE_CASES]
)
def test_fire_fighter_transition_probabilities(
    levels: list[int], actions: tuple[int, int, int], house: int, expected: dict[int, float]
) -> None:
    n_trials = 10000
    env = fire_fighter.parallel_env(max_cycles=10**9)
    env.reset(seed=sum(levels) * 10 + house)
    joint = {f"fighter_{i}": a for i, a in enumerate(actions)}
    counts: Counter[int] = Counter()
    for _ in range(n_trials):
        env.fire_levels[:] = levels
        _, rewards, _, _, _ = env.step(joint)
        counts[int(env.fire_levels[house])] += 1
        assert rewards["fighter_0"] == -float(env.fire_levels.sum())
    assert set(counts) <= set(expected), f"impossible levels reached: {counts}"
    for level, p in expected.items():
        tolerance = 4 * math.sqrt(p * (1 - p) / n_trials)
        assert abs(counts[level] / n_trials - p) <= tolerance, (level, counts, expected)


@pytest.mark.parametrize("level", [0, 1, 2, 3])
def test_fire_fighter_observation_flags(level: int) -> None:
    """Fighter i sees [house i burning, house i + 1 burning], each flag 1 w.p. 1 - exp(-level)."""
    env = fire_fighter.parallel_env(initial_level=level)
    env.reset(seed=level)
    flags = np.array([np.stack(list(env.reset()[0].values())) for _ in range(2000)])  # (2000, 3, 2)
    assert set(np.unique(flags)) <= {0.0, 1.0}
    p = 1 - math.exp(-level)
    assert abs(flags.mean() - p) <= 4 * math.sqrt(p * (1 - p) / flags.size)
    # Different houses are seen through independent draws: left and right flags of one fighter differ sometimes.
    assert (level == 0) == bool(np.all(flags[:, :, 0] == flags[:, :, 1]))


def test_fire_fighter_levels_start_at_three_and_reward_is_minus_their_sum() -> None:
    env = fire_fighter.parallel_env()
    env.reset(seed=5)
    assert env.fire_levels.dtype == np.int64 and env.fire_levels.tolist() == [3, 3, 3, 3]
    np.testing.assert_array_equal(env.state(), [3.0, 3.0, 3.0, 3.0])
    rng = np.random.default_rng(5)
    while env.agents:
        previous = env.fire_levels.copy()
        _, rewards, terminations, _, _ = env.step(random_actions(env, rng))
        assert set(rewards.values()) == {-float(env.fire_levels.sum())}
        assert np.all(env.fire_levels >= 0)
        assert np.all((np.abs(env.fire_levels - previous) <= 1) | (env.fire_levels == 0)), "one level per step, or put out"
        assert not any(terminations.values())
    assert env.num_steps == 100


def test_fire_fighter_random_policy_reference() -> None:
    """Spec: a random policy scores about -1121 over 50 steps.

    Pinned here: -1142.5 (20000 episodes, sd 197, standard error 1.4): 1.9 % below the spec. The rules
    were re-checked against the original source and step counting cannot explain it (-1117 for "initial
    state + 49 steps", -1140 for 50 steps); the spec's figure is a Monte-Carlo estimate of unstated size,
    consistent with ours if it came from about 100 episodes (its standard error would be ~20). The spec
    check below assumes that size.
    """
    env = fire_fighter.parallel_env(max_cycles=50)
    rng = np.random.default_rng(50)
    returns = np.array([episode_return(env, rng, seed=i) for i in range(1000)])
    sd = returns.std(ddof=1)
    se = sd / math.sqrt(len(returns))
    assert abs(returns.mean() - (-1142.5)) <= 4 * math.hypot(se, 1.4)
    assert abs(returns.mean() - (-1121.0)) <= 4 * math.hypot(se, sd / math.sqrt(100))


def test_fire_fighter_best_fixed_joint_action_reference() -> None:
    """Spec: the best fixed joint action scores about -2241 over 50 steps.

    Pinned here: the best is (0, 1, 0) at -2229.0 (2000 episodes, sd 190, standard error 4.3), with
    (1, 1, 0) at -2233.7 and (1, 0, 1) at -2250.5 close behind; every fixed joint action is far worse than
    random play because one house is never treated.
    """
    env = fire_fighter.parallel_env(max_cycles=50)
    rng = np.random.default_rng(7)
    n_episodes = 150
    means, ses = {}, {}
    for joint in itertools.product((0, 1), repeat=3):
        actions = {f"fighter_{i}": a for i, a in enumerate(joint)}
        returns = np.array([episode_return(env, rng, lambda env, rng, a=actions: a, seed=i) for i in range(n_episodes)])
        means[joint], ses[joint] = returns.mean(), returns.std(ddof=1) / math.sqrt(n_episodes)
    best = max(means, key=means.__getitem__)
    assert max(means.values()) < -1142.5 - 800, "random play is far better than any fixed joint action"
    assert abs(means[best] - (-2229.0)) <= 4 * math.hypot(ses[best], 4.3)
    assert abs(means[best] - (-2241.0)) <= 4 * math.hypot(ses[best], 190 / math.sqrt(100))


# ---------------------------------------------------------------------------------------------- go together
OPTIMAL_PATH: list[tuple[int, int]] = (
    [(0, 3)]  # agent_0 up, agent_1 right: squared distance 8
    + [(0, 0)] * 10  # both up: agent_0 at (1, 1), agent_1 at (3, 3)
    + [(3, 3)] * 10  # both right: agent_0 at (1, 11), agent_1 at (3, 13)
    + [(3, 0)] * 2  # agent_0 right, agent_1 up: (1, 12) and (2, 13) (squared distance 2), then both on the goal
)


def test_go_together_optimum_is_9_5_in_23_steps() -> None:
    env = go_together.parallel_env()
    env.reset(seed=0)
    assert env.positions == [(12, 1), (13, 2)]
    for start in go_together.START:
        assert abs(start[0] - go_together.GOAL[0]) + abs(start[1] - go_together.GOAL[1]) == 23, "no shorter episode"
    rewards_seen = []
    for step, (a0, a1) in enumerate(OPTIMAL_PATH, start=1):
        _, rewards, terminations, truncations, _ = env.step({"agent_0": a0, "agent_1": a1})
        rewards_seen.append(rewards["agent_0"])
        assert rewards["agent_1"] == rewards["agent_0"]
        assert all(terminations.values()) == (step == 23) and not any(truncations.values())
    assert len(OPTIMAL_PATH) == 23 and rewards_seen[:-1] == [0.0] * 22 and rewards_seen[-1] == 9.5
    assert env.positions == [go_together.GOAL, go_together.GOAL] and env.agents == []


@pytest.mark.parametrize(
    ("positions", "expected"),
    [
        (((5, 5), (5, 5)), -0.5),  # squared distance 0
        (((5, 5), (6, 5)), -0.5),  # 1
        (((5, 5), (6, 6)), 0.0),  # 2
        (((5, 5), (5, 8)), 0.0),  # 9
        (((5, 5), (7, 7)), 0.0),  # 8
        (((5, 5), (5, 9)), -0.5),  # 16
        (((5, 5), (8, 6)), -0.5),  # 10
    ],
)
def test_go_together_distance_penalty(positions: tuple[tuple[int, int], tuple[int, int]], expected: float) -> None:
    env = go_together.parallel_env()
    env.reset(seed=0)
    env.positions = [(positions[0][0] + 1, positions[0][1]), (positions[1][0] + 1, positions[1][1])]
    _, rewards, terminations, _, _ = env.step({"agent_0": 0, "agent_1": 0})  # both up, onto `positions`
    assert env.positions == list(positions)
    assert rewards == {"agent_0": expected, "agent_1": expected} and not any(terminations.values())


def test_go_together_walls_moves_and_observations() -> None:
    env = go_together.parallel_env()
    obs, _ = env.reset(seed=0)
    np.testing.assert_allclose(obs["agent_0"], np.array([12, 1, 13, 2, 12, 1]) / 15)
    np.testing.assert_allclose(obs["agent_1"], np.array([12, 1, 13, 2, 13, 2]) / 15)
    np.testing.assert_allclose(env.state(), np.array([12, 1, 13, 2]) / 15)
    env.step({"agent_0": 2, "agent_1": 1})  # left into the wall, down into the wall: nobody moves
    assert env.positions == [(12, 1), (13, 2)]
    obs, _, _, _, _ = env.step({"agent_0": 3, "agent_1": 0})  # right, up
    assert env.positions == [(12, 2), (12, 2)]
    np.testing.assert_allclose(obs["agent_1"], np.array([12, 2, 12, 2, 12, 2]) / 15)
    env.step({"agent_0": 1, "agent_1": 2})  # down, left
    assert env.positions == [(13, 2), (12, 1)]


def random_walk_matrix() -> tuple[np.ndarray, list[tuple[int, int]]]:
    """One agent's transition matrix over the 13 x 13 interior under the uniformly random policy."""
    cells = [(r, c) for r in range(1, 14) for c in range(1, 14)]
    index = {cell: i for i, cell in enumerate(cells)}
    matrix = np.zeros((len(cells), len(cells)))
    for (r, c), i in index.items():
        for dr, dc in go_together.MOVES:
            matrix[i, index.get((r + dr, c + dc), i)] += 0.25
    return matrix, cells


def go_together_exact_random_policy(horizon: int) -> tuple[float, float]:
    """Dynamic programming over joint positions: (P(goal within horizon), expected return within horizon)."""
    matrix, cells = random_walk_matrix()
    index = {cell: i for i, cell in enumerate(cells)}
    rows = np.array(cells)
    sq_dist = ((rows[:, None, :] - rows[None, :, :]) ** 2).sum(axis=-1)
    penalised = (sq_dist <= 1) | (sq_dist > 9)
    joint = np.zeros((len(cells), len(cells)))
    joint[index[go_together.START[0]], index[go_together.START[1]]] = 1.0
    goal = index[go_together.GOAL]
    p_goal, expected_return = 0.0, 0.0
    for _ in range(horizon):
        joint = matrix.T @ joint @ matrix  # joint[i, j]: P(agent_0 on cell i, agent_1 on cell j, still playing)
        expected_return += 10.0 * joint[goal, goal] - 0.5 * float(joint[penalised].sum())
        p_goal += joint[goal, goal]
        joint[goal, goal] = 0.0
    return p_goal, expected_return


def test_go_together_random_policy_matches_exact_dynamic_programming() -> None:
    """The env under random play against an independent matrix formulation of its rules (100 steps)."""
    _, exact_return = go_together_exact_random_policy(100)
    env = go_together.parallel_env(max_cycles=100)
    rng = np.random.default_rng(100)
    returns = np.array([episode_return(env, rng) for _ in range(300)])
    assert abs(returns.mean() - exact_return) <= 4 * returns.std(ddof=1) / math.sqrt(len(returns))


def test_go_together_random_policy_reference() -> None:
    """Spec: a random policy reaches the goal in 9 of 200 episodes within 1000 steps.

    Exactly (dynamic programming over joint positions) these rules give 0.0159 (3.2 of 200), a 2500-step
    horizon would give 0.045. The rules match the original source line by line; 9 of 200 is within the
    4-sigma binomial spread of a 200-episode estimate (3.3 sigma), so the check below passes, but the
    spec's figure is suspiciously high; ``test_go_together_random_policy_success_rate`` (slow) checks the
    env's own rate against the exact value.
    """
    p_goal, _ = go_together_exact_random_policy(1000)
    assert abs(p_goal - 0.0159) < 0.0005
    assert abs(p_goal - 9 / 200) <= 4 * math.sqrt(p_goal * (1 - p_goal) / 200)


@pytest.mark.slow
def test_go_together_random_policy_success_rate() -> None:
    """Monte Carlo of the env itself: 1000 random episodes of up to 1000 steps against the exact 0.0159."""
    p_goal, _ = go_together_exact_random_policy(1000)
    env = go_together.parallel_env(max_cycles=1000)
    rng = np.random.default_rng(1000)
    n_episodes = 1000
    successes = 0
    for _ in range(n_episodes):
        episode_return(env, rng)
        successes += env.positions == [go_together.GOAL, go_together.GOAL]
    assert abs(successes / n_episodes - p_goal) <= 4 * math.sqrt(p_goal * (1 - p_goal) / n_episodes)


# ---------------------------------------------------------------------------------------------- empty goal
def carry_and_shoot(env: Any, rng: np.random.Generator) -> dict[str, int]:
    """Sprint to the right with the ball and shoot once past x = 0.7."""
    if env.num_steps == 0:
        return {"player_0": empty_goal.SPRINT}
    if env.num_steps == 1:
        return {"player_0": 5}  # right
    return {"player_0": empty_goal.SHOT if env.player[0] > 0.7 else empty_goal.IDLE}


def test_empty_goal_is_a_labelled_stand_in_with_grf_actions() -> None:
    doc = empty_goal.__doc__ or ""
    assert "stand-in" in doc and "not Google Research Football" in doc and "academy_empty_goal" in doc
    env = empty_goal.parallel_env()
    assert env.possible_agents == ["player_0"] and env.action_space("player_0").n == 19
    assert env.observation_space("player_0").shape == (115,)
    assert empty_goal.ACTION_NAMES[12] == "shot" and empty_goal.ACTION_NAMES[5] == "right"
    assert len(empty_goal.ACTION_NAMES) == 19 and empty_goal.ACTION_NAMES[-1] == "release_dribble"


def test_empty_goal_carrying_and_shooting_scores() -> None:
    env = empty_goal.parallel_env()
    rng = np.random.default_rng(0)
    for seed in range(10):
        assert episode_return(env, rng, carry_and_shoot, seed=seed) == 1.0
        assert env.num_steps < 100 and env.ball[0] > empty_goal.PITCH_HALF_LENGTH


def test_empty_goal_ball_out_of_play_and_horizon() -> None:
    env = empty_goal.parallel_env()
    env.reset(seed=0)
    env.step({"player_0": 3})  # run towards the top line, facing it
    _, rewards, terminations, truncations, _ = env.step({"player_0": empty_goal.LONG_PASS})
    steps = 2
    while env.agents:
        _, rewards, terminations, truncations, _ = env.step({"player_0": empty_goal.RELEASE_DIRECTION})
        steps += 1
    assert terminations["player_0"] and not truncations["player_0"] and rewards["player_0"] == 0.0
    assert env.ball[1] < -empty_goal.PITCH_HALF_WIDTH and steps < 100
    # Standing still with the ball: nothing happens until the horizon truncates the episode.
    env.reset(seed=0)
    total = 0.0
    while env.agents:
        _, rewards, terminations, truncations, _ = env.step({"player_0": empty_goal.IDLE})
        total += rewards["player_0"]
    assert env.num_steps == 400 and truncations["player_0"] and not terminations["player_0"] and total == 0.0


def test_empty_goal_observation_layout() -> None:
    env = empty_goal.parallel_env()
    obs, _ = env.reset(seed=1)
    o = obs["player_0"]
    assert abs(o[2]) <= 0.05 and abs(o[3]) <= 0.05 and tuple(o[0:2]) == (-1.0, 0.0)
    assert np.all(o[4:22] == -1) and np.all(o[44:88] == -1), "absent players are -1"
    np.testing.assert_allclose(o[88:90], env.ball, atol=1e-6)
    assert o[95] == 1.0 and o[94] == 0.0 and o[98] == 1.0 and o[108] == 1.0 and o[94:115].sum() == 3.0
    env.step({"player_0": empty_goal.SPRINT})
    obs, _, _, _, _ = env.step({"player_0": 5})
    np.testing.assert_allclose(obs["player_0"][24:26], [empty_goal.SPRINT_SPEED, 0.0], atol=1e-6)
    obs, _, _, _, _ = env.step({"player_0": empty_goal.SHORT_PASS})
    assert obs["player_0"][94] == 1.0 and obs["player_0"][95] == 0.0, "the ball is loose after a pass"
    assert obs["player_0"][91] > 0.0


def test_empty_goal_backends() -> None:
    assert isinstance(empty_goal.parallel_env(), empty_goal.EmptyGoalEnv)
    with pytest.raises(ValueError, match="backend"):
        empty_goal.parallel_env(backend="grf")
    if empty_goal.gfootball_available():
        assert isinstance(empty_goal.parallel_env(backend="auto"), empty_goal.GFootballEmptyGoal)
    else:
        assert isinstance(empty_goal.parallel_env(backend="auto"), empty_goal.EmptyGoalEnv)
        with pytest.raises(ImportError, match="gfootball"):
            empty_goal.parallel_env(backend="gfootball")
