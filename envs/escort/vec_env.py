"""EscortVecEnv: many escort missions as one Stable-Baselines3 ``VecEnv`` of team views, stepped in one C call.

``EscortVecEnv(n_envs, seed=None, with_state=False, **env_kwargs)`` holds ``n_envs`` copies of
:class:`envs.escort.env.EscortEnv` (``env_kwargs`` are its arguments: ``n_agents``, ``level``, ``variant``, ``fast``,
``max_cycles``, any scenario field) and gives SB3 what ``make_vec_env("EscortEnv-v0", n_envs, seed, env_kwargs=...)``
gives it (SB3's ``DummyVecEnv`` of :class:`sb3_ma2dbt.team_env.TeamEnv` copies), with the same trajectories on the
same seeds, at a fraction of the cost:

=================  ===============================================================================================
observation        ``(n_envs, n_agents, obs_dim)`` float32, the team view's ``Box(n_agents, obs_dim)`` per copy
action             ``(n_envs, n_agents * n_sub)`` ints, agent-major (agent 0's sub-actions, then agent 1's, ...): the
                   team view's ``MultiDiscrete``; ``(n_envs, n_agents, n_sub)`` is accepted too
reward             ``(n_envs,)`` float32: the team reward, the mean of the agents' (equal) rewards, as the team view
done               terminated or truncated; a done copy is reset at once (its next observation is the reset one)
info               ``agent_rewards`` (n,), ``alive`` (n,), ``action_masks`` (flat, bool), ``TimeLimit.truncated``
                   (truncated and not terminated); at an episode's end ``episode_metrics`` and
                   ``terminal_observation``; ``state`` (the copy's ``EscortEnv.state()``) only while ``with_state``
=================  ===============================================================================================

Death masking as in the team view: a destroyed UAV keeps its row with a zero observation, ``alive`` 0 and a mask
allowing only option 0 of each sub-action; at a termination (success, or every UAV lost) every agent counts as done:
the terminal observation is all zeros, ``alive`` all 0 and every mask allows only option 0. At a time limit the real
final observation is kept (the learner bootstraps from it). The team view's ``agent_infos`` (the raw per-agent infos:
their ``action_mask`` and ``alive`` are ``action_masks`` and ``alive``) is left out. Episode returns and lengths
(``info["episode"]``, which ``make_vec_env``'s ``Monitor`` adds) come from SB3's ``VecMonitor``:
``VecMonitor(EscortVecEnv(...))``.

The global state costs time, so it is built only while ``with_state`` is true: pass ``with_state=True``, set
``venv.with_state = True`` or call ``venv.set_attr("with_state", True)`` (what a critic that needs it does);
``env_method("state")`` gives the current states whatever the flag.

Speed. With the compiled step (:mod:`envs.escort.fast_step`, the default when a C compiler is found) a vec step is:
the copies' uniforms from each copy's own generator (one numpy call per copy, in the order a single env draws
them), one C call that runs phase 0 of every copy, the bearing noises of the copies that captured something, one C
call that runs the rest of every copy's step (the rare copies in which a radar joins the threat ranking finish in
numpy and one more C call each), then the batch outputs, built from arrays that the C code writes in place (each
copy's actions, observations, masks and scalars are rows of the vec env's arrays). Without a compiler every copy runs
the numpy step (one warning, as ``EscortEnv`` gives). The copies' Python-side scalars (``t``, ``point_safe``, ...) are
brought up to date only when something reads them through ``get_attr`` / ``env_method`` or at an episode's end; step
or reset a copy only through the vec env.

``EscortVecEnv`` is reached lazily (``from envs.escort import EscortVecEnv``): SB3's ``VecEnv`` loads torch, and
``import envs.escort`` stays light.
"""

from __future__ import annotations

import functools
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvStepReturn

from envs.escort import fast_step
from envs.escort.env import EscortEnv
from envs.escort.reward import TERMS, team_reward

__all__ = ["EscortVecEnv"]

_S_TERMINATED = fast_step._S.index("TERMINATED")
_S_TRUNCATED = fast_step._S.index("TRUNCATED")


class EscortVecEnv(VecEnv):
    """``n_envs`` escort missions as one SB3 ``VecEnv`` of team views (see the module docstring).

    :param n_envs: number of copies, >= 1
    :param seed: the seed of the first ``reset``: copy ``i`` gets ``seed + i`` (as ``make_vec_env``); None: fresh
        entropy. :meth:`seed` sets it again for the next ``reset``
    :param with_state: put each copy's global state in ``info["state"]`` (the critics of MA2DBT's baselines and
        MAPPO need it; it costs time)
    :param env_kwargs: arguments of :class:`envs.escort.env.EscortEnv` (``render_mode`` ``None`` or ``"rgb_array"``)
    """

    #: Attributes of the team view that every copy shares (``get_attr`` answers them from the vec env itself).
    TEAM_ATTRIBUTES = frozenset(
        "possible_agents n_agents nvec_agent n_sub obs_dim state_space provides_action_masks with_state reward_mode "
        "render_mode".split()
    )

    def __init__(self, n_envs: int, seed: int | None = None, with_state: bool = False, **env_kwargs: Any) -> None:
        if not isinstance(n_envs, (int, np.integer)) or n_envs < 1:
            raise ValueError(f"n_envs must be an integer >= 1, got {n_envs!r}")
        if env_kwargs.get("render_mode") == "human":
            raise ValueError(
                "EscortVecEnv supports render_mode=None or 'rgb_array'; with 'rgb_array', VecEnv.render('human') "
                "shows the tiled maps"
            )
        self.envs: list[EscortEnv] = [EscortEnv(**env_kwargs) for _ in range(int(n_envs))]
        first = self.envs[0]
        n, k = first.n_agents, int(first.nvec.size)
        width = int(first._offsets[-1])
        self.possible_agents: list[str] = list(first.possible_agents)
        self.n_agents = n
        self.nvec_agent = first.nvec.copy()
        self.n_sub = k
        self.obs_dim = first.obs_dim
        self.state_space: spaces.Box = first.state_space
        self.provides_action_masks = True
        self.reward_mode = "mean"
        self.render_mode = first.render_mode
        self.with_state = bool(with_state)
        box = first.observation_space(self.possible_agents[0])
        low = np.broadcast_to(box.low.reshape(1, -1), (n, self.obs_dim)).astype(np.float32)
        high = np.broadcast_to(box.high.reshape(1, -1), (n, self.obs_dim)).astype(np.float32)
        observation_space = spaces.Box(low=low, high=high, dtype=np.float32)
        action_space = spaces.MultiDiscrete(np.tile(self.nvec_agent, n))

        count = len(self.envs)
        self._act = np.zeros((count, n, k), dtype=np.int64)
        self._obs = np.zeros((count, n, self.obs_dim), dtype=np.float32)
        self._mask = np.zeros((count, n, width), dtype=np.int8)
        self._mask_flat = self._mask.reshape(count, n * width).view(np.bool_)  # C writes 0/1
        self._nvec_unsigned = self.nvec_agent.astype(np.uint64)
        self._alive_col = int(first.obs_layout["alive"])
        dead = np.zeros((n, width), dtype=bool)
        dead[:, first._offsets[:-1]] = True
        self._dead_mask = dead.reshape(-1)
        self._fast = all(env.fast for env in self.envs)
        if self._fast:
            self._lib = fast_step.load_library()
            self._s = np.zeros((count, len(fast_step._S)), dtype=np.int64)
            self._sd = np.zeros((count, len(fast_step._SD)), dtype=np.float64)
            for i, env in enumerate(self.envs):
                env._fast.share(self._act[i], self._obs[i], self._mask[i], self._s[i], self._sd[i])  # type: ignore[union-attr]
        else:
            self._term = np.zeros(count, dtype=bool)
            self._trunc = np.zeros(count, dtype=bool)
        self._reward = np.zeros(count)
        self._terms = np.zeros((count, len(TERMS)))  # the last step's reward terms, kept past a done copy's reset
        self._reward_weights = first._reward_weights
        self._tables: np.ndarray | None = None
        self._ret = np.zeros(count, dtype=np.int64)
        self._stale = np.zeros(count, dtype=bool)
        self._actions: np.ndarray | None = None
        self._started = False
        super().__init__(count, observation_space, action_space)
        if seed is not None:
            self.seed(seed)

    # ------------------------------------------------------------------ SB3 VecEnv API
    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Seeds for the next :meth:`reset`: copy ``i`` gets ``seed + i`` (SB3's rule); the action space gets ``seed``.

        :param seed: the first copy's seed; None draws one
        :return: the copies' seeds
        """
        seeds = super().seed(seed)
        self.action_space.seed(seeds[0])
        return seeds

    def reset(self) -> np.ndarray:
        """Reset every copy (with the seeds of :meth:`seed` or the constructor, used once, as ``DummyVecEnv``).

        :return: the observations ``(n_envs, n_agents, obs_dim)``; ``reset_infos`` holds the infos
        """
        for i, env in enumerate(self.envs):
            options = self._options[i] or None
            obs, _ = env.reset(seed=self._seeds[i], options=options)
            self._write_reset(i, obs)
        self._reset_seeds()
        self._reset_options()
        if self._fast and self._tables is None:
            self._tables = np.array([env._fast.table_address for env in self.envs], dtype=np.int64)  # type: ignore[union-attr]
            # Raw addresses for the C calls (an array's .ctypes costs microseconds per use).
            self._tables_ptr = int(self._tables.ctypes.data)
            self._ret_ptr = int(self._ret.ctypes.data)
            self._state_buf = np.zeros((self.num_envs, int(self.state_space.shape[0])), dtype=np.float32)
            self._state_ptr = int(self._state_buf.ctypes.data)
        self._stale[:] = False
        self._started = True
        states = self._states(range(self.num_envs)) if self.with_state else None
        self.reset_infos = [self._reset_info(i, states) for i in range(self.num_envs)]
        return self._obs.copy()

    def step_async(self, actions: np.ndarray) -> None:
        """Store the actions of the next :meth:`step_wait`.

        :param actions: ``(n_envs, n_agents * n_sub)`` (or ``(n_envs, n_agents, n_sub)``) integers
        """
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        """Step every copy, reset the copies that are done.

        :return: observations, team rewards (float32), dones, infos (see the module docstring)
        :raises RuntimeError: before the first :meth:`reset`
        :raises ValueError: for actions of the wrong shape, non-integral or outside the action space
        """
        if self._actions is None:
            raise RuntimeError("step_wait() without step_async(); call step(actions)")
        if not self._started:
            raise RuntimeError("step() called before reset(); call reset() first")
        self._check_actions(self._actions)
        self._actions = None
        if self._fast:
            terminated, truncated = self._step_compiled()
        else:
            terminated, truncated = self._step_numpy()
        dones = terminated | truncated
        n = self.n_agents
        # The team view's reward: the mean of the agents' rewards (all equal here), computed as it computes it.
        reward = np.add.reduce(np.repeat(self._reward[:, None], n, axis=1), axis=1) / n
        agent_rewards = np.repeat(self._reward.astype(np.float32)[:, None], n, axis=1)
        alive = self._obs[:, :, self._alive_col].copy()
        masks = self._mask_flat.copy()
        done_idx = np.flatnonzero(dones).tolist()
        for i in done_idx:
            if terminated[i]:  # every agent is done: dead rows, as the team view
                self._obs[i] = 0.0
                alive[i] = 0.0
                masks[i] = self._dead_mask
        states = self._states(range(self.num_envs)) if self.with_state else None
        limit = (truncated & ~terminated).tolist()
        if states is None:
            infos = [
                {"agent_rewards": r, "alive": a, "action_masks": m, "TimeLimit.truncated": t}
                for r, a, m, t in zip(agent_rewards, alive, masks, limit)
            ]
        else:
            infos = [
                {"agent_rewards": r, "alive": a, "action_masks": m, "state": s, "TimeLimit.truncated": t}
                for r, a, m, s, t in zip(agent_rewards, alive, masks, states, limit)
            ]
        for i in done_idx:
            env = self.envs[i]
            self._sync(i)
            infos[i]["episode_metrics"] = env.episode_metrics()
            infos[i]["terminal_observation"] = self._obs[i].copy()
            env.agents = []
            obs, _ = env.reset()
            self._write_reset(i, obs)
            self.reset_infos[i] = self._reset_info(i, self._states([i]) if self.with_state else None, row=0)
        return self._obs.copy(), reward.astype(np.float32), dones, infos

    def close(self) -> None:
        """Close every copy."""
        for env in self.envs:
            env.close()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """An attribute of each copy's team view: the team attributes (``TEAM_ATTRIBUTES``, ``observation_space``
        and ``action_space`` of one copy), ``par_env`` (the copy's ``EscortEnv``, its scalars brought up to date),
        the methods ``action_masks`` and ``state``, else the ``EscortEnv`` copy's attribute.

        :param attr_name: the attribute
        :param indices: the copies (None: all)
        :return: one value per copy
        :raises AttributeError: if the copies have no such attribute
        """
        idx = list(self._get_indices(indices))
        if attr_name in self.TEAM_ATTRIBUTES or attr_name in ("observation_space", "action_space"):
            value = getattr(self, attr_name)
            return [value for _ in idx]
        if attr_name == "par_env":
            self._sync_many(idx)
            return [self.envs[i] for i in idx]
        if attr_name in ("action_masks", "state"):
            return [functools.partial(getattr(self, f"_copy_{attr_name}"), i) for i in idx]
        self._sync_many(idx)
        return [getattr(self.envs[i], attr_name) for i in idx]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set ``with_state`` (for every copy at once), or an attribute of ``EscortEnv`` copies.

        :param attr_name: the attribute
        :param value: its new value
        :param indices: the copies (None: all)
        :raises ValueError: for ``with_state`` on only some copies
        :raises AttributeError: for the other team attributes (fixed by the constructor)
        """
        idx = list(self._get_indices(indices))
        if attr_name == "with_state":
            if sorted(idx) != list(range(self.num_envs)):
                raise ValueError("with_state applies to every copy of an EscortVecEnv at once; set it with indices=None")
            self.with_state = bool(value)
            return
        if attr_name in self.TEAM_ATTRIBUTES or attr_name in ("observation_space", "action_space", "par_env"):
            raise AttributeError(f"{attr_name!r} is fixed by the EscortVecEnv's constructor")
        self._sync_many(idx)
        for i in idx:
            setattr(self.envs[i], attr_name, value)

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any
    ) -> list[Any]:
        """Call a method of each copy: ``action_masks`` and ``state`` of the team view, else the ``EscortEnv``'s.

        :param method_name: the method
        :param method_args: its positional arguments
        :param indices: the copies (None: all)
        :param method_kwargs: its keyword arguments
        :return: one result per copy
        :raises ValueError: for ``reset`` and ``step`` (use the vec env's own, which keep the copies in step)
        """
        idx = list(self._get_indices(indices))
        if method_name in ("action_masks", "state"):
            return [getattr(self, f"_copy_{method_name}")(i, *method_args, **method_kwargs) for i in idx]
        if method_name in ("reset", "step"):
            raise ValueError(f"env_method({method_name!r}) would put a copy out of step; use EscortVecEnv.{method_name}()")
        self._sync_many(idx)
        return [getattr(self.envs[i], method_name)(*method_args, **method_kwargs) for i in idx]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        """No copy is wrapped (they are bare ParallelEnvs).

        :param wrapper_class: the wrapper asked about
        :param indices: the copies (None: all)
        :return: False for each copy
        """
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        """Each copy's map (``render_mode="rgb_array"``), for ``VecEnv.render``.

        :return: one image per copy (None each without ``rgb_array``)
        """
        if self.render_mode != "rgb_array":
            warnings.warn(f"The render mode is {self.render_mode}; pass render_mode='rgb_array' to get images.", stacklevel=2)
            return [None for _ in self.envs]
        self._sync_many(range(self.num_envs))
        return [env.render() for env in self.envs]

    # ------------------------------------------------------------------ masks and states
    def action_masks(self) -> np.ndarray:
        """The valid options of every copy's current step (sb3-contrib's convention, flat over agents and sub-actions).

        :return: ``(n_envs, n_agents * sum(nvec_agent))`` bool
        """
        return self._mask_flat.copy()

    def reward_terms(self, weighted: bool = False) -> np.ndarray:
        """What each copy's team reward of the last step is made of (thesis 3.2.3; ``envs/escort/reward.py``).

        A copy that was done at that step reports its final step's terms, not those of its reset.

        :param weighted: multiply each term by its weight (``reward_*`` of the scenario), so that a row sums to
            the copy's team reward
        :return: ``(n_envs, len(TERMS))`` float64 in :data:`envs.escort.reward.TERMS` order (``closing_km``, ``hold``,
            ``jam``, ``recon``, ``safe``, ``losses``, ``success``); zeros before the first step
        """
        return self._terms * self._reward_weights if weighted else self._terms.copy()

    def states(self) -> np.ndarray:
        """Every copy's global state now (``EscortEnv.state()``), whatever ``with_state``.

        :return: ``(n_envs, state_dim)`` float32
        """
        return self._states(range(self.num_envs))

    def _copy_action_masks(self, i: int) -> np.ndarray:
        return self._mask_flat[i].copy()

    def _copy_state(self, i: int) -> np.ndarray:
        return self._states([i])[0]

    def _states(self, indices: Sequence[int] | range) -> np.ndarray:
        idx = list(indices)
        dim = int(self.state_space.shape[0])
        if not self._fast:
            return np.stack([self.envs[i].state() for i in idx]) if idx else np.zeros((0, dim), dtype=np.float32)
        if self._tables is None:
            raise RuntimeError("reset() first")
        if len(idx) == self.num_envs and idx == list(range(self.num_envs)):
            self._lib.escort_state_batch(self._tables_ptr, self.num_envs, dim, self._state_ptr)
            return self._state_buf.copy()
        out = np.empty((len(idx), dim), dtype=np.float32)
        self._lib.escort_state_batch(self._tables[idx].ctypes.data, len(idx), dim, out.ctypes.data)
        return out

    # ------------------------------------------------------------------ internals
    def _check_actions(self, actions: Any) -> None:
        """Validate the actions (as the team view does) and write them into the copies' action rows."""
        flat = np.asarray(actions)
        n, k, count = self.n_agents, self.n_sub, self.num_envs
        if flat.shape not in ((count, n * k), (count, n, k)):
            raise ValueError(
                f"Expected actions of shape ({count}, {n * k}) ({count} envs x {n} agents x {k} sub-actions), "
                f"got shape {flat.shape}."
            )
        if not np.issubdtype(flat.dtype, np.integer):
            if flat.dtype.kind not in "fb" or not np.all(np.equal(np.mod(flat, 1), 0)):
                raise ValueError(f"Actions must be integers, got {flat.dtype} values {flat.reshape(count, -1).tolist()}.")
        act = self._act
        act[...] = flat.reshape(count, n, k)
        if np.count_nonzero(act.view(np.uint64) >= self._nvec_unsigned):  # negative entries wrap to huge values
            e, i, j = map(int, np.argwhere((act < 0) | (act >= self.nvec_agent))[0])
            raise ValueError(
                f"Action {act[e, i, j]} of env {e}, agent {self.possible_agents[i]!r}, sub-action {j}, is outside "
                f"[0, {self.nvec_agent[j] - 1}]."
            )

    def _step_compiled(self) -> tuple[np.ndarray, np.ndarray]:
        lib, tables, count, ret = self._lib, self._tables_ptr, self.num_envs, self._ret
        envs = self.envs
        for env in envs:  # each copy's uniforms from its own generator, as its own step draws them
            env.np_random.random(out=env._fast.u)  # type: ignore[union-attr]
        lib.escort_step_batch(tables, count, 0, self._ret_ptr)
        for i in np.flatnonzero(ret).tolist():
            envs[i]._fast.draw_noise(int(ret[i]))  # type: ignore[union-attr]
        lib.escort_step_batch(tables, count, 1, self._ret_ptr)
        for i in np.flatnonzero(ret).tolist():  # a radar joins the threat ranking: numpy, then the rest in C
            envs[i]._fast.finish_ranking()  # type: ignore[union-attr]
        self._terms[:] = self._sd[:, fast_step.SD_TERMS]  # before the done copies' resets overwrite them
        self._reward[:] = team_reward(self._terms, self._reward_weights)
        self._stale[:] = True
        s = self._s
        return s[:, _S_TERMINATED] == 1, s[:, _S_TRUNCATED] == 1

    def _step_numpy(self) -> tuple[np.ndarray, np.ndarray]:
        for i, env in enumerate(self.envs):
            obs, masks, reward, terminated, truncated = env._step_numpy(self._act[i])
            self._obs[i] = np.stack([obs[a] for a in self.possible_agents])
            self._mask[i] = masks
            self._reward[i] = reward
            self._terms[i] = env._reward_terms
            self._term[i] = terminated
            self._trunc[i] = truncated
        return self._term.copy(), self._trunc.copy()

    def _write_reset(self, i: int, obs: dict[str, np.ndarray]) -> None:
        env = self.envs[i]
        self._obs[i] = np.stack([obs[a] for a in self.possible_agents])
        self._mask[i] = env._action_masks()
        self._stale[i] = False

    def _reset_info(self, i: int, states: np.ndarray | None, row: int | None = None) -> dict[str, Any]:
        info: dict[str, Any] = {
            "agent_rewards": np.zeros(self.n_agents, dtype=np.float32),
            "alive": np.ones(self.n_agents, dtype=np.float32),
            "action_masks": self._mask_flat[i].copy(),
        }
        if states is not None:
            info["state"] = states[i if row is None else row]
        return info

    def _sync(self, i: int) -> None:
        """Bring copy ``i``'s Python-side scalars up to date with the C step."""
        if self._stale[i]:
            self.envs[i]._fast.sync()  # type: ignore[union-attr]
            self._stale[i] = False

    def _sync_many(self, indices: Sequence[int] | range) -> None:
        if self._fast:
            for i in indices:
                self._sync(i)
