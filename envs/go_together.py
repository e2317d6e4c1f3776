"""Go Together: two agents must walk to a goal side by side, neither too close nor too far apart.

A re-implementation, from its rules, of the *go together* task of Jiang & Amato ("Multi-agent
reinforcement learning with directed exploration and selective memory reuse", ACM SAC 2021), one of the
comparison environments of the MA2DBT paper (section IV.A). The rules are in
``docs/toy_envs.md`` ("Go Together").

========================  ==========================================================================
Import                    ``from envs.go_together import parallel_env``
Agents                    ``agent_0``, ``agent_1``
Action space              ``Discrete(4)``: 0 up (row - 1), 1 down (row + 1), 2 left (col - 1), 3 right
Observation space         ``Box(0, 1, (6,), float32)``: both positions / 15, then the agent's own / 15
State space               ``Box(0, 1, (4,), float32)``: both positions / 15
Reward                    the team reward (every agent gets the same number): +10 when both stand on the
                          goal; -0.5 in every step in which their squared distance is <= 1 or > 9
Termination               both agents on the goal
Truncation                after ``max_cycles`` steps
========================  ==========================================================================

Rules
-----
The map is 15 x 15 with a border wall around an open 13 x 13 interior (rows from the top, columns
from the left). ``agent_0`` starts at (12, 1), ``agent_1`` at (13, 2) and the goal is (1, 13). Both
agents move at once; a move into the wall leaves the agent in place, and agents may share a cell.
After the move the team receives +10 if both agents are on the goal (which ends the episode) and
-0.5 if their squared Euclidean distance is <= 1 or > 9. The step that ends the episode therefore
earns 10 - 0.5 = 9.5 (the agents share a cell). Each agent is 23 moves from the goal, so the optimum
is to arrive in 23 steps without a single penalty: return 9.5. The original had no horizon.

Reference (``docs/toy_envs.md``, "Reference figures"): a uniformly random policy reaches the goal in
9 of 200 episodes within 1000 steps. Dynamic programming over the joint positions gives these rules' exact
probability: 0.0159 within 1000 steps (3.2 of 200; 9 of 200 would need a horizon of about 2500
steps). The rules match the original source; ``tests/test_toy_envs.py`` checks the env against the
exact computation.

Arguments
---------
``parallel_env(max_cycles=200, render_mode=None)``

:max_cycles: the horizon: episodes are truncated after this many steps
:render_mode: ``None``, ``"ansi"`` (``render()`` returns the map as text), ``"human"`` (prints it at every
    step) or ``"rgb_array"`` (``render()`` returns an RGB image, 8 pixels per cell)
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

__all__ = ["GOAL", "MAP_SIZE", "START", "GoTogetherEnv", "parallel_env"]

#: Side of the square map, border wall included.
MAP_SIZE = 15
#: Start cells (row, col) of agent_0 and agent_1.
START: tuple[tuple[int, int], tuple[int, int]] = ((12, 1), (13, 2))
#: The goal cell (row, col).
GOAL: tuple[int, int] = (1, 13)
#: (row, col) displacement of actions 0 up, 1 down, 2 left, 3 right.
MOVES: tuple[tuple[int, int], ...] = ((-1, 0), (1, 0), (0, -1), (0, 1))
#: Reward when both agents stand on the goal.
GOAL_REWARD = 10.0
#: Reward of a step whose squared distance is <= MIN_SQ_DIST or > MAX_SQ_DIST.
DISTANCE_PENALTY = -0.5
MIN_SQ_DIST = 1
MAX_SQ_DIST = 9


class GoTogetherEnv(ParallelEnv):
    """The go together task as a PettingZoo ``ParallelEnv`` (see the module docstring for the rules).

    :param max_cycles: the horizon: episodes are truncated after this many steps
    :param render_mode: ``None``, ``"ansi"``, ``"human"`` or ``"rgb_array"``
    """

    metadata: ClassVar[dict[str, Any]] = {
        "name": "go_together_v0",
        "render_modes": ["ansi", "human", "rgb_array"],
        "is_parallelizable": True,
    }

    def __init__(self, max_cycles: int = 200, render_mode: str | None = None) -> None:
        if max_cycles < 1:
            raise ValueError(f"max_cycles must be at least 1, got {max_cycles}.")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"Unknown render_mode {render_mode!r}; choose one of {self.metadata['render_modes']}.")
        self.max_cycles = max_cycles
        self.render_mode = render_mode
        self.possible_agents: list[str] = ["agent_0", "agent_1"]
        self.agents: list[str] = []
        self.positions: list[tuple[int, int]] = list(START)
        self.num_steps = 0
        self.state_space = spaces.Box(0.0, 1.0, shape=(4,), dtype=np.float32)
        self._observation_space = spaces.Box(0.0, 1.0, shape=(6,), dtype=np.float32)
        self._action_space = spaces.Discrete(len(MOVES))

    def observation_space(self, agent: str) -> spaces.Box:
        """The observation space of an agent (the same object for both agents).

        :param agent: the agent's name
        :return: the observation space
        """
        return self._observation_space

    def action_space(self, agent: str) -> spaces.Discrete:
        """The action space of an agent (the same object for both agents).

        :param agent: the agent's name
        :return: the action space
        """
        return self._action_space

    def state(self) -> np.ndarray:
        """The global state: both positions / 15.

        :return: float32 array in ``state_space``
        """
        (r0, c0), (r1, c1) = self.positions
        return np.array([r0, c0, r1, c1], dtype=np.float32) / MAP_SIZE

    def _observations(self) -> dict[str, np.ndarray]:
        both = self.state()
        return {
            agent: np.concatenate([both, both[2 * i : 2 * i + 2]])
            for i, agent in enumerate(self.possible_agents)
            if agent in self.agents
        }

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[dict, dict]:
        """Put both agents on their start cells.

        :param seed: accepted for the API; the task is deterministic
        :param options: unused
        :return: observations and infos of both agents
        """
        self.positions = list(START)
        self.num_steps = 0
        self.agents = list(self.possible_agents)
        return self._observations(), {agent: {} for agent in self.agents}

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        """Move both agents, then score the goal and the distance.

        :param actions: one action in ``{0, 1, 2, 3}`` per agent
        :return: observations, rewards, terminations, truncations, infos
        """
        if not self.agents:
            raise RuntimeError("step() called on a finished episode; call reset() first.")
        for i, agent in enumerate(self.possible_agents):
            if agent not in actions:
                raise ValueError(f"Missing action for {agent!r}.")
            action = int(actions[agent])
            if not 0 <= action < len(MOVES):
                raise ValueError(f"Action {action} of {agent!r} is outside [0, {len(MOVES) - 1}].")
            r, c = self.positions[i]
            dr, dc = MOVES[action]
            if 1 <= r + dr <= MAP_SIZE - 2 and 1 <= c + dc <= MAP_SIZE - 2:
                self.positions[i] = (r + dr, c + dc)
        (r0, c0), (r1, c1) = self.positions
        reward = 0.0
        terminated = self.positions[0] == GOAL and self.positions[1] == GOAL
        if terminated:
            reward += GOAL_REWARD
        sq_dist = (r0 - r1) ** 2 + (c0 - c1) ** 2
        if sq_dist <= MIN_SQ_DIST or sq_dist > MAX_SQ_DIST:
            reward += DISTANCE_PENALTY
        self.num_steps += 1
        truncated = self.num_steps >= self.max_cycles and not terminated
        agents = self.agents
        observations = self._observations()
        rewards = {agent: reward for agent in agents}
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

        Text: ``#`` wall, ``G`` goal, ``0`` / ``1`` the agents (``B`` both on one cell). Image: walls black,
        floor white, goal green, ``agent_0`` red, ``agent_1`` blue (purple when they share a cell).

        :return: the text in ``"ansi"`` mode, a ``(120, 120, 3)`` uint8 image in ``"rgb_array"`` mode, ``None``
            otherwise (``"human"`` prints the text)
        """
        if self.render_mode is None:
            return None
        (r0, c0), (r1, c1) = self.positions
        if self.render_mode == "rgb_array":
            image = np.zeros((MAP_SIZE, MAP_SIZE, 3), dtype=np.uint8)
            image[1:-1, 1:-1] = 255
            image[GOAL] = (60, 180, 75)
            image[r0, c0] = (220, 40, 40)
            image[r1, c1] = (150, 40, 180) if (r0, c0) == (r1, c1) else (40, 80, 220)
            return np.kron(image, np.ones((8, 8, 1), dtype=np.uint8))
        grid = [
            ["#" if r in (0, MAP_SIZE - 1) or c in (0, MAP_SIZE - 1) else " " for c in range(MAP_SIZE)]
            for r in range(MAP_SIZE)
        ]
        grid[GOAL[0]][GOAL[1]] = "G"
        grid[r0][c0] = "0"
        grid[r1][c1] = "B" if (r0, c0) == (r1, c1) else "1"
        text = "\n".join("".join(row) for row in grid)
        if self.render_mode == "human":
            print(text)
            return None
        return text

    def close(self) -> None:
        """Nothing to release."""


def parallel_env(**kwargs: Any) -> GoTogetherEnv:
    """Build the go together ``ParallelEnv``.

    :param kwargs: the arguments of :class:`GoTogetherEnv`
    :return: the environment
    """
    return GoTogetherEnv(**kwargs)
