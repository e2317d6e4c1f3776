"""Value normalisation with running statistics kept in registered buffers (so they are saved).

MAPPO (Yu et al., "The Surprising Effectiveness of PPO in Cooperative Multi-Agent Games", NeurIPS 2022
Datasets and Benchmarks, section 4.1 "Value normalization") trains the critic on returns standardised by
running estimates of their mean and variance, and de-normalises the critic's output wherever a value in
return units is needed (GAE, bootstrapping). Here the statistics are exact running moments over every
value target seen so far (the parallel update of Chan, Golub & LeVeque, 1979), held as ``register_buffer``
tensors: they move with ``.to(device)``, are part of ``state_dict()`` and therefore of the saved zip (the
reference MAT/MAPPO normaliser keeps them as plain attributes, so they are lost on save).
"""

from __future__ import annotations

import numpy as np
import torch as th
from torch import nn

__all__ = ["ValueNorm"]


class ValueNorm(nn.Module):
    """Running mean and variance of scalar value targets, with ``normalize`` and ``denormalize``.

    :param epsilon: floor of the variance (and the prior count, so the first update dominates)
    """

    running_mean: th.Tensor
    running_var: th.Tensor
    count: th.Tensor

    def __init__(self, epsilon: float = 1e-5) -> None:
        super().__init__()
        self.epsilon = epsilon
        self.register_buffer("running_mean", th.zeros((), dtype=th.float64))
        self.register_buffer("running_var", th.ones((), dtype=th.float64))
        self.register_buffer("count", th.tensor(epsilon, dtype=th.float64))

    @th.no_grad()
    def update(self, values: th.Tensor | np.ndarray) -> None:
        """Fold a batch of value targets into the running moments.

        :param values: any shape; every element is one sample
        """
        x = th.as_tensor(values, dtype=th.float64, device=self.running_mean.device).reshape(-1)
        if x.numel() == 0:
            return
        batch_mean = x.mean()
        batch_var = x.var(unbiased=False)
        batch_count = float(x.numel())
        delta = batch_mean - self.running_mean
        total = self.count + batch_count
        new_mean = self.running_mean + delta * batch_count / total
        m2 = self.running_var * self.count + batch_var * batch_count + delta**2 * self.count * batch_count / total
        self.running_mean.copy_(new_mean)
        self.running_var.copy_(m2 / total)
        self.count.copy_(total)

    def _std(self) -> th.Tensor:
        return th.sqrt(th.clamp(self.running_var, min=self.epsilon))

    def normalize(self, values: th.Tensor) -> th.Tensor:
        """``(v - mean) / std`` in the dtype of ``values``.

        :param values: values in return units
        :return: standardised values
        """
        return ((values - self.running_mean) / self._std()).to(values.dtype)

    def denormalize(self, values: th.Tensor) -> th.Tensor:
        """``v * std + mean`` in the dtype of ``values``.

        :param values: standardised values (the critic's output)
        :return: values in return units
        """
        return (values * self._std() + self.running_mean).to(values.dtype)
