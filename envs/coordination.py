"""Coordination game: composite actions that must agree within and across agents.

A small test problem for MA2DBT with a known optimum. Every sub-action of every agent is a player in
a chain of *climbing games* (Claus & Boutilier, AAAI 1998), the classic case where independent learners
settle on a safe but sub-optimal joint action:

.. code-block:: text

            u'=0   u'=1   u'=2
    u=0      11    -30      0
    u=1     -30      7      6
    u=2       0      0      5

Each step draws a context ``c`` uniformly from {0, …, n_contexts − 1} (``n_contexts`` ≤ 3), shown to every
agent. A chosen option ``a`` has
the relabelled value ``u = (a - c) mod 3``, so the right options depend on the observation. The edges of
the game are every pair of consecutive sub-actions of one agent (*within* an agent) and the first
sub-actions of consecutive agents (*across* agents); the team reward is the sum of the climbing payoffs
over the edges divided by ``11 * n_edges``.

=================  ==================================================================================
agents             ``agent_0`` … ``agent_{n-1}`` (``n_agents=2``)
action (each)      ``MultiDiscrete([3] * n_sub)`` (``n_sub=2``)
observation        ``Box(0, 1, (3 + n_agents,))``: one-hot context, one-hot agent index
reward             every agent receives the team reward, in [-30/11, 1]
contexts           ``n_contexts=3``; with 1 the game is stateless (context always 0)
penalty            ``penalty=-30``: the payoff of (0, 1) and (1, 0) (the climbing game's trap)
trap               ``trap=False``: only agreements pay (11, 7, 5 on the diagonal): coordination without the trap
optimum            every sub-action ``a = c``: reward 1 per step, return ``max_cycles``
episode            ``max_cycles`` steps (8), then truncation
state              the context one-hot (3,)
=================  ==================================================================================

An independent-heads policy against a uniform partner sees the expected payoffs −6.3 / −5.7 / 1.7 for
u = 0 / 1 / 2, so gradient ascent drifts to u = 2 (reward 5/11 per edge); an autoregressive policy, whose
later tokens condition on earlier ones, can reach the optimum.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

__all__ = ["CLIMBING_PAYOFF", "CoordinationGame", "parallel_env"]

#: The climbing game's payoff table, rows the first player's relabelled option.
CLIMBING_PAYOFF = np.array([[11.0, -30.0, 0.0], [-30.0, 7.0, 6.0], [0.0, 0.0, 5.0]])


class CoordinationGame(ParallelEnv):
    """The coordination game (see the module docstring).

    :param n_agents: number of agents (≥ 1)
    :param n_sub: sub-actions per agent (≥ 1)
    :param max_cycles: steps per episode
    :param n_contexts: how many contexts are drawn from (1–3)
    :param penalty: the climbing game's miscoordination payoff of (0, 1) and (1, 0): −30
    :param trap: keep the climbing game's safe equilibria (payoff 6 for (1, 2)); False zeroes every off-diagonal
        payoff, so a single token's deviation from any agreement earns 0 and no equilibrium traps learners
    :param render_mode: ``None`` or ``"ansi"``
    """

    metadata: ClassVar[dict[str, Any]] = {"name": "coordination_game_v0", "render_modes": ["ansi"], "is_parallelizable": True}

    def __init__(
        self,
        n_agents: int = 2,
        n_sub: int = 2,
        max_cycles: int = 8,
        n_contexts: int = 3,
        penalty: float = -30.0,
        trap: bool = True,
        render_mode: str | None = None,
    ) -> None:
        if n_agents < 1 or n_sub < 1 or max_cycles < 1:
            raise ValueError(f"n_agents, n_sub and max_cycles must be ≥ 1, got {n_agents}, {n_sub}, {max_cycles}.")
        if not 1 <= n_contexts <= 3:
            raise ValueError(f"n_contexts must be 1, 2 or 3, got {n_contexts}.")
        self.n_contexts = n_contexts
        self.payoff = CLIMBING_PAYOFF.copy()
        self.payoff[0, 1] = self.payoff[1, 0] = penalty
        if not trap:
            self.payoff = np.diag(np.diag(CLIMBING_PAYOFF))
        if render_mode not in (None, "ansi"):
            raise ValueError(f"Unknown render_mode {render_mode!r}; choose None or 'ansi'.")
        self.n_agents, self.n_sub, self.max_cycles = n_agents, n_sub, max_cycles
        self.render_mode = render_mode
        self.possible_agents = [f"agent_{i}" for i in range(n_agents)]
        self.agents: list[str] = []
        self._obs_space = spaces.Box(0.0, 1.0, (3 + n_agents,), dtype=np.float32)
        self._act_space = spaces.MultiDiscrete([3] * n_sub)
        self.state_space = spaces.Box(0.0, 1.0, (3,), dtype=np.float32)
        # Edges (token index pairs, agent-major token = agent * n_sub + sub-action).
        within = [(i * n_sub + j, i * n_sub + j + 1) for i in range(n_agents) for j in range(n_sub - 1)]
        across = [(i * n_sub, (i + 1) * n_sub) for i in range(n_agents - 1)]
        self.edges = np.array(within + across, dtype=np.int64).reshape(-1, 2)
        self._rng = np.random.default_rng()
        self._context = 0
        self._t = 0

    def observation_space(self, agent: str) -> spaces.Box:
        """The observation space (the same for every agent)."""
        return self._obs_space

    def action_space(self, agent: str) -> spaces.MultiDiscrete:
        """The action space (the same for every agent)."""
        return self._act_space

    def state(self) -> np.ndarray:
        """The global state: the context one-hot."""
        state = np.zeros(3, dtype=np.float32)
        state[self._context] = 1.0
        return state

    def _observations(self) -> dict[str, np.ndarray]:
        obs = {}
        for i, agent in enumerate(self.agents):
            o = np.zeros(3 + self.n_agents, dtype=np.float32)
            o[self._context] = 1.0
            o[3 + i] = 1.0
            obs[agent] = o
        return obs

    def team_reward(self, joint_action: np.ndarray, context: int) -> float:
        """The team reward of one joint action in one context (no state change).

        :param joint_action: int array ``(n_agents, n_sub)`` or flat agent-major
        :param context: the context c in {0, 1, 2}
        :return: the normalised sum of climbing payoffs over the edges
        """
        u = (np.asarray(joint_action, dtype=np.int64).reshape(-1) - context) % 3
        if len(self.edges) == 0:  # one agent with one sub-action: a single-player climbing game's diagonal
            return float(self.payoff[u[0], u[0]] / 11.0)
        payoff = self.payoff[u[self.edges[:, 0]], u[self.edges[:, 1]]]
        return float(payoff.sum() / (11.0 * len(self.edges)))

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[dict, dict]:
        """Start an episode.

        :param seed: seeds the env's private generator
        :param options: unused
        :return: observations and infos
        """
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self.agents = list(self.possible_agents)
        self._t = 0
        self._context = int(self._rng.integers(self.n_contexts))
        return self._observations(), {a: {} for a in self.agents}

    def step(self, actions: dict[str, np.ndarray]) -> tuple[dict, dict, dict, dict, dict]:
        """Score the joint action, then draw the next context.

        :param actions: one ``MultiDiscrete([3] * n_sub)`` action per agent
        :return: observations, rewards, terminations, truncations, infos
        """
        missing = set(self.agents) - set(actions)
        if missing:
            raise ValueError(f"Missing actions for agents {sorted(missing)}.")
        joint = np.stack([np.asarray(actions[a], dtype=np.int64).reshape(self.n_sub) for a in self.agents])
        if np.any((joint < 0) | (joint > 2)):
            raise ValueError(f"Actions must be in {{0, 1, 2}}, got {joint.tolist()}.")
        reward = self.team_reward(joint, self._context)
        self._t += 1
        self._context = int(self._rng.integers(self.n_contexts))
        truncated = self._t >= self.max_cycles
        obs = self._observations()
        rewards = {a: reward for a in self.agents}
        terminations = {a: False for a in self.agents}
        truncations = {a: truncated for a in self.agents}
        infos: dict[str, dict] = {a: {} for a in self.agents}
        if truncated:
            self.agents = []
        return obs, rewards, terminations, truncations, infos

    def render(self) -> str | None:
        """Text rendering (``render_mode="ansi"``)."""
        if self.render_mode == "ansi":
            return f"t={self._t} context={self._context}"
        return None


def parallel_env(**kwargs: Any) -> CoordinationGame:
    """Build the coordination game (PettingZoo style).

    :param kwargs: the constructor arguments of :class:`CoordinationGame`
    :return: the ParallelEnv
    """
    return CoordinationGame(**kwargs)
