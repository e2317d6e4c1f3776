"""The escort mission's team reward (thesis 3.2.3, eq. 3-13), written once for both implementations of a step.

A step's reward is a weighted sum of the step's *reward terms*, in :data:`TERMS` order::

    reward = sum_i w_i x_i,  w = weights(cfg),  x = the step's terms

The physics of a step measures the terms ``x`` (the numpy step ``EscortEnv._step_numpy`` and the compiled one,
``fast_step.c``, which writes them into its float scalars ``SD_TERM_*``, generated from :data:`TERMS`); only this
module weighs them (:func:`weights`) and adds them up (:func:`team_reward`), for a single env and for
:class:`envs.escort.vec_env.EscortVecEnv`'s batch alike. So a new weight, or a new reward made of the existing
terms, is one edit here. A new *kind* of term is a new measurement of the physics: its name goes into
:data:`TERMS` and both steps measure it (``tests/test_escort_fast.py`` compares them term by term).

The terms (per step; a "live" UAV is one alive at the step's end, ``d`` its distance to the nearest radar and
``d_j = cfg.jam_range_km``):

==============  ==================================================================  ============================
term            what is measured                                                    weight
==============  ==================================================================  ============================
``closing_km``  km closed toward the nearest radar, summed over live UAVs with       ``reward_closing``
                ``d > d_j`` (no credit for moving away)
``hold``        ``min(d / (0.6 d_j), 1)`` summed over live UAVs with ``d <= d_j``:     ``reward_hold``
                1 per UAV in the holding band ``[0.6 d_j, d_j]``, less below it
``jam``         the summed detection-range reduction of the radars that cover the   ``reward_jam``
                release point (0 while no UAV jams)
``recon``       radars newly located and band-known                                 ``reward_recon``
``safe``        1 while the release point is safe                                   ``reward_safe``
``losses``      UAVs destroyed                                                      ``-reward_loss``
``success``     1 on release (level ``recon``: on locating every covering radar)    ``reward_success``
``blind``       covering radars that do not see the bomber at the release point     ``reward_blind`` (0: off)
                (``P_d < safe_pd``) this step; all of them = ``safe``
==============  ==================================================================  ============================

``blind`` is not in the thesis. ``jam`` pays any detection-range reduction of a covering radar, which is worth
nothing at the release point until that radar no longer sees it there; ``blind`` counts the covering radars that
jamming has made blind at the point, a staircase whose top step is ``safe``. Its weight is 0 by default, so the
default reward is the thesis' (bit for bit: the term comes last).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from envs.escort.config import EscortConfig

__all__ = ["TERMS", "team_reward", "weights"]

#: The reward terms a step measures, in the order of :func:`weights` and of C's ``SD_TERM_*`` scalars.
TERMS = ("closing_km", "hold", "jam", "recon", "safe", "losses", "success", "blind")


def weights(cfg: EscortConfig) -> NDArray[np.float64]:
    """The weight of each term (:data:`TERMS` order) from the config's ``reward_*`` fields.

    :param cfg: the env's configuration
    :return: ``(len(TERMS),)`` float64
    """
    return np.array(
        [
            cfg.reward_closing,
            cfg.reward_hold,
            cfg.reward_jam,
            cfg.reward_recon,
            cfg.reward_safe,
            -cfg.reward_loss,
            cfg.reward_success,
            cfg.reward_blind,
        ],
        dtype=np.float64,
    )


def team_reward(terms: NDArray[np.float64], w: NDArray[np.float64]) -> float | NDArray[np.float64]:
    """``sum_i w_i x_i``, added in :data:`TERMS` order, for one step or a batch.

    The order of the additions is fixed (first term first), so a single env and a batch of envs give the same
    float64 reward bit for bit.

    :param terms: one step's terms ``(len(TERMS),)`` or a batch's ``(n_envs, len(TERMS))``
    :param w: the weights (:func:`weights`)
    :return: the team reward: a float for one step, ``(n_envs,)`` float64 for a batch
    """
    if terms.shape[-1] != len(TERMS) or w.shape != (len(TERMS),):
        raise ValueError(f"need {len(TERMS)} reward terms and weights, got {terms.shape} and {w.shape}")
    if terms.ndim == 1:
        x, v = terms.tolist(), w.tolist()
        total = x[0] * v[0]
        for i in range(1, len(TERMS)):
            total += x[i] * v[i]
        return total
    total = terms[:, 0] * w[0]
    for i in range(1, len(TERMS)):
        total = total + terms[:, i] * w[i]
    return total
