"""What the team-view algorithms (MA2DBT, MAPPO, MADDPG) share on top of their SB3 base class."""

from __future__ import annotations

import numpy as np
from stable_baselines3.common.type_aliases import GymEnv

from sb3_ma2dbt.common.save_util import RefuseForeignZips

__all__ = ["TeamAlgorithm"]


class TeamAlgorithm(RefuseForeignZips):
    """Mixin for the team algorithms (list it before the SB3 base class).

    ``load`` refuses another algorithm's zip (:class:`RefuseForeignZips`), and ``predict`` passes the env's
    action masks on to the policy (SB3's ``predict`` has no such argument), whose ``predict`` is
    :class:`~sb3_ma2dbt.common.team_policies.TeamPredict`'s. An algorithm whose critic reads the env's global
    state (``info["state"]``) says so in :meth:`_wants_env_state`; every env it is given (at setup, by
    ``set_env``, by the curriculum) is then asked to build that state when it builds it only on request
    (:class:`envs.escort.EscortVecEnv`'s ``with_state``).
    """

    def _wants_env_state(self) -> bool:
        """Whether the algorithm reads ``info["state"]`` (False here; MA2DBT's critics and MAPPO's say True)."""
        return False

    def _ask_env_for_state(self, env: GymEnv | None = None) -> None:
        """Switch on ``info["state"]`` of ``env`` (default: the model's env) if the algorithm reads it and the env
        builds it only when asked.

        :param env: a VecEnv, or None for ``self.env``
        """
        env = self.env if env is None else env  # type: ignore[attr-defined]
        if env is not None and self._wants_env_state() and env.has_attr("with_state"):
            env.set_attr("with_state", True)

    def set_env(self, env: GymEnv, force_reset: bool = True) -> None:
        """SB3's ``set_env``, then :meth:`_ask_env_for_state` of the new env.

        :param env: the new environment
        :param force_reset: reset it at the next ``learn`` (SB3's default)
        """
        super().set_env(env, force_reset)  # type: ignore[misc]
        self._ask_env_for_state()

    def predict(  # type: ignore[override]
        self,
        observation: np.ndarray,
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
        action_masks: np.ndarray | None = None,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """Actions for one team observation ``(n, obs_dim)`` or a batch ``(B, n, obs_dim)``.

        :param observation: the team observation(s)
        :param state: unused (no recurrence)
        :param episode_start: unused
        :param deterministic: most likely options instead of sampling (MADDPG: instead of Gumbel-max samples)
        :param action_masks: the env's flat action masks (``env.action_masks()``), or None
        :return: the flat joint action(s) and None
        """
        return self.policy.predict(observation, state, episode_start, deterministic, action_masks=action_masks)  # type: ignore[attr-defined]
