"""Warm-starting MA2DBT from demonstrations: behaviour cloning of a teacher's token sequence (issue 14, item 8).

Beyond the paper, and never a default. A teacher (on the escort env, its scripted policy,
:class:`~sb3_ma2dbt.common.evaluation.ScriptedActor`) plays episodes on training seeds; each decision is stored
as the team observation, the flat joint action, the env's action masks and the discounted return from that
step. :func:`behaviour_clone` then maximises the teacher-forced log-likelihood of the stored actions, token by
token in the decoder's order (the same pass PPO's ratio uses), and regresses the value head on the returns, so
that PPO's first advantages after the warm start come from a value that fits the cloned policy rather than a
random one.

A clone trained only on its teacher's states drifts, once it errs, into states the teacher never showed it,
and its errors compound over a long episode. :func:`dagger` (dataset aggregation, Ross, Gordon and Bagnell,
AISTATS 2011) corrects this: the clone plays, the teacher labels every state the clone visits with what it
would do there (:func:`collect_corrections`), and the clone is refit on all labels gathered so far.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th

from sb3_ma2dbt.common.evaluation import Actor, ModelActor, env_action_masks, evaluate_actor
from sb3_ma2dbt.common.optim import make_optimizer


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

    @staticmethod
    def concat(parts: Sequence[Demonstrations]) -> Demonstrations:
        """All decisions of several sets, in order.

        :param parts: sets of the same env (all with masks, or all without)
        :return: one set
        """
        masks = [p.action_masks for p in parts]
        if any(m is None for m in masks) and not all(m is None for m in masks):
            raise ValueError("cannot join demonstrations with and without action masks")
        return Demonstrations(
            observations=np.concatenate([p.observations for p in parts]),
            actions=np.concatenate([p.actions for p in parts]),
            action_masks=None if masks[0] is None else np.concatenate(masks),  # type: ignore[arg-type]
            returns=np.concatenate([p.returns for p in parts]),
            episode_metrics=[m for p in parts for m in p.episode_metrics],
        )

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
    """Keeps every reward, and the observation, masks and action of every step (a teacher's episodes).

    With ``label``, the stored action of a step is ``label()`` (the teacher's choice in that state) rather than
    the action played.
    """

    def __init__(self, env: gym.Env, label: Callable[[], np.ndarray] | None = None) -> None:
        super().__init__(env)
        self.label = label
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
        stored = action if self.label is None else self.label()
        self.rows.append((self._obs, np.asarray(stored, dtype=np.int64).copy(), None if masks is None else masks.copy()))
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
    return _record(_Recorder(env), actor, seeds, gamma)


def _record(recorder: _Recorder, actor: Any, seeds: Sequence[int], gamma: float) -> Demonstrations:
    """Play one episode per seed through the recorder and gather its rows.

    :param recorder: the recording wrapper of the team view
    :param actor: who plays
    :param seeds: env seeds, one episode each
    :param gamma: the discount of the returns
    :return: the recorded decisions
    """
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
    optimizer = make_optimizer(th.optim.Adam, policy.parameters(), learning_rate)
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
            values, tokens, log_p, _ = policy._teacher_forced(obs[index_t], actions[index_t], batch_masks)  # (B, n), (B, L)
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


class _Corrector(Actor):
    """Plays the learner and asks the teacher, at every step, what it would do (DAgger's data collection).

    Both see every observation of the episode in order, so a teacher with memory (the escort's scripted policy
    keeps its phase and roles) follows the episode the learner plays. With probability ``beta`` a step plays the
    teacher's action instead of the learner's.

    :param learner: the policy being cloned
    :param teacher: the teacher
    :param beta: the probability of playing the teacher's action at a step
    :param seed: the seed of those choices
    """

    def __init__(self, learner: Actor, teacher: Actor, beta: float, seed: int) -> None:
        self.learner = learner
        self.teacher = teacher
        self.beta = beta
        self.rng = np.random.default_rng(seed)
        self.label = np.zeros(0, dtype=np.int64)

    def reset(self, env: gym.Env) -> None:
        """Start an episode for both.

        :param env: the team view
        """
        self.learner.reset(env)
        self.teacher.reset(env)

    def warm_up(self, obs: np.ndarray, env: gym.Env) -> None:
        """One call of each before the first episode (nothing is counted).

        :param obs: a team observation
        :param env: the team view
        """
        self.learner(obs, env)
        self.teacher(obs, env)

    def __call__(self, obs: np.ndarray, env: gym.Env) -> np.ndarray:
        """The action played; the teacher's choice is kept as ``label``.

        :param obs: the team observation
        :param env: the team view
        :return: the flat joint action played
        """
        self.label = np.asarray(self.teacher(obs, env), dtype=np.int64)
        played = np.asarray(self.learner(obs, env), dtype=np.int64)
        if self.beta > 0 and self.rng.random() < self.beta:
            return self.label
        return played


def collect_corrections(
    env: gym.Env, learner: Actor, teacher: Actor, seeds: Sequence[int], gamma: float, beta: float = 0.0, seed: int = 0
) -> Demonstrations:
    """Let the learner play one episode per seed and record the teacher's action in every state it visits.

    The stored ``actions`` are the teacher's; the ``returns`` are those of the episodes as played (mostly the
    learner's), which is what the learner's value head should predict.

    :param env: the team view
    :param learner: the policy being cloned (e.g. :class:`~sb3_ma2dbt.common.evaluation.ModelActor`)
    :param teacher: the teacher
    :param seeds: env seeds, one episode each (training seeds)
    :param gamma: the discount of the returns
    :param beta: the probability of playing the teacher's action at a step (0: the learner plays every step)
    :param seed: the seed of those choices
    :return: the learner's states, labelled by the teacher
    """
    if not 0.0 <= beta <= 1.0:
        raise ValueError(f"beta must be a probability in [0, 1], got {beta}")
    actor = _Corrector(learner, teacher, beta, seed)
    return _record(_Recorder(env, label=lambda: actor.label), actor, seeds, gamma)


def dagger(
    model: Any,
    env: gym.Env,
    teacher: Actor,
    demos: Demonstrations,
    rounds: Sequence[Sequence[int]],
    epochs: int = 5,
    beta: float = 0.0,
    deterministic: bool = False,
    batch_size: int = 256,
    learning_rate: float = 1e-3,
    seed: int = 0,
    log: Callable[[dict[str, Any]], None] | None = None,
) -> tuple[Demonstrations, list[dict[str, Any]]]:
    """Dataset aggregation: rounds of the clone playing, the teacher labelling, and refitting on every label.

    Round ``r`` (from 1) plays one episode per seed of ``rounds[r - 1]`` with the current clone (the teacher's
    action is played instead with probability ``beta ** r`` per step), keeps the teacher's labels that its
    masks allow, appends them to the demonstrations and clones again (:func:`behaviour_clone`) on all of them.

    :param model: the model, already cloned on ``demos``
    :param env: the team view the episodes are played on
    :param teacher: the teacher
    :param demos: the teacher's own demonstrations
    :param rounds: the env seeds of each round (training seeds)
    :param epochs: cloning epochs per round, over the whole aggregate
    :param beta: the teacher's share of the played steps in round 1, decaying as ``beta ** r``
    :param deterministic: the clone plays its most likely options instead of sampling
    :param batch_size: team-steps per cloning minibatch
    :param learning_rate: the cloning step size
    :param seed: the seed of minibatch orders and of the teacher/learner choices
    :param log: called with each round's record as it ends
    :return: the aggregate and, per round, its size, the labels dropped outside the masks, the played episodes'
        mean ``success`` / ``completion`` / ``return`` (on training seeds), the round's ``beta``, and the
        cloning's last ``nll`` and ``accuracy``
    """
    history = []
    for r, seeds in enumerate(rounds, start=1):
        corrector_beta = beta**r if beta > 0 else 0.0
        learner = ModelActor(model, deterministic=deterministic)
        new = collect_corrections(env, learner, teacher, seeds, model.gamma, corrector_beta, seed + r)
        metrics = new.episode_metrics
        new, dropped = new.within_masks(np.asarray(model.policy.nvec_agent))
        demos = Demonstrations.concat([demos, new])
        fit = behaviour_clone(model, demos, epochs=epochs, batch_size=batch_size, learning_rate=learning_rate, seed=seed + r)
        record = {
            "round": r,
            "episodes": len(seeds),
            "team_steps": len(new.actions),
            "aggregate": len(demos.actions),
            "dropped_outside_masks": dropped,
            "beta": corrector_beta,
            "nll": fit[-1]["nll"],
            "accuracy": fit[-1]["accuracy"],
        }
        for key in ("success", "completion", "return"):
            if metrics and key in metrics[0]:
                record[f"played_{key}"] = float(np.mean([m[key] for m in metrics]))
        history.append(record)
        if log is not None:
            log(record)
    return demos, history
