"""What the team-view algorithms (MA2DBT, MAPPO, MADDPG) share on top of their SB3 base class."""

from __future__ import annotations

import numpy as np

from sb3_ma2dbt.common.save_util import RefuseForeignZips

__all__ = ["TeamAlgorithm"]


class TeamAlgorithm(RefuseForeignZips):
    """Mixin for the team algorithms (list it before the SB3 base class).

    ``load`` refuses another algorithm's zip (:class:`RefuseForeignZips`), and ``predict`` passes the env's
    action masks on to the policy (SB3's ``predict`` has no such argument), whose ``predict`` is
    :class:`~sb3_ma2dbt.common.team_policies.TeamPredict`'s.
    """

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
