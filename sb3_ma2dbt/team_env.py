"""The team view: one ``gymnasium.Env`` over a whole PettingZoo team.

A joint (team) policy such as MA2DBT, MAT or MAPPO must see every agent of a team at once, and SB3's
toolbox (``make_vec_env``, ``SubprocVecEnv``, ``Monitor``, ``EvalCallback``, ``evaluate_policy``, the RL
Zoo) works on single ``gymnasium.Env``s. :class:`TeamEnv` bridges the two:

=================  ===============================================================================
observation        ``Box(n_agents, obs_dim)``, float32, rows in ``possible_agents`` order
action             one ``MultiDiscrete`` of every agent's sub-actions, agent-major: agent 0's sub-actions,
                   then agent 1's, ... A per-agent ``Discrete(n)`` counts as one sub-action of size n.
reward             the team reward: the **mean** of the rewards the agents received this step
                   (``reward_mode="mean"``, the default; for envs where every agent receives the team
                   reward this is exactly that reward) or their **sum** (``reward_mode="sum"``)
terminated         every agent is done and none of them was truncated at this step
truncated          every agent is done and at least one was truncated (a time limit): SB3 bootstraps
info               ``agent_rewards`` (n,), ``alive`` (n,), ``action_masks`` (flat, when the env supplies
                   masks), ``state`` (the env's ``state()``, when it has one), ``agent_infos`` (the raw
                   per-agent infos) and every key that all agents report with one equal value (for
                   example ``episode_metrics`` or ``executed_steps``)
=================  ===============================================================================

Death masking: an agent that has terminated or left ``env.agents`` (or reports ``info["alive"] == 0``) keeps its row:
a zero observation, alive flag 0, its actions are ignored, and :meth:`TeamEnv.action_masks` allows only
option 0 for each of its sub-actions, so its tokens carry no gradient. An agent cut by a time limit keeps its
real final observation (the learner bootstraps from it).

SuperSuit is not used here on purpose: its ``MarkovVectorEnv`` (``pettingzoo_env_to_vec_env_v1``) stacks
agents the same way but resets itself when every agent is done and never sets truncation flags
(``docs/sb3_integration.md``, traps 2 and 6; pinned in ``tests/test_supersuit_traps.py``).
"""

from __future__ import annotations

import importlib
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from envs.masks import flat_mask, mask_slices

__all__ = ["TeamEnv", "make_team_env"]


def _agent_nvec(space: spaces.Space, agent: str) -> np.ndarray:
    """The sub-action sizes of one agent's action space.

    :param space: the agent's action space
    :param agent: the agent's name (for the error message)
    :return: a 1-D int64 array of sub-action sizes
    """
    if isinstance(space, spaces.Discrete):
        if int(space.start) != 0:
            raise ValueError(f"Agent {agent!r}: Discrete action spaces must start at 0, got start={space.start}.")
        return np.array([int(space.n)], dtype=np.int64)
    if isinstance(space, spaces.MultiDiscrete):
        if space.nvec.ndim != 1:
            raise ValueError(f"Agent {agent!r}: only 1-D MultiDiscrete action spaces are supported, got shape {space.shape}.")
        if np.any(space.start != 0):
            raise ValueError(f"Agent {agent!r}: MultiDiscrete action spaces must start at 0, got start={space.start}.")
        return np.asarray(space.nvec, dtype=np.int64)
    raise TypeError(
        f"Agent {agent!r} has a {type(space).__name__} action space; the team view (and MA2DBT) needs discrete "
        "sub-actions: Discrete or MultiDiscrete per agent."
    )


def _equal_values(values: list[Any]) -> bool:
    """Whether all values are equal (numpy arrays and dicts of them included).

    :param values: the values to compare
    :return: True when every value equals the first one
    """
    first = values[0]
    for value in values[1:]:
        if value is first:
            continue
        try:
            if isinstance(first, dict) and isinstance(value, dict):
                if first.keys() != value.keys() or not all(_equal_values([first[k], value[k]]) for k in first):
                    return False
            elif not bool(np.all(np.asarray(first == value))):
                return False
        except (TypeError, ValueError):
            return False
    return True


class TeamEnv(gym.Env):
    """A gymnasium view of a PettingZoo ``ParallelEnv`` whose agents share their spaces.

    :param par_env: the PettingZoo ``ParallelEnv`` (every agent with an equal observation space and an
        equal Discrete / MultiDiscrete action space)
    :param reward_mode: how the team reward is formed from the agents' rewards: ``"mean"`` or ``"sum"``
    :param check_finite: raise when the env returns NaN or infinite observations
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["human", "rgb_array"], "render_fps": 10}

    def __init__(self, par_env: Any, reward_mode: str = "mean", check_finite: bool = True) -> None:
        for attribute in ("possible_agents", "reset", "step", "observation_space", "action_space"):
            if not hasattr(par_env, attribute):
                raise TypeError(
                    f"TeamEnv needs a PettingZoo ParallelEnv, got {type(par_env).__name__} without `{attribute}`. "
                    "Wrap an AEC env with pettingzoo.utils.conversions.aec_to_parallel first."
                )
        if reward_mode not in ("mean", "sum"):
            raise ValueError(f"Unknown reward_mode {reward_mode!r}; choose 'mean' or 'sum'.")
        self.par_env = par_env
        self.reward_mode = reward_mode
        self.check_finite = check_finite
        self.possible_agents: list[str] = list(par_env.possible_agents)
        if not self.possible_agents:
            raise ValueError("The ParallelEnv has no agents.")
        self.n_agents = len(self.possible_agents)

        obs_spaces = [par_env.observation_space(a) for a in self.possible_agents]
        act_spaces = [par_env.action_space(a) for a in self.possible_agents]
        first = obs_spaces[0]
        if not isinstance(first, spaces.Box):
            raise TypeError(f"The team view needs Box observations per agent, got {type(first).__name__}.")
        for agent, space in zip(self.possible_agents, obs_spaces):
            if (
                not isinstance(space, spaces.Box)
                or space.shape != first.shape
                or not np.array_equal(space.low, first.low)
                or not np.array_equal(space.high, first.high)
            ):
                raise ValueError(
                    f"Agents must share one observation space: {self.possible_agents[0]!r} has {first}, {agent!r} has {space}."
                )
        self.nvec_agent = _agent_nvec(act_spaces[0], self.possible_agents[0])
        for agent, space in zip(self.possible_agents, act_spaces):
            nvec = _agent_nvec(space, agent)
            if not np.array_equal(nvec, self.nvec_agent):
                raise ValueError(
                    f"Agents must share one action space: {self.possible_agents[0]!r} has sub-actions "
                    f"{self.nvec_agent.tolist()}, {agent!r} has {nvec.tolist()}."
                )
        self._discrete_agents = isinstance(act_spaces[0], spaces.Discrete)
        self.n_sub = len(self.nvec_agent)
        self.obs_dim = int(np.prod(first.shape))

        low = np.broadcast_to(first.low.reshape(1, -1), (self.n_agents, self.obs_dim)).astype(np.float32)
        high = np.broadcast_to(first.high.reshape(1, -1), (self.n_agents, self.obs_dim)).astype(np.float32)
        self.observation_space = spaces.Box(low=low, high=high, dtype=np.float32)
        self.action_space = spaces.MultiDiscrete(np.tile(self.nvec_agent, self.n_agents))
        state_space = getattr(par_env, "state_space", None)
        self.state_space: spaces.Space | None = state_space if isinstance(state_space, spaces.Box) else None
        self.render_mode = getattr(par_env, "render_mode", None)
        # Advertise the wrapped env's render modes (check_env and make_vec_env rely on them).
        par_metadata = getattr(par_env, "metadata", None) or {}
        self.metadata = {**self.metadata, "render_modes": list(par_metadata.get("render_modes", []))}
        if "render_fps" in par_metadata:
            self.metadata["render_fps"] = par_metadata["render_fps"]

        self._alive = np.ones(self.n_agents, dtype=np.float32)
        self._mask_size = int(self.nvec_agent.sum())
        self._sub_slices = mask_slices(self.nvec_agent)
        self._masks = np.ones(int(self.nvec_agent.sum()) * self.n_agents, dtype=bool)
        self.provides_action_masks = False
        self._sub_of_flat = np.repeat(np.arange(self.n_sub * self.n_agents), np.tile(self.nvec_agent, self.n_agents))
        self._first_option = np.concatenate([[0], np.cumsum(np.tile(self.nvec_agent, self.n_agents))[:-1]])

    # ------------------------------------------------------------------ helpers
    def _stack_obs(self, obs: dict[str, Any]) -> np.ndarray:
        out = np.zeros((self.n_agents, self.obs_dim), dtype=np.float32)
        shape = (self.obs_dim,)
        for i, (agent, alive) in enumerate(zip(self.possible_agents, self._alive.tolist())):
            if alive > 0 and agent in obs:
                row = obs[agent]
                if type(row) is np.ndarray and row.shape == shape:
                    out[i] = row  # the common case: a flat row (float32 or not), cast on assignment
                else:
                    out[i] = np.asarray(row, dtype=np.float32).reshape(-1)
        if self.check_finite and not np.all(np.isfinite(out)):
            bad = [self.possible_agents[i] for i in np.where(~np.isfinite(out).all(axis=1))[0]]
            raise ValueError(f"The env returned NaN or infinite observations for agents {bad}.")
        return out

    def _update_alive_and_masks(self, infos: dict[str, dict[str, Any]], live: set[str]) -> None:
        """Alive flags and masks for the current observation.

        :param infos: the per-agent infos of this step
        :param live: the agents whose observation is real (at a time limit, the truncated agents still are)
        """
        size = self._mask_size
        masks = np.ones(size * self.n_agents, dtype=bool)
        for i, agent in enumerate(self.possible_agents):
            info = infos.get(agent, {})
            alive = agent in live and bool(info.get("alive", True))
            self._alive[i] = float(alive)
            block = slice(i * size, (i + 1) * size)
            if "action_mask" in info:
                mask = info["action_mask"]
                if type(mask) is tuple and len(mask) == self.n_sub:
                    # Gymnasium's form (envs/masks.py): one int8 array per sub-action; nonzero -> True on assignment
                    for part, sub in zip(mask, self._sub_slices):
                        if type(part) is not np.ndarray or part.shape != (sub.stop - sub.start,):
                            break
                        masks[block][sub] = part
                    else:
                        mask = None
                elif type(mask) is np.ndarray and mask.shape == (size,) and mask.dtype.kind in "biu":
                    masks[block] = mask  # a flat row (sb3-contrib's form), also accepted
                    mask = None
                if mask is not None:  # anything else: convert and check (a clear error on a wrong shape)
                    try:
                        masks[block] = flat_mask(mask, self.nvec_agent)
                    except ValueError as err:
                        raise ValueError(f"Agent {agent!r}: bad action_mask for {self.nvec_agent.tolist()}: {err}") from err
                self.provides_action_masks = True
            if not alive:
                masks[block] = False
                masks[block][self._first_option[i * self.n_sub : (i + 1) * self.n_sub] - i * size] = True
                self.provides_action_masks = True
        self._masks = masks

    def _team_info(self, infos: dict[str, dict[str, Any]], rewards: np.ndarray) -> dict[str, Any]:
        info: dict[str, Any] = {
            "agent_rewards": rewards,
            "alive": self._alive.copy(),
            "agent_infos": infos,
        }
        if self.provides_action_masks:
            info["action_masks"] = self._masks.copy()
        if callable(getattr(self.par_env, "state", None)):
            try:
                info["state"] = np.asarray(self.par_env.state(), dtype=np.float32)
            except NotImplementedError:
                pass
        reported = [i for i in infos.values() if isinstance(i, dict)]
        keys = set().union(*(i.keys() for i in reported)) if reported else set()
        for key in sorted(keys - {"action_mask", "alive"} - info.keys()):
            values = [i[key] for i in reported if key in i]
            if len(values) == len(reported) and _equal_values(values):
                info[key] = values[0]
        return info

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset the ParallelEnv.

        :param seed: the seed passed on to the ParallelEnv's ``reset``
        :param options: options passed on to the ParallelEnv's ``reset``
        :return: the stacked observation and the team info
        """
        super().reset(seed=seed)
        obs, infos = self.par_env.reset(seed=seed, options=options)
        self._update_alive_and_masks(infos, set(self.par_env.agents))
        return self._stack_obs(obs), self._team_info(infos, np.zeros(self.n_agents, dtype=np.float32))

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Step every live agent with its slice of the flat action.

        :param action: int array of shape ``(n_agents * n_sub,)`` (or ``(n_agents, n_sub)``), agent-major
        :return: observation, team reward, terminated, truncated, team info
        """
        flat = np.asarray(action)
        if flat.shape not in ((self.n_agents * self.n_sub,), (self.n_agents, self.n_sub)):
            raise ValueError(
                f"Expected an action of shape ({self.n_agents * self.n_sub},) ({self.n_agents} agents x {self.n_sub} "
                f"sub-actions), got shape {flat.shape}."
            )
        if not np.issubdtype(flat.dtype, np.integer):
            if not np.all(np.equal(np.mod(flat, 1), 0)):
                raise ValueError(f"Actions must be integers, got {flat.dtype} values {flat.reshape(-1).tolist()}.")
        per_agent = flat.reshape(self.n_agents, self.n_sub).astype(np.int64)
        bad = (per_agent < 0) | (per_agent >= self.nvec_agent)
        if bad.any():
            i, j = map(int, np.argwhere(bad)[0])
            raise ValueError(
                f"Action {per_agent[i, j]} of agent {self.possible_agents[i]!r}, sub-action {j}, is outside "
                f"[0, {self.nvec_agent[j] - 1}]."
            )
        live = set(self.par_env.agents)
        if self._discrete_agents:
            actions = {agent: int(a) for agent, a in zip(self.possible_agents, per_agent[:, 0].tolist()) if agent in live}
        else:
            # Rows of the fresh per_agent array: every agent gets its own (non-overlapping) action array.
            actions = {agent: row for agent, row in zip(self.possible_agents, per_agent) if agent in live}
        obs, rewards, terminations, truncations, infos = self.par_env.step(actions)
        agent_rewards = np.array([float(rewards.get(agent, 0.0)) for agent in self.possible_agents], dtype=np.float32)
        received = np.array([float(r) for r in rewards.values()], dtype=np.float64)
        if received.size:
            # np.mean / np.sum of the list, without their Python wrappers (the same reduction).
            total = np.add.reduce(received)
            reward = float(total / received.size) if self.reward_mode == "mean" else float(total)
        else:
            reward = 0.0
        stepped = list(actions)
        # Agents that terminated are dead from now on; agents cut by a time limit keep their real final
        # observation, which the learner bootstraps from.
        self._update_alive_and_masks(infos, {a for a in stepped if not terminations.get(a, False)})
        all_done = all(bool(terminations.get(a, False)) or bool(truncations.get(a, False)) for a in stepped)
        all_done = all_done or not self.par_env.agents
        truncated = all_done and any(bool(truncations.get(a, False)) for a in stepped)
        terminated = all_done and not truncated
        return self._stack_obs(obs), reward, terminated, truncated, self._team_info(infos, agent_rewards)

    def action_masks(self) -> np.ndarray:
        """The valid options of the current step, flat over agents and sub-actions (sb3-contrib's convention).

        :return: bool array of length ``n_agents * sum(nvec_agent)``
        """
        return self._masks.copy()

    def render(self) -> Any:
        """Render the ParallelEnv (its ``render_mode``)."""
        return self.par_env.render()

    def close(self) -> None:
        """Close the ParallelEnv."""
        self.par_env.close()


def make_team_env(
    module: str,
    steps_per_decision: int = 1,
    composite: str = "split",
    discount: float = 1.0,
    reward_mode: str = "mean",
    **env_kwargs: Any,
) -> TeamEnv:
    """Build ``<module>.parallel_env(**env_kwargs)`` and return its team view (the gymnasium entry point).

    :param module: the module whose ``parallel_env`` builds the ParallelEnv, e.g. ``"envs.go_together"``
    :param steps_per_decision: k primitive steps decided at once (the composite-action wrapper; 1 = none)
    :param composite: ``"split"`` (k sub-actions per agent) or ``"product"`` (one option over n**k)
    :param discount: discount applied to the rewards inside one k-step chunk
    :param reward_mode: how the team reward is formed (see :class:`TeamEnv`)
    :param env_kwargs: keyword arguments of the ParallelEnv (``render_mode`` included)
    :return: the team view
    """
    if env_kwargs.get("render_mode", "unset") is None:
        env_kwargs.pop("render_mode")
    try:
        par_env = importlib.import_module(module).parallel_env(**env_kwargs)
    except (ValueError, AssertionError) as error:
        if "render_mode" in env_kwargs and "render" in str(error).lower():
            # A TypeError lets SB3's make_vec_env (which asks for render_mode="rgb_array") retry without it.
            raise TypeError(f"{module} does not support render_mode={env_kwargs['render_mode']!r}: {error}") from error
        raise
    if steps_per_decision != 1 or composite != "split":
        from envs.composite import CompositeActionWrapper

        par_env = CompositeActionWrapper(
            par_env, steps_per_decision=steps_per_decision, composite=composite, discount=discount
        )
    return TeamEnv(par_env, reward_mode=reward_mode)
