"""Warm-starting MA2DBT from demonstrations: behaviour cloning of a teacher's token sequence (issue 14, item 8).

Beyond the paper, and never a default. A teacher (on the escort env, its scripted policy,
:class:`~sb3_ma2dbt.common.evaluation.ScriptedActor`) plays episodes on training seeds; each decision is stored
as the team observation, the flat joint action, the env's action masks and the discounted return from that
step. :func:`behaviour_clone` then maximises the teacher-forced log-likelihood of the stored actions, token by
token in the decoder's order (the same pass PPO's ratio uses), and regresses the value head on the returns, so
that PPO's first advantages after the warm start come from a value that fits the cloned policy rather than a
random one.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th

from sb3_ma2dbt.common.evaluation import env_action_masks, evaluate_actor


@dataclass
class Demonstrations:
    """Decisions of a teacher, one row per team-step.

    :param observations: ``(N, n_agents, obs_dim)``
    :param actions: ``(N, n_agents * d)`` flat joint actions (the env's layout)
    :param action_masks: ``(N, n_agents * sum(nvec_agent))`` booleans, or None when the env has no masks
    :param returns: ``(N,)`` discounted return from each step to its episode's end
    :param episode_metrics: the env's ``episode_metrics`` of each episode (with ``return`` and ``length``)
    """

    observations: np.ndarray
    actions: np.ndarray
    action_masks: np.ndarray | None
    returns: np.ndarray
    episode_metrics: list[dict[str, float]]

    def within_masks(self, nvec_agent: np.ndarray) -> tuple[Demonstrations, int]:
        """The decisions whose every sub-action is allowed by its masks (a teacher may ignore them).

        The escort env's scripted policy, for one, sometimes flies toward the map's edge where the mask forbids
        it (the env keeps the UAV on the map); such a decision has probability 0 under the masked policy.

        :param nvec_agent: the options of each of an agent's sub-actions
        :return: the kept decisions and how many were dropped
        """
        if self.action_masks is None:
            return self, 0
        keep = allowed(self.actions, self.action_masks, np.asarray(nvec_agent))
        kept = Demonstrations(
            self.observations[keep], self.actions[keep], self.action_masks[keep], self.returns[keep], self.episode_metrics
        )
        return kept, int((~keep).sum())


class _Recorder(gym.Wrapper):
    """Keeps every reward, and the observation, masks and action of every step (a teacher's episodes)."""

    def __init__(self, env: gym.Env, actor: Any) -> None:
        super().__init__(env)
        self.actor = actor
        self.rows: list[tuple[np.ndarray, np.ndarray, np.ndarray | None]] = []
        self.episodes: list[list[float]] = []
        self._obs: np.ndarray | None = None

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self._obs = np.array(obs, copy=True)
        self.episodes.append([])
        return obs, info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        masks = env_action_masks(self.env)
        assert self._obs is not None
        self.rows.append((self._obs, np.asarray(action, dtype=np.int64).copy(), None if masks is None else masks.copy()))
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.episodes[-1].append(float(reward))
        self._obs = np.array(obs, copy=True)
        return obs, reward, terminated, truncated, info


def discounted_returns(rewards: Sequence[float], gamma: float) -> np.ndarray:
    """``G_t = r_t + γ G_{t+1}`` with ``G`` = 0 after the last step (no bootstrap past the episode's end).

    :param rewards: one episode's rewards
    :param gamma: the discount
    :return: ``G_t`` for every step
    """
    out = np.zeros(len(rewards), dtype=np.float64)
    running = 0.0
    for t in range(len(rewards) - 1, -1, -1):
        running = rewards[t] + gamma * running
        out[t] = running
    return out


def collect_demonstrations(env: gym.Env, actor: Any, seeds: Sequence[int], gamma: float) -> Demonstrations:
    """Play one teacher episode per seed and keep its decisions.

    An episode cut by the env's time limit gets no bootstrap: its last returns are those of the steps played.

    :param env: the team view (e.g. ``gymnasium.make("EscortEnv-v0", level="recon")``)
    :param actor: the teacher (the :class:`~sb3_ma2dbt.common.evaluation.Actor` interface)
    :param seeds: env seeds, one episode each (training seeds: never the evaluation's)
    :param gamma: the discount of the returns (the model's γ)
    :return: the decisions, their returns and each episode's metrics
    """
    recorder = _Recorder(env, actor)
    results = evaluate_actor(actor, recorder, seeds)
    episodes = recorder.episodes[1:]  # the first reset is evaluate_actor's warm-up, which plays no step
    rows = recorder.rows
    assert len(episodes) == len(seeds) and sum(len(e) for e in episodes) == len(rows)
    returns = np.concatenate([discounted_returns(rewards, gamma) for rewards in episodes])
    masks = None if rows[0][2] is None else np.stack([r[2] for r in rows]).astype(bool)
    return Demonstrations(
        observations=np.stack([r[0] for r in rows]).astype(np.float32),
        actions=np.stack([r[1] for r in rows]),
        action_masks=masks,
        returns=returns.astype(np.float32),
        episode_metrics=[dict(result.values) for result in results],
    )


def allowed(actions: np.ndarray, masks: np.ndarray, nvec_agent: np.ndarray) -> np.ndarray:
    """Whether every sub-action of each flat joint action is an allowed option of its mask.

    :param actions: ``(N, n_agents * d)`` flat joint actions, agent-major
    :param masks: ``(N, n_agents * sum(nvec_agent))`` booleans, agent-major, sub-action by sub-action
    :param nvec_agent: the options of each of an agent's ``d`` sub-actions
    :return: ``(N,)`` booleans
    """
    d, width = len(nvec_agent), int(nvec_agent.sum())
    n_agents = actions.shape[1] // d
    starts = np.concatenate([[0], np.cumsum(nvec_agent)[:-1]])  # where each sub-action's options begin
    columns = (np.arange(n_agents)[:, None] * width + starts[None, :]).reshape(-1) + actions  # (N, n_agents * d)
    return np.take_along_axis(np.asarray(masks, dtype=bool), columns, axis=1).all(axis=1)


def behaviour_clone(
    model: Any,
    demos: Demonstrations,
    epochs: int = 10,
    batch_size: int = 256,
    learning_rate: float = 1e-3,
    vf_coef: float = 1.0,
    seed: int = 0,
) -> list[dict[str, float]]:
    """Fit the policy to the demonstrations: ``−mean log π(a_t | o_t)`` over tokens plus the value loss.

    The decoder sees the teacher's earlier tokens (teacher forcing, as in PPO's update); masked options have
    probability 0, so a teacher action outside the masks is an error. With ``value_norm`` the statistics first
    take in the demonstrations' returns and the head learns their standardised values, as in PPO's update.
    A fresh Adam is used; the model's own optimizer is left as it was.

    :param model: an :class:`~sb3_ma2dbt.MA2DBT` (or a preset of it)
    :param demos: the teacher's decisions
    :param epochs: passes over the demonstrations
    :param batch_size: team-steps per minibatch
    :param learning_rate: Adam's step size
    :param vf_coef: weight of the value loss
    :param seed: the minibatch order's seed
    :return: per epoch, the mean ``nll`` (per token), ``value_loss`` and ``accuracy`` (share of tokens whose most
        likely option is the teacher's)
    :raises ValueError: when a teacher action is impossible under its masks
    """
    policy = model.policy
    device = policy.device
    if demos.action_masks is not None:
        outside = np.flatnonzero(~allowed(demos.actions, demos.action_masks, np.asarray(policy.nvec_agent)))
        if outside.size:
            raise ValueError(
                f"demonstrated actions at rows {outside[:5].tolist()} have probability 0 under their masks "
                "(Demonstrations.within_masks drops them)"
            )
    obs = th.as_tensor(demos.observations, device=device)
    actions = th.as_tensor(demos.actions, device=device)
    masks = None if demos.action_masks is None else th.as_tensor(demos.action_masks, device=device)
    value_norm = policy.value_norm if getattr(policy, "use_value_norm", False) else None
    returns = th.as_tensor(demos.returns, device=device).unsqueeze(-1).expand(-1, policy.n_agents)  # (N, n)
    if value_norm is not None:
        value_norm.update(returns)
        returns = value_norm.normalize(returns)
    optimizer = th.optim.Adam(policy.parameters(), lr=learning_rate)
    generator = np.random.default_rng(seed)
    history = []
    policy.set_training_mode(True)
    for _ in range(epochs):
        sums = {"nll": 0.0, "value_loss": 0.0, "accuracy": 0.0}
        order = generator.permutation(len(obs))
        batches = [order[i : i + batch_size] for i in range(0, len(order), batch_size)]
        for index in batches:
            index_t = th.as_tensor(index, device=device)
            batch_masks = None if masks is None else masks[index_t]
            # One teacher-forced pass (what evaluate_actions runs) gives the taken tokens' and every option's log π.
            values, tokens, log_p = policy._teacher_forced(obs[index_t], actions[index_t], batch_masks)  # (B, n), (B, L)
            log_prob = th.gather(log_p, 2, tokens.unsqueeze(-1)).squeeze(-1)  # (B, L)
            nll = -log_prob.mean()
            value_loss = model._value_loss(returns[index_t], values)
            loss = nll + vf_coef * value_loss
            optimizer.zero_grad()
            loss.backward()
            th.nn.utils.clip_grad_norm_(policy.parameters(), model.max_grad_norm)
            optimizer.step()
            with th.no_grad():
                accuracy = (log_prob >= log_p.max(dim=-1).values).float().mean()
            sums["nll"] += float(nll.detach()) * len(index)
            sums["value_loss"] += float(value_loss.detach()) * len(index)
            sums["accuracy"] += float(accuracy) * len(index)
        history.append({key: value / len(obs) for key, value in sums.items()})
    policy.set_training_mode(False)
    return history
