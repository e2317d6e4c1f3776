"""Evaluation on a batch of held-out episodes at once: one episode per copy of a team-view ``VecEnv``.

``evaluate_batch(act, venv)`` plays the first episode of every copy of ``venv`` (seeded by the caller, e.g.
``EscortVecEnv(n, seed=1_000_000)``: copy ``i`` plays seed ``1_000_000 + i``), deciding for all unfinished
copies in one call, with the env's action masks. Copies that finish early keep stepping (a ``VecEnv`` resets
them) but their later episodes are not counted. The result per episode is the env's ``episode_metrics`` (when
its final info has them), the return and the length.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from stable_baselines3.common.vec_env import VecEnv

__all__ = ["evaluate_batch", "model_act", "random_act"]

#: ``act(obs, masks) -> actions`` over the whole batch: ``(E, n, obs_dim)``, ``(E, n · Σ nvec)`` → ``(E, n · d)``.
BatchAct = Callable[[np.ndarray, np.ndarray | None], np.ndarray]


def random_act(nvec_agent: np.ndarray, n_agents: int, seed: int) -> BatchAct:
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


def model_act(model: object, deterministic: bool) -> BatchAct:
    """A model's ``predict`` over the batch, with the masks when its ``predict`` takes them.

    :param model: an SB3 model of a team view
    :param deterministic: most likely actions instead of sampling
    :return: the batch policy
    """
    import inspect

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
