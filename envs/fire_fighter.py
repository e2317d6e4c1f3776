"""Fire Fighter: a row of fighters keeps the fires of a row of houses down.

A re-implementation, from its rules, of the *fire fighter* task of Jiang & Amato ("Multi-agent
reinforcement learning with directed exploration and selective memory reuse", ACM SAC 2021; after the
Dec-POMDP benchmark of Oliehoek et al.), one of the comparison environments of the MA2DBT paper
(section IV.A). The rules are in ``docs/toy_envs.md`` ("Fire Fighter").

========================  ==========================================================================
Import                    ``from envs.fire_fighter import parallel_env``
Agents                    ``fighter_0`` ... ``fighter_{n_fighters-1}`` (3 by default)
Action space              ``Discrete(2)``: fighter i treats house i (0) or house i + 1 (1)
Observation space         ``Box(0, 1, (2,), float32)``: [house i burning, house i + 1 burning] flags
State space               ``Box(0, inf, (n_fighters + 1,), float32)``: the fire levels
Reward                    the team reward (every agent gets the same number): minus the sum of fire levels
Termination               none
Truncation                after ``max_cycles`` steps
========================  ==========================================================================

Rules
-----
There are ``n_fighters + 1`` houses in a row; every house starts at fire level ``initial_level`` (3)
and levels are integers >= 0, readable (and, for tests, writable in place) as the int64 array
``env.fire_levels``. A step updates the houses in index order, so house i sees house i - 1's *new*
level and house i + 1's old one. For house i with n fighters on it ("burning" means level > 0):

- n >= 2: the fire is put out (level 0);
- else, a neighbour burns: +1 with probability 0.8 and, when n = 1, independently -1 with
  probability 0.6;
- else, the house burns: +1 with probability 0.4, then -1 when n = 1;
- else (nothing burns around a house that is not burning): it stays at 0.

Levels are clipped at 0. The team reward is minus the sum of the new levels. Fighter i observes the
two houses it can treat: each flag is 1 with probability 1 - exp(-level), drawn independently at
every step (and at reset). All randomness comes from a private ``np.random.Generator`` seeded through
``reset(seed=)``. The original had no horizon; its test ran 100 steps, the default ``max_cycles``.

Reference (``docs/toy_envs.md``, "Reference figures"): over 50 steps a uniformly random policy scores about
-1121 and the best fixed joint action about -2241. Measured here: -1142.5 +- 1.4 (20000 episodes,
per-episode sd 197) and -2229 +- 4 for the best fixed joint action, (0, 1, 0) (2000 episodes); the
reference figures are Monte-Carlo estimates of unstated size.

Arguments
---------
``parallel_env(n_fighters=3, max_cycles=100, initial_level=3, render_mode=None)``

:n_fighters: number of fighters (there is one house more)
:max_cycles: the horizon: episodes are truncated after this many steps
:initial_level: every house's fire level at reset
:render_mode: ``None``, ``"ansi"`` (``render()`` returns the levels as text), ``"human"`` (prints them at
    every step) or ``"rgb_array"`` (``render()`` returns an RGB image: one bar per house, one red block
    per fire level, up to 16)
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

__all__ = ["FireFighterEnv", "parallel_env"]

#: Probability that a fire grows by one when a neighbour burns.
P_SPREAD = 0.8
#: Probability that a single fighter lowers the fire by one when a neighbour burns.
P_EXTINGUISH = 0.6
#: Probability that a burning house's fire grows by one when no neighbour burns.
P_GROW = 0.4


class FireFighterEnv(ParallelEnv):
    """The fire fighter task as a PettingZoo ``ParallelEnv`` (see the module docstring for the rules).

    :param n_fighters: number of fighters (there is one house more)
    :param max_cycles: the horizon: episodes are truncated after this many steps
    :param initial_level: every house's fire level at reset
    :param render_mode: ``None``, ``"ansi"``, ``"human"`` or ``"rgb_array"``
    """

    metadata: ClassVar[dict[str, Any]] = {
        "name": "fire_fighter_v0",
        "render_modes": ["ansi", "human", "rgb_array"],
        "is_parallelizable": True,
    }

    def __init__(
        self,
        n_fighters: int = 3,
        max_cycles: int = 100,
        initial_level: int = 3,
        render_mode: str | None = None,
    ) -> None:
        if n_fighters < 1:
            raise ValueError(f"n_fighters must be at least 1, got {n_fighters}.")
        if max_cycles < 1:
            raise ValueError(f"max_cycles must be at least 1, got {max_cycles}.")
        if initial_level < 0:
            raise ValueError(f"initial_level must be at least 0, got {initial_level}.")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"Unknown render_mode {render_mode!r}; choose one of {self.metadata['render_modes']}.")
        self.n_fighters = n_fighters
        self.n_houses = n_fighters + 1
        self.max_cycles = max_cycles
        self.initial_level = initial_level
        self.render_mode = render_mode
        self.possible_agents: list[str] = [f"fighter_{i}" for i in range(n_fighters)]
        self.agents: list[str] = []
        self._rng = np.random.default_rng()
        self.fire_levels = np.full(self.n_houses, initial_level, dtype=np.int64)
        self.num_steps = 0
        self.state_space = spaces.Box(0.0, np.inf, shape=(self.n_houses,), dtype=np.float32)
        self._observation_space = spaces.Box(0.0, 1.0, shape=(2,), dtype=np.float32)
        self._action_space = spaces.Discrete(2)

    def observation_space(self, agent: str) -> spaces.Box:
        """The observation space of a fighter (the same object for every fighter).

        :param agent: the fighter's name
        :return: the observation space
        """
        return self._observation_space

    def action_space(self, agent: str) -> spaces.Discrete:
        """The action space of a fighter (the same object for every fighter).

        :param agent: the fighter's name
        :return: the action space
        """
        return self._action_space

    def _observations(self) -> dict[str, np.ndarray]:
        # P(flag = 1) = 1 - exp(-level); one uniform draw per flag, fighter by fighter, left flag first.
        p_burning = [1.0 - math.exp(-int(level)) for level in self.fire_levels]
        return {
            agent: np.array(
                [self._rng.random() < p_burning[i], self._rng.random() < p_burning[i + 1]],
                dtype=np.float32,
            )
            for i, agent in enumerate(self.possible_agents)
            if agent in self.agents
        }

    def state(self) -> np.ndarray:
        """The global state: the fire level of every house.

        :return: float32 array in ``state_space``
        """
        return self.fire_levels.astype(np.float32)

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[dict, dict]:
        """Start an episode with every house at ``initial_level``.

        :param seed: seeds the env's private generator
        :param options: unused
        :return: observations and infos of every fighter
        """
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self.fire_levels = np.full(self.n_houses, self.initial_level, dtype=np.int64)
        self.num_steps = 0
        self.agents = list(self.possible_agents)
        return self._observations(), {agent: {} for agent in self.agents}

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        """Update the houses in index order given where each fighter works.

        :param actions: one action in ``{0, 1}`` per live fighter (0 house i, 1 house i + 1)
        :return: observations, rewards, terminations, truncations, infos
        """
        if not self.agents:
            raise RuntimeError("step() called on a finished episode; call reset() first.")
        fighters_on = [0] * self.n_houses
        for i, agent in enumerate(self.possible_agents):
            if agent not in actions:
                raise ValueError(f"Missing action for {agent!r}.")
            action = int(actions[agent])
            if action not in (0, 1):
                raise ValueError(f"Action {action} of {agent!r} is outside [0, 1].")
            fighters_on[i + action] += 1
        levels = [int(level) for level in self.fire_levels]
        last = self.n_houses - 1
        for house in range(self.n_houses):
            n = fighters_on[house]
            level = levels[house]
            neighbour_burns = (house > 0 and levels[house - 1] > 0) or (house < last and levels[house + 1] > 0)
            if n >= 2:
                level = 0
            elif neighbour_burns:
                if self._rng.random() < P_SPREAD:
                    level += 1
                if n == 1 and self._rng.random() < P_EXTINGUISH:
                    level -= 1
            elif level > 0:
                if self._rng.random() < P_GROW:
                    level += 1
                if n == 1:
                    level -= 1
            levels[house] = max(level, 0)
        self.fire_levels[:] = levels
        self.num_steps += 1
        truncated = self.num_steps >= self.max_cycles
        agents = self.agents
        observations = self._observations()
        reward = -float(sum(levels))
        rewards = {agent: reward for agent in agents}
        terminations = {agent: False for agent in agents}
        truncations = {agent: truncated for agent in agents}
        infos: dict[str, dict] = {agent: {} for agent in agents}
        if truncated:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return observations, rewards, terminations, truncations, infos

    def render(self) -> str | np.ndarray | None:
        """Show the fire levels, house by house.

        :return: the text in ``"ansi"`` mode, a ``(128, 16 * n_houses, 3)`` uint8 image in ``"rgb_array"`` mode
            (a red block of 8 pixels per fire level, bars capped at 16 levels), ``None`` otherwise
            (``"human"`` prints the text)
        """
        if self.render_mode is None:
            return None
        if self.render_mode == "rgb_array":
            image = np.full((128, 16 * self.n_houses, 3), 255, dtype=np.uint8)
            for house, level in enumerate(self.fire_levels):
                height = 8 * min(int(level), 16)
                image[128 - height :, 16 * house + 2 : 16 * house + 14] = (220, 40, 40)
            return image
        text = f"step {self.num_steps}: fire levels " + " ".join(str(int(level)) for level in self.fire_levels)
        if self.render_mode == "human":
            print(text)
            return None
        return text

    def close(self) -> None:
        """Nothing to release."""


def parallel_env(**kwargs: Any) -> FireFighterEnv:
    """Build the fire fighter ``ParallelEnv``.

    :param kwargs: the arguments of :class:`FireFighterEnv`
    :return: the environment
    """
    return FireFighterEnv(**kwargs)
