"""Cleaner: a team of cleaning robots sweeps every free cell of a maze.

A re-implementation, from its rules, of the *cleaner* task of Jiang & Amato ("Multi-agent reinforcement
learning with directed exploration and selective memory reuse", ACM SAC 2021), one of the comparison
environments of the MA2DBT paper (section IV.A). The rules are in ``docs/toy_envs.md`` ("Cleaner").

========================  ==========================================================================
Import                    ``from envs.cleaner import parallel_env``
Agents                    ``agent_0`` ... ``agent_{n_agents-1}`` (2 by default)
Action space              ``Discrete(4)``: 0 up (row - 1), 1 down (row + 1), 2 left (col - 1), 3 right
Observation space         ``Box(0, 1, (3 * map_size**2 + 2,), float32)``
State space               ``Box(0, 1, (3 * map_size**2 + 2 * n_agents,), float32)``
Reward                    the team reward (every agent gets the same number): +1 per cell newly cleaned
Termination               every free cell is clean
Truncation                after ``max_cycles`` steps
========================  ==========================================================================

Rules
-----
The map is a ``map_size x map_size`` maze (rows from the top, columns from the left). Its cells with
two odd coordinates are rooms; a randomised Kruskal algorithm (the original's maze library uses one
too) knocks down the walls between adjacent rooms in random order, skipping any that would close a
loop, so the free cells form a spanning tree of the rooms: a *perfect* maze, connected, with every
free cell reachable from every other. For the default 13 x 13 map that is always 36 rooms + 35
knocked-down walls = **71 free cells and 98 walls**, whatever the seed; the layout of a given seed
differs from the original's (which drew it from Python's ``random``). Every free cell is dirty at the
start and all agents start at cell (1, 1); agents may share a cell. Agents move one after another (in
agent order); a move into a wall leaves the agent in place, and each agent cleans the cell it ends
on. The team reward is the number of cells newly cleaned this step (two agents ending on one dirty
cell score 1), so an episode's return is at most 71 on the default map.

Fixed bug of the original: its maze re-seeded Python's *global* ``random`` on every reset, so each
episode replayed one random stream. Here all randomness comes from a private ``np.random.Generator``
seeded through ``reset(seed=)``. With ``maze_seed`` an int (the default, 0) the maze is the same in
every episode (the original's setting); with ``maze_seed=None`` each reset draws a new maze from the
env's generator.

Observation (per agent, flattened, all in [0, 1])
    three ``map_size x map_size`` planes in row-major order: walls (1 = wall), dirt (1 = dirty),
    agents (number of agents on the cell / ``n_agents``); then the agent's own (row, col) /
    (``map_size`` - 1). A free cell that is not dirty is clean.

State
    the three planes, then every agent's (row, col) / (``map_size`` - 1), agent by agent.

Reference (``docs/toy_envs.md``, "Reference figures"): a uniformly random policy cleans about 26 cells
in 200 steps on the original's seed-0 maze. The figure depends on the layout: on this generator's seed-0
maze it is 26.4 (sd 6.4 per episode); over 40 maze seeds the per-maze means spread as 22.0 +- 2.5.
A depth-first-search ("recursive backtracker") maze, with its long corridors, gives only about 16.

Arguments
---------
``parallel_env(n_agents=2, map_size=13, max_cycles=200, maze_seed=0, render_mode=None)``

:n_agents: number of cleaning robots
:map_size: side of the square map, odd and at least 5
:max_cycles: the horizon: episodes are truncated after this many steps
:maze_seed: seed of the maze; ``None`` draws a new maze on every reset
:render_mode: ``None``, ``"ansi"`` (``render()`` returns the map as text), ``"human"`` (prints it at every
    step) or ``"rgb_array"`` (``render()`` returns an RGB image, 8 pixels per cell)
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

__all__ = ["CleanerEnv", "generate_maze", "parallel_env"]

#: (row, col) displacement of actions 0 up, 1 down, 2 left, 3 right.
MOVES: tuple[tuple[int, int], ...] = ((-1, 0), (1, 0), (0, -1), (0, 1))


def generate_maze(map_size: int, rng: np.random.Generator) -> np.ndarray:
    """A perfect maze by randomised Kruskal: knock down room-to-room walls in random order, skipping loops.

    The rooms are the cells with two odd coordinates. Every wall between two horizontally or vertically
    adjacent rooms is visited once, in an order drawn from ``rng``, and knocked down when the two rooms
    are not yet connected (a union-find over rooms), so the free cells form a spanning tree of the rooms.

    :param map_size: side of the square map, odd and at least 5
    :param rng: the generator that draws the maze
    :return: bool array ``(map_size, map_size)``, True on walls
    """
    if map_size < 5 or map_size % 2 == 0:
        raise ValueError(f"map_size must be odd and at least 5, got {map_size}.")
    n_rooms = (map_size - 1) // 2
    walls = np.ones((map_size, map_size), dtype=bool)
    walls[1::2, 1::2] = False
    edges = [((i, j), (i, j + 1)) for i in range(n_rooms) for j in range(n_rooms - 1)]
    edges += [((i, j), (i + 1, j)) for i in range(n_rooms - 1) for j in range(n_rooms)]
    parent = list(range(n_rooms * n_rooms))

    def find(room: int) -> int:
        while parent[room] != room:
            parent[room] = parent[parent[room]]
            room = parent[room]
        return room

    for index in rng.permutation(len(edges)):
        (i, j), (k, m) = edges[index]
        root_a, root_b = find(i * n_rooms + j), find(k * n_rooms + m)
        if root_a != root_b:
            parent[root_a] = root_b
            walls[i + k + 1, j + m + 1] = False  # the wall cell between rooms (i, j) and (k, m)
    return walls


class CleanerEnv(ParallelEnv):
    """The cleaner task as a PettingZoo ``ParallelEnv`` (see the module docstring for the rules).

    :param n_agents: number of cleaning robots
    :param map_size: side of the square map, odd and at least 5
    :param max_cycles: the horizon: episodes are truncated after this many steps
    :param maze_seed: seed of the maze; ``None`` draws a new maze on every reset from the env's generator
    :param render_mode: ``None``, ``"ansi"``, ``"human"`` or ``"rgb_array"``
    """

    metadata: ClassVar[dict[str, Any]] = {
        "name": "cleaner_v0",
        "render_modes": ["ansi", "human", "rgb_array"],
        "is_parallelizable": True,
    }

    def __init__(
        self,
        n_agents: int = 2,
        map_size: int = 13,
        max_cycles: int = 200,
        maze_seed: int | None = 0,
        render_mode: str | None = None,
    ) -> None:
        if n_agents < 1:
            raise ValueError(f"n_agents must be at least 1, got {n_agents}.")
        if map_size < 5 or map_size % 2 == 0:
            raise ValueError(f"map_size must be odd and at least 5, got {map_size}.")
        if max_cycles < 1:
            raise ValueError(f"max_cycles must be at least 1, got {max_cycles}.")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"Unknown render_mode {render_mode!r}; choose one of {self.metadata['render_modes']}.")
        self.n_agents = n_agents
        self.map_size = map_size
        self.max_cycles = max_cycles
        self.maze_seed = maze_seed
        self.render_mode = render_mode
        self.possible_agents: list[str] = [f"agent_{i}" for i in range(n_agents)]
        self.agents: list[str] = []
        self._rng = np.random.default_rng()
        self.walls = generate_maze(map_size, np.random.default_rng(maze_seed if maze_seed is not None else 0))
        self.dirty = ~self.walls
        self.positions: list[tuple[int, int]] = [(1, 1)] * n_agents
        self.num_steps = 0
        n_cells = map_size * map_size
        self.state_space = spaces.Box(0.0, 1.0, shape=(3 * n_cells + 2 * n_agents,), dtype=np.float32)
        self._observation_space = spaces.Box(0.0, 1.0, shape=(3 * n_cells + 2,), dtype=np.float32)
        self._action_space = spaces.Discrete(len(MOVES))

    def observation_space(self, agent: str) -> spaces.Box:
        """The observation space of an agent (the same object for every agent).

        :param agent: the agent's name
        :return: the observation space
        """
        return self._observation_space

    def action_space(self, agent: str) -> spaces.Discrete:
        """The action space of an agent (the same object for every agent).

        :param agent: the agent's name
        :return: the action space
        """
        return self._action_space

    @property
    def n_free_cells(self) -> int:
        """Number of free (non-wall) cells of the current maze."""
        return int((~self.walls).sum())

    def _planes(self) -> np.ndarray:
        counts = np.zeros((self.map_size, self.map_size), dtype=np.float32)
        for r, c in self.positions:
            counts[r, c] += 1.0
        return np.concatenate(
            [self.walls.astype(np.float32).ravel(), self.dirty.astype(np.float32).ravel(), (counts / self.n_agents).ravel()]
        )

    def _observations(self) -> dict[str, np.ndarray]:
        planes = self._planes()
        scale = float(self.map_size - 1)
        return {
            agent: np.concatenate([planes, np.array([r / scale, c / scale], dtype=np.float32)])
            for agent, (r, c) in zip(self.possible_agents, self.positions, strict=True)
            if agent in self.agents
        }

    def state(self) -> np.ndarray:
        """The global state: the wall, dirt and agent planes and every agent's position.

        :return: float32 array in ``state_space``
        """
        positions = np.array(self.positions, dtype=np.float32).ravel() / float(self.map_size - 1)
        return np.concatenate([self._planes(), positions])

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[dict, dict]:
        """Start an episode: every free cell dirty, every agent at (1, 1).

        :param seed: seeds the env's private generator (a new maze is drawn from it when ``maze_seed`` is None)
        :param options: unused
        :return: observations and infos of every agent
        """
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        if self.maze_seed is None:
            self.walls = generate_maze(self.map_size, self._rng)
        self.dirty = ~self.walls
        self.positions = [(1, 1)] * self.n_agents
        self.num_steps = 0
        self.agents = list(self.possible_agents)
        return self._observations(), {agent: {} for agent in self.agents}

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        """Move the agents one after another; each cleans the cell it ends on.

        :param actions: one action in ``{0, 1, 2, 3}`` per live agent
        :return: observations, rewards, terminations, truncations, infos
        """
        if not self.agents:
            raise RuntimeError("step() called on a finished episode; call reset() first.")
        missing = [agent for agent in self.agents if agent not in actions]
        if missing:
            raise ValueError(f"Missing actions for agents {missing}.")
        cleaned = 0
        for i, agent in enumerate(self.possible_agents):
            action = int(actions[agent])
            if not 0 <= action < len(MOVES):
                raise ValueError(f"Action {action} of {agent!r} is outside [0, {len(MOVES) - 1}].")
            r, c = self.positions[i]
            dr, dc = MOVES[action]
            if not self.walls[r + dr, c + dc]:
                r, c = r + dr, c + dc
                self.positions[i] = (r, c)
            if self.dirty[r, c]:
                self.dirty[r, c] = False
                cleaned += 1
        self.num_steps += 1
        terminated = not self.dirty.any()
        truncated = self.num_steps >= self.max_cycles and not terminated
        agents = self.agents
        observations = self._observations()
        rewards = {agent: float(cleaned) for agent in agents}
        terminations = {agent: terminated for agent in agents}
        truncations = {agent: truncated for agent in agents}
        infos: dict[str, dict] = {agent: {} for agent in agents}
        if terminated or truncated:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return observations, rewards, terminations, truncations, infos

    def render(self) -> str | np.ndarray | None:
        """Draw the map.

        Text: ``#`` wall, ``.`` dirty, space clean, a digit the agent (the lowest index on a shared cell).
        Image: walls black, dirty cells green, clean cells white, agents red.

        :return: the text in ``"ansi"`` mode, a ``(8 * map_size, 8 * map_size, 3)`` uint8 image in
            ``"rgb_array"`` mode, ``None`` otherwise (``"human"`` prints the text)
        """
        if self.render_mode is None:
            return None
        if self.render_mode == "rgb_array":
            image = np.full((self.map_size, self.map_size, 3), 255, dtype=np.uint8)
            image[self.walls] = (0, 0, 0)
            image[self.dirty] = (60, 180, 75)
            for r, c in self.positions:
                image[r, c] = (220, 40, 40)
            return np.kron(image, np.ones((8, 8, 1), dtype=np.uint8))
        grid = [
            ["#" if wall else ("." if dirt else " ") for wall, dirt in zip(wr, dr, strict=True)]
            for wr, dr in zip(self.walls, self.dirty, strict=True)
        ]
        for i in reversed(range(self.n_agents)):
            r, c = self.positions[i]
            grid[r][c] = str(i % 10)
        text = "\n".join("".join(row) for row in grid)
        if self.render_mode == "human":
            print(text)
            return None
        return text

    def close(self) -> None:
        """Nothing to release."""


def parallel_env(**kwargs: Any) -> CleanerEnv:
    """Build the cleaner ``ParallelEnv``.

    :param kwargs: the arguments of :class:`CleanerEnv`
    :return: the environment
    """
    return CleanerEnv(**kwargs)
