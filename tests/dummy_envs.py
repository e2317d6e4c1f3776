"""Tiny ParallelEnvs for testing the team view (not registered)."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv


class DyingEnv(ParallelEnv):
    """Agent i leaves after ``i + 1`` steps (terminated); with ``horizon`` set, survivors are truncated there.

    Each agent's observation is ``[agent index, step]``; its reward is ``index + 1``; every action it
    receives is recorded in ``received``. ``masks=True`` puts an ``action_mask`` (option 0 of every sub-action
    invalid) in the infos, in Gymnasium's form (a tuple per ``MultiDiscrete``), ``masks="flat"`` as one flat array.
    """

    metadata: ClassVar[dict[str, Any]] = {"name": "dying_v0", "render_modes": []}

    def __init__(
        self, n_agents: int = 3, horizon: int | None = None, masks: bool | str = False, nvec: tuple[int, ...] = (3, 2)
    ) -> None:
        self.possible_agents = [f"a{i}" for i in range(n_agents)]
        self.agents: list[str] = []
        self.horizon, self.masks = horizon, masks
        self.nvec = np.array(nvec)
        self._obs_spaces: dict[str, spaces.Box] = {}
        self._act_spaces: dict[str, spaces.Space] = {}
        self.render_mode = None
        self.received: list[dict[str, Any]] = []
        self.t = 0
        self.state_space = spaces.Box(-np.inf, np.inf, (1,), dtype=np.float32)

    def observation_space(self, agent: str) -> spaces.Box:
        if agent not in self._obs_spaces:  # memoised: the same object per agent, as PettingZoo's API test asks
            self._obs_spaces[agent] = spaces.Box(-100.0, 100.0, (2,), dtype=np.float32)
        return self._obs_spaces[agent]

    def action_space(self, agent: str) -> spaces.Space:
        if agent not in self._act_spaces:
            nvec = self.nvec
            self._act_spaces[agent] = spaces.Discrete(int(nvec[0])) if len(nvec) == 1 else spaces.MultiDiscrete(nvec)
        return self._act_spaces[agent]

    def state(self) -> np.ndarray:
        return np.array([self.t], dtype=np.float32)

    def _obs(self) -> dict[str, np.ndarray]:
        return {a: np.array([self.possible_agents.index(a), self.t], dtype=np.float32) for a in self.agents}

    def _infos(self) -> dict[str, dict[str, Any]]:
        infos: dict[str, dict[str, Any]] = {a: {"team_fact": 7, "own": self.possible_agents.index(a)} for a in self.agents}
        if self.masks:
            for info in infos.values():
                parts = [np.ones(int(n), dtype=np.int8) for n in self.nvec]
                for part in parts:
                    part[0] = 0
                flat = self.masks == "flat" or len(parts) == 1
                info["action_mask"] = np.concatenate(parts) if flat else tuple(parts)
        return infos

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[dict, dict]:
        self.agents = list(self.possible_agents)
        self.t = 0
        self.received = []
        return self._obs(), self._infos()

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        self.received.append(dict(actions))
        self.t += 1
        obs = self._obs()
        rewards = {a: float(self.possible_agents.index(a) + 1) for a in self.agents}
        terms = {a: self.t >= self.possible_agents.index(a) + 1 for a in self.agents}
        truncs = {a: self.horizon is not None and self.t >= self.horizon for a in self.agents}
        infos = self._infos()
        self.agents = [a for a in self.agents if not (terms[a] or truncs[a])]
        return obs, rewards, terms, truncs, infos


class NaNEnv(DyingEnv):
    """Returns a NaN observation after the first step."""

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        obs, rewards, terms, truncs, infos = super().step(actions)
        for o in obs.values():
            o[0] = np.nan
        return obs, rewards, terms, truncs, infos
