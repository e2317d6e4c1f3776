"""Log-softmax over the allowed options only, without exponentiating the masked ones.

A masked option carries the logit ``MASKED_LOGIT`` (−1e8), so that its probability is exactly 0 and
``0 · log π`` stays finite in the entropy. ``F.log_softmax`` and ``Tensor.exp`` still exponentiate those
entries, and on CPU ``exp`` of an argument below about −87 (where float32 underflows) leaves the vectorised
kernel: it measured 7-10× slower per element than ``exp`` of an ordinary argument (PyTorch 2.13, one thread;
``docs/performance.md``). With MAT's product view (3,780 options per escort UAV, most of them masked) that
slow path took 16% of a profiled training run. :func:`masked_log_softmax` exponentiates only arguments in
``[−87, 0]`` and sets the masked probabilities to 0 afterwards, so every probability is the one ``softmax``
gives (masked: exactly 0).
"""

from __future__ import annotations

import torch as th

__all__ = ["EXP_FLOOR", "MASKED_LOGIT", "masked_log_softmax"]

#: The logit of a masked option: ``exp`` underflows to exactly 0 in float32, ``0 · (−1e8)`` is finite.
MASKED_LOGIT = -1e8
#: The smallest argument given to ``exp``: ``exp(−87)`` ≈ 1.6e-38 is still a normal float32.
EXP_FLOOR = -87.0


def masked_log_softmax(logits: th.Tensor, valid: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
    """Log-probabilities and probabilities of a categorical over the allowed options of the last axis.

    With ``z`` the logits, ``V`` the allowed options and ``M = max_{j∈V} z_j`` (a constant for the gradient),
    ``log π_i = z_i − M − log Σ_{j∈V} exp(z_j − M)`` for ``i ∈ V``; masked options get ``log π ≈ MASKED_LOGIT``
    and ``π = 0`` exactly. Allowed options more than 87 nats below the best are counted as ``exp(−87)`` in the
    sum (at most ``m · 1.6e-38`` against a sum of at least 1) and get no gradient through it.

    :param logits: ``(..., m)`` raw logits (masked entries may hold anything finite)
    :param valid: ``(..., m)`` bool, True where the option is allowed; a row with none allowed is uniform over
        all its options (as ``F.log_softmax`` of all-masked logits is, and sb3-contrib's masked categorical)
    :return: ``log π`` and ``π``, both ``(..., m)``
    """
    invalid = ~valid
    z = logits.masked_fill(invalid, MASKED_LOGIT)
    top = z.amax(dim=-1, keepdim=True).detach()  # M; MASKED_LOGIT on a row with nothing allowed
    shifted = z - top  # ≤ 0; masked ≈ −1e8 (0 on a row with nothing allowed: uniform)
    weights = shifted.clamp_min(EXP_FLOOR).exp().masked_fill(invalid & (top > MASKED_LOGIT), 0.0)  # exp(z_j − M)
    total = weights.sum(dim=-1, keepdim=True)  # ≥ 1: the best option contributes exp(0)
    return shifted - total.log(), weights / total
