"""SuperSuit's PettingZoo → SB3 recipe, with its traps fixed (``docs/sb3_integration.md``, "SuperSuit → SB3: the traps").

The ecosystem's standard way to train one shared policy for every agent with SB3 is
``ss.concat_vec_envs_v1(ss.pettingzoo_env_to_vec_env_v1(par_env), n_copies, base_class="stable_baselines3")``:
a VecEnv with one slot per agent, slot = copy · n_agents + agent index (``possible_agents`` order).
As SuperSuit 3.11.0 ships it, five things go wrong; :func:`make_supersuit_vec_env` builds the same
pipeline with two small wrappers around it that fix them (``tests/test_supersuit_traps.py`` shows each
raw failure and its fix):

1. **seeding crashes** — ``PPO(seed=…)``, ``venv.seed()`` and ``venv.reset(seed=…)`` raise
   ``AttributeError`` (``ConcatVecEnv`` has no ``seed``). :class:`SuperSuitVecEnv` implements ``seed`` and
   applies the seed at the next reset.
2. **no truncation flag** — ``info["TimeLimit.truncated"]`` is never set, so SB3 treats time limits as true
   ends and never bootstraps. :class:`SuperSuitVecEnv` reads terminations and truncations separately
   from the gymnasium-level vector env and sets the flag.
3. **attributes** — ``get_attr()`` raises; SuperSuit reads ``par_env.unwrapped.render_mode`` and
   raises when the env has none; with ``num_cpus > 1`` the render mode is lost (``None``).
   :class:`SuperSuitParallelEnv` (its own ``unwrapped``) always has a ``render_mode``;
   :class:`SuperSuitVecEnv` keeps the env's render mode and answers ``get_attr`` / ``set_attr`` /
   ``env_method`` for in-process copies (``num_cpus`` ≤ 1) and raises a clear error otherwise.
4. **black death** — agents that leave early need ``ss.black_death_v3``, which tests
   ``terminations & truncations`` instead of OR: the real last step is not flagged done and one extra
   all-zero step runs. :class:`SuperSuitParallelEnv` does black death itself (zero observation and reward
   for agents that have left, every slot alive until the team's episode ends) and flags the real last
   step: ``terminated`` for agents that terminated, ``truncated`` for those cut by the time limit.
5. **seed collisions** — with ``num_cpus > 1`` process i holds k copies and copy j of it is reset with
   seed s + i + j, so copies get [s, s+1, s+1, s+2]: two copies run identical trajectories.
   :class:`SuperSuitParallelEnv` recovers its copy's global index c = i·k + j (j from a counter carried in
   the reset options, which every copy of one process receives in order) and reseeds itself with s + c.

Trap 6 (minibatches shuffle slots, so a joint team policy cannot train on this layout; episode
statistics are per agent) is by design: this layout is for independent learners (IPPO).
"""

from __future__ import annotations

import importlib
from typing import Any

import gymnasium as gym
import numpy as np
import supersuit as ss
from gymnasium import spaces
from pettingzoo import ParallelEnv
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper, VecMonitor
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvObs, VecEnvStepReturn

__all__ = ["SuperSuitParallelEnv", "SuperSuitVecEnv", "make_parallel_env", "make_supersuit_vec_env"]

#: The reset-options key that carries the copy counter of trap 5's fix.
COPY_RANK_KEY = "_sb3_ma2dbt_copy_rank"


class CopyRank:
    """The counter of trap 5's fix: every copy of one process draws the next rank at a seeded reset.

    :param base_seed: the seed s the VecEnv was seeded with
    :param copies_per_process: k, copies held by each SuperSuit process
    """

    def __init__(self, base_seed: int, copies_per_process: int) -> None:
        self.base_seed = int(base_seed)
        self.copies_per_process = int(copies_per_process)
        self.next_rank = 0

    def draw(self) -> int:
        """The next copy's rank j inside its process."""
        rank = self.next_rank
        self.next_rank += 1
        return rank


class SuperSuitParallelEnv(ParallelEnv):
    """A ParallelEnv adapter for SuperSuit's vector envs: black death done right, distinct seeds, a render mode.

    :param env: the PettingZoo ParallelEnv (agents with equal Box observation spaces)
    """

    def __init__(self, env: ParallelEnv) -> None:
        self.env = env
        self.possible_agents = list(env.possible_agents)
        self.agents: list[str] = []
        self.metadata = dict(getattr(env, "metadata", {}))
        self.render_mode = getattr(env, "render_mode", None)
        for agent in self.possible_agents:
            if not isinstance(env.observation_space(agent), spaces.Box):
                raise TypeError(
                    f"IPPO over SuperSuit needs Box observations per agent (black death zeroes them); agent {agent!r} "
                    f"has {env.observation_space(agent)}."
                )
        self._ended: dict[str, str] = {}
        self.last_seed: int | None = None

    def observation_space(self, agent: str) -> spaces.Space:
        """The agent's observation space."""
        return self.env.observation_space(agent)

    def action_space(self, agent: str) -> spaces.Space:
        """The agent's action space."""
        return self.env.action_space(agent)

    def state(self) -> np.ndarray:
        """The wrapped env's global state."""
        return self.env.state()

    def _zeros(self, agent: str) -> np.ndarray:
        space = self.env.observation_space(agent)
        return np.zeros(space.shape, dtype=space.dtype)

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[dict, dict]:
        """Reset; a seed with a :class:`CopyRank` in the options becomes s + this copy's global index.

        :param seed: the seed SuperSuit passes on (s + process index + rank in process)
        :param options: reset options (the copy counter is removed before they reach the env)
        :return: observations and infos of every possible agent
        """
        if options is not None and COPY_RANK_KEY in options:
            options = dict(options)
            rank: CopyRank = options.pop(COPY_RANK_KEY)
            j = rank.draw()
            if seed is not None:
                process = seed - rank.base_seed - j
                seed = rank.base_seed + process * rank.copies_per_process + j
            options = options or None
        self.last_seed = seed
        obs, infos = self.env.reset(seed=seed, options=options)
        self.agents = list(self.possible_agents)
        self._ended = {}
        obs = {a: obs[a] if a in obs else self._zeros(a) for a in self.possible_agents}
        infos = {a: dict(infos.get(a, {})) for a in self.possible_agents}
        return obs, infos

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        """Step the agents still in the env; the others get a zero observation and reward (black death).

        :param actions: one action per possible agent (those of agents that have left are ignored)
        :return: observations, rewards, terminations, truncations and infos of every possible agent
        """
        live = list(self.env.agents)
        obs, rewards, terms, truncs, infos = self.env.step({a: actions[a] for a in live})
        for agent in live:
            if terms.get(agent, False):  # a true end wins over a time limit at the same step (gymnasium's rule)
                self._ended[agent] = "terminated"
            elif truncs.get(agent, False):
                self._ended[agent] = "truncated"
        team_done = not self.env.agents or all(a in self._ended for a in live)
        out_terms = {a: team_done and self._ended.get(a, "terminated") == "terminated" for a in self.possible_agents}
        out_truncs = {a: team_done and self._ended.get(a) == "truncated" for a in self.possible_agents}
        out_obs = {a: obs[a] if a in obs else self._zeros(a) for a in self.possible_agents}
        out_rewards = {a: float(rewards.get(a, 0.0)) for a in self.possible_agents}
        out_infos = {a: dict(infos.get(a, {})) for a in self.possible_agents}
        if team_done:
            self.agents = []
        return out_obs, out_rewards, out_terms, out_truncs, out_infos

    def render(self) -> Any:
        """Render the wrapped env."""
        return self.env.render()

    def close(self) -> None:
        """Close the wrapped env."""
        self.env.close()


def _check_finite(obs: Any) -> None:
    """Refuse NaN or infinite observations with the slots that hold them (as the team view does)."""
    array = np.asarray(obs)
    if array.dtype.kind == "f" and not np.all(np.isfinite(array)):
        bad = np.flatnonzero(~np.isfinite(array.reshape(len(array), -1)).all(axis=1)).tolist()
        raise ValueError(f"The env returned NaN or infinite observations in slots {bad} (slot = copy · n_agents + agent).")


class SuperSuitVecEnv(VecEnvWrapper):
    """The SB3 face of SuperSuit's ``concat_vec_envs_v1``: seeding, truncation flags, attributes (traps 1–3).

    :param venv: what ``ss.concat_vec_envs_v1(..., base_class="stable_baselines3")`` returned
    :param n_agents: agents per copy
    :param copies_per_process: copies held by each SuperSuit process (all copies when in-process)
    :param render_mode: the ParallelEnv's render mode
    """

    def __init__(self, venv: VecEnv, n_agents: int, copies_per_process: int, render_mode: str | None) -> None:
        self.inner = venv.venv  # the gymnasium-level ConcatVecEnv or ProcConcatVec
        self.n_agents = n_agents
        self.copies_per_process = copies_per_process
        self._render_mode = render_mode
        self._pending_seed: int | None = None
        super().__init__(venv)
        self.render_mode = render_mode

    # ---------------------------------------------------------------- traps 1 and 2
    def seed(self, seed: int | None = None) -> list[int | None]:  # type: ignore[override]
        """Seed the copies at the next reset: copy c (slots c·n … c·n + n − 1) gets ``seed + c``.

        :param seed: the base seed (None: leave the copies' generators as they are)
        :return: the seed of every slot
        """
        self._pending_seed = seed
        n_copies = self.num_envs // self.n_agents
        return [None if seed is None else seed + c for c in range(n_copies) for _ in range(self.n_agents)]

    def reset(self) -> VecEnvObs:
        """Reset every copy (seeded when :meth:`seed` was called since the last reset).

        :return: the observations of every slot
        """
        if self._pending_seed is None:
            obs, infos = self.inner.reset()
        else:
            rank = CopyRank(self._pending_seed, self.copies_per_process)
            obs, infos = self.inner.reset(seed=self._pending_seed, options={COPY_RANK_KEY: rank})
            self._pending_seed = None
        self.reset_infos = list(infos)
        _check_finite(obs)
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        """Send the slots' actions.

        :param actions: one action per slot
        """
        self.inner.step_async(actions)

    def step_wait(self) -> VecEnvStepReturn:
        """Step, with ``info["TimeLimit.truncated"]`` set on every slot that ended.

        :return: observations, rewards, dones, infos
        """
        obs, rewards, terms, truncs, infos = self.inner.step_wait()
        _check_finite(obs)
        terms, truncs = np.asarray(terms, dtype=bool), np.asarray(truncs, dtype=bool)
        dones = terms | truncs
        infos = list(infos)
        for i in np.flatnonzero(dones):
            infos[i] = dict(infos[i])
            infos[i]["TimeLimit.truncated"] = bool(truncs[i] and not terms[i])
        return obs, np.asarray(rewards, dtype=np.float32), dones, infos

    # ---------------------------------------------------------------- trap 3
    def _copies(self) -> list[Any]:
        vec_envs = getattr(self.inner, "vec_envs", None)
        if vec_envs is None:
            raise AttributeError(
                "The SuperSuit copies run in other processes (num_cpus > 1); SuperSuit offers no channel to their "
                "attributes. Use num_cpus=0 to reach them."
            )
        return [copy.par_env.env for copy in vec_envs]

    def _slot_envs(self, indices: VecEnvIndices) -> list[Any]:
        copies = self._copies()
        return [copies[i // self.n_agents] for i in self._get_indices(indices)]

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """An attribute of the ParallelEnv behind each slot (``render_mode`` also across processes).

        :param attr_name: the attribute
        :param indices: slots (None: all)
        :return: one value per slot
        """
        if attr_name == "render_mode":
            return [self._render_mode for _ in self._get_indices(indices)]
        return [getattr(env, attr_name) for env in self._slot_envs(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set an attribute of the ParallelEnv behind each slot.

        :param attr_name: the attribute
        :param value: its new value
        :param indices: slots (None: all)
        """
        for env in self._slot_envs(indices):
            setattr(env, attr_name, value)

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any
    ) -> list[Any]:
        """Call a method of the ParallelEnv behind each slot.

        :param method_name: the method
        :param method_args: its positional arguments
        :param indices: slots (None: all)
        :param method_kwargs: its keyword arguments
        :return: one result per slot
        """
        return [getattr(env, method_name)(*method_args, **method_kwargs) for env in self._slot_envs(indices)]

    def has_attr(self, attr_name: str) -> bool:
        """Whether the ParallelEnvs have this attribute (False across processes).

        :param attr_name: the attribute
        :return: True when present
        """
        try:
            return hasattr(self._copies()[0], attr_name)
        except AttributeError:
            return attr_name == "render_mode"

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        """PettingZoo envs are not gymnasium-wrapped.

        :param wrapper_class: the wrapper
        :param indices: slots (None: all)
        :return: False per slot
        """
        return [False for _ in self._get_indices(indices)]

    def close(self) -> None:
        """Close every copy (and the SuperSuit processes)."""
        self.inner.close()


def make_parallel_env(env: ParallelEnv | str, env_kwargs: dict[str, Any] | None = None) -> ParallelEnv:
    """A ParallelEnv from itself or from a registered id of :mod:`envs` (``envs.ENV_MODULES``).

    :param env: a ParallelEnv, or an id such as ``"FireFighter-v0"``
    :param env_kwargs: keyword arguments of ``parallel_env`` (only with an id)
    :return: the ParallelEnv
    """
    if isinstance(env, str):
        import envs

        if env not in envs.ENV_MODULES:
            raise ValueError(f"{env!r} is not an env id of this package; choose one of {sorted(envs.ENV_MODULES)}.")
        return importlib.import_module(envs.ENV_MODULES[env]).parallel_env(**(env_kwargs or {}))
    if env_kwargs:
        raise ValueError("env_kwargs only apply to an env id; the ParallelEnv is already built.")
    if isinstance(env, gym.Env) or not all(hasattr(env, a) for a in ("possible_agents", "reset", "step", "observation_space")):
        raise TypeError(
            f"IPPO needs a PettingZoo ParallelEnv or one of this package's env ids, got {type(env).__name__}. "
            "A team view (TeamEnv) has its ParallelEnv in `.par_env`."
        )
    return env


def make_supersuit_vec_env(
    env: ParallelEnv | str,
    n_copies: int = 4,
    num_cpus: int = 0,
    env_kwargs: dict[str, Any] | None = None,
    monitor: bool = True,
) -> VecEnv:
    """SuperSuit's recipe with the traps fixed: one slot per agent of each copy, slot = copy · n_agents + agent.

    :param env: a PettingZoo ParallelEnv or a registered id of :mod:`envs`
    :param n_copies: copies of the env
    :param num_cpus: SuperSuit processes (0 or 1: all copies in this process)
    :param env_kwargs: keyword arguments of ``parallel_env`` (only with an id)
    :param monitor: wrap in ``VecMonitor`` (per-slot episode statistics for SB3's logs)
    :return: the SB3 VecEnv
    """
    if n_copies < 1 or num_cpus < 0:
        raise ValueError(f"n_copies must be ≥ 1 and num_cpus ≥ 0, got {n_copies} and {num_cpus}.")
    par_env = SuperSuitParallelEnv(make_parallel_env(env, env_kwargs))
    markov = ss.pettingzoo_env_to_vec_env_v1(par_env)
    venv = ss.concat_vec_envs_v1(markov, n_copies, num_cpus=num_cpus, base_class="stable_baselines3")
    processes = min(num_cpus, n_copies)
    copies_per_process = n_copies if processes <= 1 else -(-n_copies // processes)
    out: VecEnv = SuperSuitVecEnv(venv, len(par_env.possible_agents), copies_per_process, par_env.render_mode)
    return VecMonitor(out) if monitor else out
