"""Composite actions: one decision chooses the next k primitive actions of every agent (paper IV.A).

:class:`CompositeActionWrapper` turns a PettingZoo ``ParallelEnv`` whose agents act with ``Discrete(n)``
into one where each step is a *chunk* of up to k primitive steps, decided at once and executed
open-loop:

=====================  ================================================================================
``composite="split"``  per agent ``MultiDiscrete([n] * k)``: k sub-actions, the i-th one executed at the
                       i-th primitive step (the view MA2DBT uses: one token per sub-action)
``"product"``          per agent ``Discrete(n ** k)``: the k primitives as the base-n digits of one
                       integer, first primitive = most significant digit, so ``a = sum_i a_i n^(k-1-i)``
                       (the flat view MAT and PPO use; 19^4 = 130,321 options for football at k = 4)
reward                 ``sum_i discount**i * r_i`` over the executed primitive steps i = 0 .. tau - 1
observation            the one after the last executed primitive step (the base env's space)
stop rule              the chunk stops after the first primitive step in which *any* agent is
                       terminated or truncated; that step's terminations and truncations are returned
``executed_steps``     ``infos[agent]["executed_steps"] = tau``, 1 <= tau <= k, for every agent that
                       received the chunk, so a learner can discount the next value with gamma^tau
=====================  ================================================================================

In the team tasks (every agent receives the team reward and all agents finish together) the stop rule
simply means "stop when the episode ends". In an env where agents leave one by one, stopping at the
first departure hands the decision back as soon as the team changes, so no agent executes primitives
that were chosen for a team that no longer exists. Only agents still in ``env.agents`` receive a
primitive action at each primitive step; actions given for agents that have already left are ignored.

Action masks: when the base env reports ``infos[agent]["action_mask"]`` (length n, for the next
primitive), the wrapper reports the mask of the composite action in Gymnasium's form (``envs/masks.py``):
for ``"split"`` a tuple of k ``int8`` arrays of length n (the base mask for the first sub-action, all
options allowed for the later ones, which cannot be known in advance), for ``"product"`` one ``int8``
array of length ``n ** k`` (an option is allowed when its first digit is).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv
from pettingzoo.utils import BaseParallelWrapper

from envs.masks import flat_mask

__all__ = ["COMPOSITE_VIEWS", "CompositeActionWrapper", "decode_product", "encode_product"]

#: The two views of a composite action.
COMPOSITE_VIEWS: tuple[str, ...] = ("split", "product")


def encode_product(primitives: Any, n: int) -> int:
    """The ``"product"`` action of a sequence of primitives: base-n digits, the first one most significant.

    :param primitives: the k primitive actions, each in ``[0, n)``
    :param n: the number of primitive actions
    :return: ``sum_i primitives[i] * n ** (k - 1 - i)``
    """
    code = 0
    for primitive in primitives:
        primitive = int(primitive)
        if not 0 <= primitive < n:
            raise ValueError(f"Primitive action {primitive} is outside [0, {n - 1}].")
        code = code * n + primitive
    return code


def decode_product(action: int, n: int, k: int) -> list[int]:
    """The k primitives of a ``"product"`` action (inverse of :func:`encode_product`).

    :param action: an integer in ``[0, n ** k)``
    :param n: the number of primitive actions
    :param k: the number of primitives per decision
    :return: the primitives, first executed first
    """
    action = int(action)
    if not 0 <= action < n**k:
        raise ValueError(f"Composite action {action} is outside [0, {n**k - 1}] (n={n}, k={k}).")
    digits = [0] * k
    for i in reversed(range(k)):
        action, digits[i] = divmod(action, n)
    return digits


class CompositeActionWrapper(BaseParallelWrapper):
    """Decide k primitive steps at once; execute them open-loop (see the module docstring for the rules).

    :param par_env: a PettingZoo ``ParallelEnv`` whose agents all have ``Discrete`` action spaces
    :param steps_per_decision: k, the number of primitive steps per decision (an int >= 1)
    :param composite: ``"split"`` (``MultiDiscrete([n] * k)`` per agent) or ``"product"`` (``Discrete(n ** k)``)
    :param discount: the factor applied to the i-th primitive reward of a chunk (``discount ** i``), in [0, 1]
    """

    def __init__(
        self,
        par_env: ParallelEnv,
        steps_per_decision: int = 1,
        composite: str = "split",
        discount: float = 1.0,
    ) -> None:
        if isinstance(steps_per_decision, bool) or not isinstance(steps_per_decision, (int, np.integer)):
            raise ValueError(f"steps_per_decision must be an int >= 1, got {steps_per_decision!r}.")
        if steps_per_decision < 1:
            raise ValueError(f"steps_per_decision must be >= 1, got {steps_per_decision}.")
        if composite not in COMPOSITE_VIEWS:
            raise ValueError(f"Unknown composite view {composite!r}; choose one of {list(COMPOSITE_VIEWS)}.")
        discount = float(discount)
        if not 0.0 <= discount <= 1.0:
            raise ValueError(f"discount must be in [0, 1], got {discount}.")
        super().__init__(par_env)
        self.steps_per_decision = int(steps_per_decision)
        self.composite = composite
        self.discount = discount
        self._base_n: dict[str, int] = {}
        self._base_start: dict[str, int] = {}
        self._action_spaces: dict[str, spaces.Space] = {}
        k = self.steps_per_decision
        for agent in par_env.possible_agents:
            base = par_env.action_space(agent)
            if not isinstance(base, spaces.Discrete):
                raise ValueError(
                    f"CompositeActionWrapper needs a Discrete action space for every agent; {agent!r} has "
                    f"{type(base).__name__} ({base})."
                )
            n = int(base.n)
            self._base_n[agent] = n
            self._base_start[agent] = int(base.start)
            if composite == "split":
                self._action_spaces[agent] = spaces.MultiDiscrete(np.full(k, n, dtype=np.int64))
            else:
                if n**k > np.iinfo(np.int64).max:
                    raise ValueError(f"The product view has {n}**{k} options for {agent!r}, beyond int64.")
                self._action_spaces[agent] = spaces.Discrete(n**k)

    def action_space(self, agent: str) -> spaces.Space:
        """The composite action space of an agent (the same object on every call).

        :param agent: the agent's name
        :return: ``MultiDiscrete([n] * k)`` ("split") or ``Discrete(n ** k)`` ("product")
        """
        return self._action_spaces[agent]

    def primitives(self, agent: str, action: Any) -> list[int]:
        """The k primitive actions (in the base env's action space) that a composite action stands for.

        :param agent: the agent's name
        :param action: the agent's composite action
        :return: the primitives, first executed first
        """
        n, k, start = self._base_n[agent], self.steps_per_decision, self._base_start[agent]
        if self.composite == "product":
            flat = np.asarray(action).reshape(-1)
            if flat.shape != (1,):
                raise ValueError(f"Agent {agent!r}: a product action is one integer, got shape {np.shape(action)}.")
            digits = decode_product(int(flat[0]), n, k)
        else:
            flat = np.asarray(action).reshape(-1)
            if flat.shape != (k,):
                raise ValueError(f"Agent {agent!r}: a split action needs {k} sub-actions, got shape {np.shape(action)}.")
            digits = [int(d) for d in flat]
            bad = [d for d in digits if not 0 <= d < n]
            if bad:
                raise ValueError(f"Agent {agent!r}: sub-actions {bad} are outside [0, {n - 1}].")
        return [start + d for d in digits]

    def _composite_infos(self, infos: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
        """Copy the base infos, translating a primitive ``action_mask`` into the composite action's mask."""
        out: dict[str, dict[str, Any]] = {}
        k = self.steps_per_decision
        for agent, info in infos.items():
            info = dict(info) if isinstance(info, dict) else {}
            if "action_mask" in info and agent in self._base_n:
                n = self._base_n[agent]
                try:
                    mask = flat_mask(info["action_mask"], [n]).astype(np.int8)
                except ValueError as err:
                    raise ValueError(f"Agent {agent!r}: the base env's action_mask does not fit Discrete({n}): {err}") from err
                if self.composite == "split":  # Gymnasium's MultiDiscrete form: one mask per sub-action
                    info["action_mask"] = (mask, *(np.ones(n, dtype=np.int8) for _ in range(k - 1)))
                else:
                    info["action_mask"] = np.repeat(mask, n ** (k - 1))
            out[agent] = info
        return out

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[dict, dict]:
        """Reset the base env.

        :param seed: passed to the base env
        :param options: passed to the base env
        :return: observations and infos (action masks translated to the composite view)
        """
        observations, infos = self.env.reset(seed=seed, options=options)
        return observations, self._composite_infos(infos)

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        """Execute every agent's k primitives open-loop, stopping at the first termination or truncation.

        :param actions: one composite action per live agent (actions of agents that have left are ignored)
        :return: the last observations, the (discounted) reward sums, the last terminations, truncations
            and infos, each info with ``executed_steps``
        """
        live_at_start = set(self.env.agents)
        if not live_at_start:
            raise RuntimeError("step() called on a finished episode; call reset() first.")
        plans = {agent: self.primitives(agent, action) for agent, action in actions.items() if agent in live_at_start}
        if not plans:
            raise ValueError(f"No action for any live agent; live agents: {sorted(live_at_start)}.")
        observations: dict[str, Any] = {}
        rewards: dict[str, float] = {agent: 0.0 for agent in plans}
        terminations: dict[str, bool] = {}
        truncations: dict[str, bool] = {}
        infos: dict[str, dict[str, Any]] = {}
        executed = 0
        for i in range(self.steps_per_decision):
            live = set(self.env.agents)
            step_actions = {agent: plan[i] for agent, plan in plans.items() if agent in live}
            if not step_actions:  # everyone who received the chunk has left (an env that drops agents silently)
                break
            obs_i, rew_i, term_i, trunc_i, info_i = self.env.step(step_actions)
            executed += 1
            weight = self.discount**i
            for agent, reward in rew_i.items():
                rewards[agent] = rewards.get(agent, 0.0) + weight * float(reward)
            observations.update(obs_i)
            terminations.update(term_i)
            truncations.update(trunc_i)
            infos.update(info_i)
            if any(term_i.values()) or any(trunc_i.values()):
                break
        infos = self._composite_infos(infos)
        for agent in plans:
            infos.setdefault(agent, {})["executed_steps"] = executed
        return observations, rewards, terminations, truncations, infos

    def __str__(self) -> str:
        """The base env's name with the composite view, e.g. ``go_together_v0<split k=3>``."""
        return f"{self.env}<{self.composite} k={self.steps_per_decision}>"
