"""Episodes of an actor on held-out seeds, and the intervals of their scores: the one evaluation loop of
``python -m sb3_ma2dbt.evaluate`` and of every benchmark in :mod:`sb3_ma2dbt.benchmarks`.

An *actor* plays a team view (:class:`~sb3_ma2dbt.team_env.TeamEnv`, what ``gymnasium.make`` of a registered id
gives): ``actor.reset(env)`` at the start of each episode, ``actor(obs, env) -> joint action`` at each step (the
env is there for its action masks), and ``actor.warm_up(obs, env)``, one untimed call before the first episode.

* :class:`ModelActor`: a model's ``predict``, with the env's action masks when the model takes them;
* :class:`RandomActor`: uniformly random among the options each sub-action allows, from its own seeded generator;
* :class:`ScriptedActor`: the escort env's scripted policy (:class:`envs.escort.ScriptedPolicy`).

:func:`evaluate_actor` plays one episode per seed and measures it (:class:`EpisodeResult`: the env's
``info["episode_metrics"]``, the return, the length, the decision time); :func:`play` makes the env from its id
first. :func:`evaluate_batch` plays many held-out episodes at once instead: the first
episode of every copy of a seeded ``VecEnv`` (``EscortVecEnv(n, seed=1_000_000)``: copy ``i`` plays seed
``1_000_000 + i``), one batched decision per step for all copies (:func:`model_batch_act`,
:func:`random_batch_act`). Seeding: the env is reset with each episode's seed; torch's and numpy's global
generators (a model's sampled actions) are reseeded with it too, so that each episode is reproducible on its own,
or, with ``generator_seed``, once before the first episode. Statistics over runs or episodes: :func:`sample_std`
(the "± std" of every benchmark page: ``ddof=1``), :func:`t_interval` (Student's t) and :func:`bootstrap_ci`
(percentile bootstrap), both 95 % intervals of the mean.

It does not import the RL Zoo: the benchmarks need no extra.
"""

from __future__ import annotations

import contextlib
import inspect
import random
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import VecEnv

__all__ = [
    "MEASURED",
    "Actor",
    "BatchAct",
    "EpisodeResult",
    "ModelActor",
    "RandomActor",
    "ScriptedActor",
    "bootstrap_ci",
    "env_action_masks",
    "episode_means",
    "evaluate_actor",
    "evaluate_batch",
    "model_batch_act",
    "play",
    "preserved_rng",
    "random_batch_act",
    "sample_std",
    "t_interval",
]


def env_action_masks(env: gym.Env) -> np.ndarray | None:
    """The team view's flat action masks (``sum(nvec)`` booleans), or None when the env provides none.

    :param env: the team view (wrappers allowed)
    :return: the masks, or None
    """
    base = env.unwrapped
    if getattr(base, "provides_action_masks", False):
        return np.asarray(base.action_masks())  # type: ignore[attr-defined]
    return None


# ---------------------------------------------------------------------------------------------- actors
class Actor:
    """What :func:`evaluate_actor` plays: the default ``reset`` forgets nothing, ``warm_up`` makes one call."""

    def reset(self, env: gym.Env) -> None:
        """Start an episode.

        :param env: the team view
        """

    def warm_up(self, obs: np.ndarray, env: gym.Env) -> None:
        """One untimed call before the first episode (first calls allocate, or compile the fast decoder).

        :param obs: a team observation
        :param env: the team view
        """
        self(obs, env)

    def __call__(self, obs: np.ndarray, env: gym.Env) -> np.ndarray:
        """The joint action for one team observation.

        :param obs: the team observation ``(n_agents, obs_dim)``
        :param env: the team view
        :return: the flat joint action
        """
        raise NotImplementedError


class ModelActor(Actor):
    """A model's ``predict`` on the team view (with the env's action masks when its ``predict`` takes them).

    :param model: the model (a team algorithm, IPPO, or any SB3 model of the team view's spaces)
    :param deterministic: most likely actions instead of sampling
    """

    def __init__(self, model: BaseAlgorithm, deterministic: bool = True) -> None:
        self.model = model
        self.deterministic = deterministic
        self.takes_masks = "action_masks" in inspect.signature(model.predict).parameters

    def __call__(self, obs: np.ndarray, env: gym.Env) -> np.ndarray:
        """The joint action for one team observation.

        :param obs: the team observation ``(n_agents, obs_dim)``
        :param env: the team view (for its action masks)
        :return: the flat joint action (IPPO's per-agent rows are stacked agent-major)
        """
        kwargs: dict[str, Any] = {}
        masks = env_action_masks(env) if self.takes_masks else None
        if masks is not None:
            kwargs["action_masks"] = masks
        action = np.asarray(self.model.predict(obs, deterministic=self.deterministic, **kwargs)[0])
        return action.reshape(-1) if action.ndim > 1 else action


class RandomActor(Actor):
    """Uniformly random joint actions: each sub-action uniform among the options its mask allows (all of them when
    the env has no masks; the first option when it allows none), from a generator seeded once, here.

    A step draws one uniform ``u`` per sub-action and takes allowed option ``floor(u · n_allowed)``: without masks
    that is the draw of gymnasium's ``MultiDiscrete.sample`` from ``action_space.seed(seed)``.
    The warm-up draws nothing.

    :param seed: the generator's seed
    """

    def __init__(self, seed: int = 12_345) -> None:
        self.seed = seed
        self.rng = np.random.default_rng(seed)

    def warm_up(self, obs: np.ndarray, env: gym.Env) -> None:
        """Nothing (so the draws do not depend on whether a warm-up ran).

        :param obs: a team observation (unused)
        :param env: the team view (unused)
        """

    def __call__(self, obs: np.ndarray, env: gym.Env) -> np.ndarray:
        """A random joint action.

        :param obs: the team observation (unused)
        :param env: the team view (its ``MultiDiscrete`` action space and its masks)
        :return: the flat joint action
        """
        space = env.action_space
        if not isinstance(space, gym.spaces.MultiDiscrete):
            raise TypeError(f"RandomActor needs a MultiDiscrete action space, got {space}")
        nvec = np.asarray(space.nvec, dtype=np.int64).reshape(-1)
        u = self.rng.random(nvec.shape)
        masks = env_action_masks(env)
        if masks is None:
            choice = (u * nvec).astype(np.int64)
        else:
            choice = np.zeros_like(nvec)
            for i, part in enumerate(np.split(masks.reshape(-1), np.cumsum(nvec)[:-1])):
                allowed = np.flatnonzero(part)
                if len(allowed):
                    choice[i] = allowed[min(int(u[i] * len(allowed)), len(allowed) - 1)]
        return choice + np.asarray(space.start, dtype=np.int64).reshape(-1)


class ScriptedActor(Actor):
    """The escort env's scripted policy (observation dict → action dict) on the ParallelEnv inside a team view.

    The team view's rows of the live agents are exactly the ParallelEnv's observations (a dead UAV's row is
    zero, as is its observation), and its actions are stacked back agent-major.
    """

    def __init__(self) -> None:
        self.policy: Any = None

    def reset(self, env: gym.Env) -> None:
        """Build the policy on the env's ParallelEnv (first episode) and forget the last episode.

        :param env: the team view
        :raises ValueError: when the escort env does not import, or the env is not its bare team view
        """
        if self.policy is None:
            try:
                from envs.escort import ScriptedPolicy
            except ImportError as error:
                raise ValueError(f"the escort env's scripted policy does not import ({error})") from error
            par_env = env.unwrapped.par_env  # type: ignore[attr-defined]
            try:
                self.policy = ScriptedPolicy(par_env)
            except TypeError as error:
                raise ValueError(f"--scripted needs EscortEnv-v0 without action wrappers ({error})") from error
        self.policy.reset()

    def __call__(self, obs: np.ndarray, env: gym.Env) -> np.ndarray:
        """The joint action for one team observation.

        :param obs: the team observation ``(n_agents, obs_dim)``
        :param env: the team view
        :return: the flat joint action
        """
        base = env.unwrapped
        live = set(base.par_env.agents)  # type: ignore[attr-defined]
        agents = base.possible_agents  # type: ignore[attr-defined]
        actions = self.policy({agent: obs[i] for i, agent in enumerate(agents) if agent in live})
        joint = np.zeros((len(agents), len(base.nvec_agent)), dtype=np.int64)  # type: ignore[attr-defined]
        for i, agent in enumerate(agents):
            if agent in actions:
                joint[i] = np.asarray(actions[agent]).reshape(-1)
        return joint.reshape(-1)


# ---------------------------------------------------------------------------------------------- episodes
@dataclass
class EpisodeResult:
    """One episode: its seed and its values (the env's episode metrics, ``return``, ``length``, ``decision_time``)."""

    seed: int
    values: dict[str, float]


#: The values :func:`evaluate_actor` measures itself (the rest are the env's episode metrics).
MEASURED = ("decision_time", "return", "length")


def _seed_generators(seed: int) -> None:
    th.manual_seed(seed)
    np.random.seed(seed)


def evaluate_actor(
    actor: Any,
    env: gym.Env,
    seeds: Sequence[int],
    generator_seed: int | None = None,
    max_steps: int | None = None,
    watch: Callable[[gym.Env], None] | None = None,
) -> list[EpisodeResult]:
    """Play one episode per seed and measure it.

    Before the first episode the env is reset with the first seed and the actor warmed up (``warm_up(obs, env)``
    where it has one, else one call), untimed.

    :param actor: ``reset(env)``, ``actor(obs, env) -> action`` and optionally ``warm_up(obs, env)``
    :param env: the team view
    :param seeds: the env seeds, one episode each
    :param generator_seed: None: torch's and numpy's global generators are reseeded with each episode's seed
        before it; an int: seeded once with it, after the warm-up (the episodes share one stream)
    :param max_steps: end an episode after this many decisions even when the env has not (None: never)
    :param watch: called with the env after each episode's reset and after each of its steps (e.g. to render a
        frame: :mod:`sb3_ma2dbt.record_video`); not during the warm-up
    :return: one result per episode: the env's ``info["episode_metrics"]`` of the last step, then ``decision_time``
        (seconds per call of the actor; nan for an episode of no decisions), ``return`` (summed rewards) and
        ``length`` (steps)
    """
    results = []
    obs, _ = env.reset(seed=int(seeds[0]))
    actor.reset(env)
    warm_up = getattr(actor, "warm_up", None)
    if warm_up is not None:
        warm_up(obs, env)
    else:
        actor(obs, env)
    if generator_seed is not None:
        _seed_generators(int(generator_seed))
    for seed in seeds:
        if generator_seed is None:
            _seed_generators(int(seed))
        obs, info = env.reset(seed=int(seed))
        actor.reset(env)
        if watch is not None:
            watch(env)
        total, steps, thinking = 0.0, 0, 0.0
        done = False
        while not done and (max_steps is None or steps < max_steps):
            start = time.perf_counter()
            action = actor(obs, env)
            thinking += time.perf_counter() - start
            obs, reward, terminated, truncated, info = env.step(action)
            total += float(reward)
            steps += 1
            done = terminated or truncated
            if watch is not None:
                watch(env)
        values = {key: float(value) for key, value in (info.get("episode_metrics") or {}).items()}
        values.update({"decision_time": thinking / steps if steps else float("nan"), "return": total, "length": float(steps)})
        results.append(EpisodeResult(int(seed), values))
    return results


def play(
    actor: Any,
    env_id: str,
    seeds: Sequence[int],
    env_kwargs: dict[str, Any] | None = None,
    generator_seed: int | None = None,
) -> list[EpisodeResult]:
    """:func:`evaluate_actor` on a fresh ``gymnasium.make(env_id, **env_kwargs)``, closed afterwards.

    :param actor: the actor
    :param env_id: a registered id (the package's envs are registered on import)
    :param seeds: the env seeds, one episode each
    :param env_kwargs: the env's kwargs
    :param generator_seed: see :func:`evaluate_actor`
    :return: one result per episode
    """
    import envs  # noqa: F401 - registers the ids

    env = gym.make(env_id, **(env_kwargs or {}))
    try:
        return evaluate_actor(actor, env, seeds, generator_seed)
    finally:
        env.close()


def episode_means(results: Sequence[EpisodeResult], keys: Iterable[str]) -> dict[str, float]:
    """The mean over episodes of each value.

    :param results: the episodes
    :param keys: the values to average (``"return"``, an episode metric, ...)
    :return: key → mean
    """
    return {key: float(np.mean([r.values[key] for r in results])) for key in keys}


# ---------------------------------------------------------------------------------------------- random state
@contextlib.contextmanager
def preserved_rng() -> Iterator[None]:
    """Restore Python's, numpy's and torch's global random state after the block.

    :func:`evaluate_actor` reseeds torch and numpy at each episode; without this, every
    training run would continue after its first learning-curve point from the same random state, whatever
    its seed.
    """
    state = random.getstate(), np.random.get_state(), th.get_rng_state()
    try:
        yield
    finally:
        random.setstate(state[0])
        np.random.set_state(state[1])
        th.set_rng_state(state[2])


# ---------------------------------------------------------------------------------------------- batched episodes
#: ``act(obs, masks) -> actions`` over the whole batch: ``(E, n, obs_dim)``, ``(E, n · Σ nvec)`` → ``(E, n · d)``.
BatchAct = Callable[[np.ndarray, np.ndarray | None], np.ndarray]


def random_batch_act(nvec_agent: np.ndarray, n_agents: int, seed: int) -> BatchAct:
    """Uniform choices among the allowed options of every sub-action of every agent of every copy.

    :param nvec_agent: options per sub-action of one agent
    :param n_agents: agents per copy
    :param seed: seed of the generator
    :return: the batch policy
    """
    nvec = np.asarray(nvec_agent, dtype=np.int64)
    rng = np.random.default_rng(seed)

    def act(obs: np.ndarray, masks: np.ndarray | None) -> np.ndarray:
        copies = obs.shape[0]
        if masks is None:
            masks = np.ones((copies, n_agents * int(nvec.sum())), dtype=bool)
        per_agent = masks.reshape(copies, n_agents, int(nvec.sum()))
        out = np.zeros((copies, n_agents, len(nvec)), dtype=np.int64)
        start = 0
        for j, m in enumerate(nvec):
            cumulative = np.cumsum(per_agent[:, :, start : start + m], axis=-1)  # allowed options counted
            draw = rng.integers(0, cumulative[:, :, -1:])  # the k-th allowed option, k uniform
            out[:, :, j] = (draw >= cumulative).sum(-1)
            start += m
        return out.reshape(copies, -1)

    return act


def model_batch_act(model: object, deterministic: bool) -> BatchAct:
    """A model's ``predict`` over the batch, with the masks when its ``predict`` takes them.

    :param model: an SB3 model of a team view
    :param deterministic: most likely actions instead of sampling
    :return: the batch policy
    """
    takes_masks = "action_masks" in inspect.signature(model.predict).parameters  # type: ignore[attr-defined]

    def act(obs: np.ndarray, masks: np.ndarray | None) -> np.ndarray:
        kwargs = {"action_masks": masks} if takes_masks and masks is not None else {}
        return model.predict(obs, deterministic=deterministic, **kwargs)[0]  # type: ignore[attr-defined]

    return act


def evaluate_batch(act: BatchAct, venv: VecEnv) -> list[dict[str, float]]:
    """Play the first episode of every copy of ``venv``; masks from ``venv.action_masks()`` when it has them.

    :param act: the batch policy
    :param venv: the seeded vec env (``reset`` is called here)
    :return: per copy (in order): the episode's metrics, ``return`` and ``length``
    """
    copies = venv.num_envs
    has_masks = callable(getattr(venv, "action_masks", None))
    obs = venv.reset()
    returns, lengths = np.zeros(copies), np.zeros(copies, dtype=np.int64)
    results: list[dict[str, float] | None] = [None] * copies
    while any(r is None for r in results):
        masks = np.asarray(venv.action_masks()) if has_masks else None  # type: ignore[attr-defined]
        obs, rewards, dones, infos = venv.step(act(obs, masks))
        for i in range(copies):
            if results[i] is None:
                returns[i] += float(rewards[i])
                lengths[i] += 1
                if dones[i]:
                    metrics = {k: float(v) for k, v in (infos[i].get("episode_metrics") or {}).items()}
                    results[i] = {**metrics, "return": float(returns[i]), "length": float(lengths[i])}
    return results  # type: ignore[return-value]


# ---------------------------------------------------------------------------------------------- intervals
def sample_std(values: Sequence[float] | np.ndarray) -> float:
    """The sample standard deviation, ``sqrt(sum((x - mean)²) / (n - 1))`` (``ddof=1``): the "± std" over seeds or
    episodes that every benchmark reports.

    :param values: the sample (one value per seed, or per episode)
    :return: the standard deviation; nan for fewer than two values (one value says nothing about the spread)
    """
    x = np.asarray(values, dtype=np.float64).reshape(-1)
    if len(x) < 2:
        return float("nan")
    return float(x.std(ddof=1))


def t_interval(values: Sequence[float]) -> tuple[float, float, float]:
    """Mean, standard deviation (:func:`sample_std`) and the half-width of the 95 % Student's t interval of the mean.

    :param values: the sample (one value per seed, or per episode)
    :return: ``(mean, std, half_width)``; ``(mean, nan, nan)`` for fewer than two values
    """
    from scipy import stats

    x = np.asarray(values, dtype=np.float64)
    mean = float(x.mean())
    if len(x) < 2:
        return mean, float("nan"), float("nan")
    std = sample_std(x)
    return mean, std, float(stats.t.ppf(0.975, len(x) - 1) * std / np.sqrt(len(x)))


def bootstrap_ci(values: Sequence[float], rng: np.random.Generator | int, n: int = 10_000) -> tuple[float, float]:
    """The 95 % percentile-bootstrap interval of the mean.

    :param values: the sample
    :param rng: the generator of the resamples (or its seed)
    :param n: resamples (each of ``len(values)`` values drawn with replacement)
    :return: ``(low, high)``: the 2.5th and 97.5th percentiles of the resamples' means
    """
    x = np.asarray(values, dtype=np.float64)
    rng = np.random.default_rng(rng)
    means = x[rng.integers(0, len(x), size=(n, len(x)))].mean(axis=1)
    return float(np.percentile(means, 2.5)), float(np.percentile(means, 97.5))
