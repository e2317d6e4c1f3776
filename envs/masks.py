"""Action masks in Gymnasium's convention, and back to the flat convention of sb3-contrib.

Gymnasium's ``sample(mask=...)`` (and PettingZoo's ``parallel_api_test``, which samples with
``infos[agent]["action_mask"]`` since PettingZoo 1.28) wants, per agent:

====================  ==========================================================================
``Discrete(n)``       one ``int8`` array of shape ``(n,)``
``MultiDiscrete(v)``  a **tuple** of ``int8`` arrays, one per sub-action, of shapes ``(v[0],)``, ``(v[1],)``, ...
====================  ==========================================================================

(1 = the option may be taken). sb3-contrib's maskable algorithms, and the team view's
``action_masks()``, use one flat boolean vector: the per-sub-action masks concatenated. Every env in
``envs/`` reports the Gymnasium form; :func:`flat_mask` turns either form into the flat one.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["flat_mask", "mask_slices"]


def mask_slices(nvec: Any) -> tuple[slice, ...]:
    """The slices of a flat mask that belong to each sub-action.

    :param nvec: the sub-actions' option counts
    :return: one slice per sub-action, ``slice(sum(nvec[:i]), sum(nvec[:i + 1]))``
    """
    ends = np.cumsum(np.asarray(nvec, dtype=np.int64).reshape(-1)).tolist()
    return tuple(slice(start, end) for start, end in zip([0, *ends[:-1]], ends))


def flat_mask(mask: Any, nvec: Any) -> NDArray[np.bool_]:
    """One agent's mask, in either form, as one flat boolean vector (sb3-contrib's convention).

    :param mask: a tuple (or list) of per-sub-action arrays, or one flat array of length ``sum(nvec)``
    :param nvec: the agent's sub-action option counts (``[n]`` for ``Discrete(n)``)
    :return: a new boolean array of shape ``(sum(nvec),)``
    :raises ValueError: when the number of sub-actions or any length does not match ``nvec``
    """
    nvec = np.asarray(nvec, dtype=np.int64).reshape(-1)
    if isinstance(mask, (tuple, list)):
        if len(mask) != len(nvec):
            raise ValueError(f"The mask has {len(mask)} parts, expected one per sub-action ({len(nvec)}).")
        parts = [np.asarray(part, dtype=bool).reshape(-1) for part in mask]
        for i, (part, n) in enumerate(zip(parts, nvec.tolist())):
            if part.shape != (n,):
                raise ValueError(f"Sub-action {i}'s mask has shape {part.shape}, expected ({n},).")
        return np.concatenate(parts)
    out = np.asarray(mask, dtype=bool).reshape(-1)
    if out.shape != (int(nvec.sum()),):
        raise ValueError(f"The mask has shape {out.shape}, expected ({int(nvec.sum())},).")
    return out.copy() if out is mask else out
