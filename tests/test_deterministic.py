"""Determinism, for every registered algorithm: the same seed gives the same weights, another seed other weights."""

from __future__ import annotations

import torch as th


def test_same_seed_same_weights(algorithm, make_model, rollout_steps):
    def train(seed: int) -> list[th.Tensor]:
        model = make_model(algorithm.name, seed=seed)
        model.learn(3 * rollout_steps(model))  # three updates (off-policy: three rounds of train_freq)
        return [p.detach().clone() for p in model.policy.state_dict().values()]  # parameters and buffers

    a, b, c = train(3), train(3), train(4)
    assert all(th.equal(x, y) for x, y in zip(a, b, strict=True))
    assert not all(th.equal(x, y) for x, y in zip(a, c, strict=True))
