"""The optimizers of the package's policies, in torch's multi-tensor form where the user chose no other.

torch steps Adam one parameter tensor at a time on the CPU (its default picks the multi-tensor ``foreach`` form only
when every parameter is on a GPU). The ``foreach`` form computes the same update, bitwise (``tests/test_optim.py``),
in a few kernels over all tensors at once: MA2DBT's Adam step over its 95 parameter tensors (96k parameters) takes
2.37 ms in the loop form and 1.40 ms with ``foreach`` on one thread, about 1 ms of a 115 ms minibatch update
(``python -m sb3_ma2dbt.benchmarks.optimizer_step``, ``docs/results/optimizer_step.md``). The ``fused`` form is
faster still but rounds differently, so it stays the user's choice
(``policy_kwargs=dict(optimizer_kwargs=dict(fused=True))``).
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import torch as th

__all__ = ["make_optimizer"]

# optimizers whose constructor takes ``foreach`` (every torch optimizer does since 2.0; these are the usual ones)
_FOREACH = (th.optim.Adam, th.optim.AdamW, th.optim.RMSprop, th.optim.SGD, th.optim.Adamax, th.optim.NAdam, th.optim.RAdam)


def make_optimizer(
    optimizer_class: type[th.optim.Optimizer], params: Iterable[Any], lr: float, kwargs: dict[str, Any] | None = None
) -> th.optim.Optimizer:
    """``optimizer_class(params, lr=lr, **kwargs)``, with ``foreach=True`` added unless ``kwargs`` sets ``foreach`` or
    ``fused`` (or the class does not take ``foreach``).

    :param optimizer_class: the optimizer class (``th.optim.Adam`` by default in the policies)
    :param params: the parameters (or parameter groups) to optimise
    :param lr: the initial learning rate
    :param kwargs: the user's ``optimizer_kwargs``; not modified
    :return: the optimizer
    """
    kwargs = dict(kwargs or {})
    if issubclass(optimizer_class, _FOREACH) and "foreach" not in kwargs and not kwargs.get("fused"):
        kwargs["foreach"] = True
    return optimizer_class(params, lr=lr, **kwargs)
