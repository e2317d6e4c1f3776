"""A curriculum over the escort mission's complexity levels, in one action space, for one model.

The levels of the escort env (thesis 6.3.2: ``recon`` → ``jam3`` → ``jam6`` → ``full``, ``docs/escort_env.md``)
differ in their action spaces: ``recon`` has no jamming sub-actions, the jamming levels no scan and fewer
jam-target slots. Their observations are the same. :class:`FullActionSpace` gives every level the full
mission's action space: the sub-actions a level does not use allow only option 0 (a masked-out choice carries
no log-probability and no entropy, so it is not learned there), a jam-target slot (or reduced jam option) the
level does not have is masked, and the level's env receives the level's own action. One model can so train on
every level, and :class:`CurriculumCallback` moves it from level to level during one ``learn`` call, on a
schedule of team-steps or when the rolling mean of a training-episode metric (success, completion) reaches a
threshold, carrying the weights, the optimizer and the step count.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvStepReturn

__all__ = ["CurriculumCallback", "FullActionSpace", "Stage", "full_nvec", "level_columns"]

LEVELS = ("recon", "jam3", "jam6", "full")


def full_nvec(variant: str, n_radars: int = 7) -> np.ndarray:
    """The full mission's options per sub-action of one UAV.

    :param variant: ``"paper"`` (six sub-actions) or ``"reduced"`` (four)
    :param n_radars: radars of the scenario (the jam-target slots)
    :return: the ``nvec`` of one agent
    """
    if variant == "paper":
        return np.array([5, 3, 3, n_radars, 4, 3], dtype=np.int64)
    if variant == "reduced":
        return np.array([5, 3, 3, 1 + 3 * n_radars], dtype=np.int64)
    raise ValueError(f"unknown variant {variant!r}; choose 'paper' or 'reduced'")


def level_columns(level: str, variant: str) -> list[int]:
    """The full space's sub-actions that a level's sub-actions are, in the level's order.

    Flight direction and speed always; the scan rotation where the level reconnoitres (``recon``, ``full``);
    the jamming sub-actions where it jams (every level but ``recon``). A kept sub-action's option ``i`` is the
    full space's option ``i`` (the level's jam-target slots and reduced jam options are the full space's first).

    :param level: the level
    :param variant: the action variant
    :return: one column of the full space per sub-action of the level
    """
    if level not in LEVELS:
        raise ValueError(f"unknown level {level!r}; choose one of {list(LEVELS)}")
    jam = [3, 4, 5] if variant == "paper" else [3]
    columns = [0, 1]
    if level in ("recon", "full"):
        columns.append(2)
    if level != "recon":
        columns += jam
    return columns


class FullActionSpace(VecEnvWrapper):
    """An escort team-view ``VecEnv`` of any level seen through the full mission's action space.

    :param venv: the level's vec env (``EscortVecEnv`` or a ``DummyVecEnv`` of ``gym.make("EscortEnv-v0",
        level=...)`` team views), whose ``get_attr("par_env")`` or ``level`` / ``variant`` attributes name its level
    :param level: the level (None: read from the env)
    :param variant: the action variant (None: read from the env)
    """

    def __init__(self, venv: VecEnv, level: str | None = None, variant: str | None = None) -> None:
        par_env = venv.get_attr("par_env", [0])[0] if level is None or variant is None else None
        self.level = level if level is not None else par_env.level
        self.variant = variant if variant is not None else par_env.variant
        self.n_agents = int(venv.get_attr("n_agents", [0])[0])
        self.level_nvec = np.asarray(venv.get_attr("nvec_agent", [0])[0], dtype=np.int64)
        n_radars = int(par_env.cfg.n_radars) if par_env is not None else int(venv.get_attr("cfg", [0])[0].n_radars)
        self.nvec_agent = full_nvec(self.variant, n_radars)
        self.columns = level_columns(self.level, self.variant)
        if len(self.columns) != len(self.level_nvec) or np.any(self.nvec_agent[self.columns] < self.level_nvec):
            raise ValueError(
                f"the env's sub-actions {self.level_nvec.tolist()} do not fit level {self.level!r} of the "
                f"{self.variant!r} variant (full space {self.nvec_agent.tolist()})"
            )
        self.n_sub = len(self.nvec_agent)
        action_space = spaces.MultiDiscrete(np.tile(self.nvec_agent, self.n_agents))
        super().__init__(venv, action_space=action_space)
        # Where each option of the level's flat mask goes in the full flat mask (per agent).
        full_offsets = np.concatenate([[0], np.cumsum(self.nvec_agent)])
        self._scatter = np.concatenate(
            [full_offsets[c] + np.arange(m) for c, m in zip(self.columns, self.level_nvec)]
        )  # (Σ level nvec,)
        unused = [c for c in range(self.n_sub) if c not in self.columns]
        self._always = full_offsets[unused]  # option 0 of every unused sub-action

    def _full_masks(self, masks: np.ndarray) -> np.ndarray:
        """Level masks ``(E, n · Σ level nvec)`` → full masks ``(E, n · Σ full nvec)``."""
        copies = masks.shape[0]
        level = np.asarray(masks, dtype=bool).reshape(copies, self.n_agents, -1)
        full = np.zeros((copies, self.n_agents, int(self.nvec_agent.sum())), dtype=bool)
        full[:, :, self._scatter] = level
        full[:, :, self._always] = True
        return full.reshape(copies, -1)

    def action_masks(self) -> np.ndarray:
        """The masks of every copy in the full space (sb3-contrib's flat convention).

        :return: ``(n_envs, n_agents · Σ nvec_agent)`` bool
        """
        return self._full_masks(np.stack(self.venv.env_method("action_masks")).reshape(self.num_envs, -1))

    def step_async(self, actions: np.ndarray) -> None:
        """Pass the level's sub-actions of the full actions on.

        :param actions: ``(n_envs, n_agents · n_sub)`` actions of the full space
        """
        full = np.asarray(actions).reshape(self.num_envs, self.n_agents, self.n_sub)
        self.venv.step_async(full[:, :, self.columns].reshape(self.num_envs, -1))

    def step_wait(self) -> VecEnvStepReturn:
        """The level env's step (observations are the same in every level)."""
        return self.venv.step_wait()

    def reset(self) -> np.ndarray:
        """The level env's reset."""
        return self.venv.reset()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """The full space's ``nvec_agent``, ``n_sub`` and ``action_space``; everything else from the level env.

        :param attr_name: the attribute
        :param indices: the copies
        :return: one value per copy
        """
        if attr_name in ("nvec_agent", "n_sub", "action_space"):
            return [getattr(self, attr_name)] * len(list(self.venv._get_indices(indices)))  # type: ignore[attr-defined]
        return self.venv.get_attr(attr_name, indices)

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any
    ) -> list[Any]:
        """``action_masks`` in the full space; every other method of the level env.

        :param method_name: the method
        :param method_args: its positional arguments
        :param indices: the copies
        :param method_kwargs: its keyword arguments
        :return: one result per copy
        """
        if method_name == "action_masks":
            masks = self.venv.env_method("action_masks", indices=indices)
            return list(self._full_masks(np.stack(masks).reshape(len(masks), -1)))
        return self.venv.env_method(method_name, *method_args, indices=indices, **method_kwargs)


@dataclass
class Stage:
    """One stage of a curriculum.

    :param level: the escort level
    :param max_steps: team-steps after which the next stage starts (None: only the threshold ends it; the last
        stage runs until ``learn`` ends)
    :param threshold: move on once the rolling mean of ``metric`` over the last ``window`` training episodes
        reaches this (None: only ``max_steps`` ends the stage)
    :param metric: an ``episode_metrics`` key of the escort env (``success``, ``completion``, ...)
    :param window: training episodes in the rolling mean (the threshold is checked only once there are this many)
    :param min_steps: team-steps before the threshold is checked
    """

    level: str
    max_steps: int | None = None
    threshold: float | None = None
    metric: str = "success"
    window: int = 32
    min_steps: int = 0

    def __post_init__(self) -> None:
        if self.level not in LEVELS:
            raise ValueError(f"unknown level {self.level!r}; choose one of {list(LEVELS)}")
        if self.max_steps is not None and self.max_steps < 1:
            raise ValueError(f"max_steps must be >= 1 or None, got {self.max_steps}")
        if self.window < 1:
            raise ValueError(f"window must be >= 1, got {self.window}")


class CurriculumCallback(BaseCallback):
    """Move training through the stages: at the end of a rollout whose stage is over, the model's env becomes the
    next stage's (built by ``make_env(level)``, seen through :class:`FullActionSpace`).

    The model (its weights, optimizer, step count and rollout buffer) carries on; only the env changes, so every
    stage's env must have the first one's number of copies. The first stage's env is the model's own env: build
    the model on ``make_env(stages[0].level)``.

    :param stages: the stages in order
    :param make_env: ``level → VecEnv`` of that level in the full action space (see :class:`FullActionSpace`)
    :param verbose: 1 prints every switch
    """

    def __init__(self, stages: Sequence[Stage], make_env: Callable[[str], VecEnv], verbose: int = 0) -> None:
        super().__init__(verbose)
        if not stages:
            raise ValueError("a curriculum needs at least one stage")
        self.stages = list(stages)
        self.make_env = make_env
        self.stage = 0
        self.stage_start = 0
        self.recent: deque[float] = deque(maxlen=self.stages[0].window)
        #: ``(team-steps, level)`` of every stage started
        self.history: list[tuple[int, str]] = []

    def _on_training_start(self) -> None:
        if not self.history:
            self.stage_start = self.num_timesteps
            self.history.append((self.num_timesteps, self.stages[0].level))
        elif self._stage_over():
            # a later learn() call (or a run resumed in this stage): the stage ran out while nothing trained
            self._next_stage()

    def _on_step(self) -> bool:
        metric = self.stages[self.stage].metric
        for done, info in zip(self.locals["dones"], self.locals["infos"]):
            if done and metric in (info.get("episode_metrics") or {}):
                self.recent.append(float(info["episode_metrics"][metric]))
        return True

    def _stage_over(self) -> bool:
        stage = self.stages[self.stage]
        if self.stage == len(self.stages) - 1:
            return False
        steps = self.num_timesteps - self.stage_start
        if stage.max_steps is not None and steps >= stage.max_steps:
            return True
        return (
            stage.threshold is not None
            and steps >= stage.min_steps
            and len(self.recent) == stage.window
            and float(np.mean(self.recent)) >= stage.threshold
        )

    def _on_rollout_end(self) -> None:
        self.logger.record("curriculum/stage", self.stage)
        if self.recent:
            self.logger.record("curriculum/rolling_" + self.stages[self.stage].metric, float(np.mean(self.recent)))
        if self._stage_over():
            self._next_stage()

    def _next_stage(self) -> None:
        """Switch the model to the next stage's env, counting the stage's team-steps from now."""
        self.stage += 1
        stage = self.stages[self.stage]
        env = self.make_env(stage.level)
        model = self.model
        if env.num_envs != model.n_envs:
            raise ValueError(f"stage {self.stage} ({stage.level}) has {env.num_envs} envs, the model {model.n_envs}")
        old = model.get_env()
        model.set_env(env)  # checks the spaces; a critic's state is switched on (TeamAlgorithm.set_env)
        if old is not None:
            old.close()
        model._last_obs = env.reset()  # type: ignore[assignment]
        model._last_episode_starts = np.ones((env.num_envs,), dtype=bool)
        if getattr(model, "uses_critic", False):
            model._last_states = model._states_from_infos(model._last_obs, model._reset_infos(env))  # type: ignore[attr-defined]
        self.stage_start = self.num_timesteps
        self.recent = deque(maxlen=stage.window)
        self.history.append((self.num_timesteps, stage.level))
        if self.verbose >= 1:
            print(f"curriculum: stage {self.stage} ({stage.level}) from team-step {self.num_timesteps:,}")
