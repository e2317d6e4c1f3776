"""The masked log-softmax against float64 references, and the product view's option masks by enumeration."""

import itertools

import numpy as np
import pytest
import torch as th

from sb3_ma2dbt import MA2DBT, TeamEnv
from sb3_ma2dbt.common.masked_softmax import masked_log_softmax
from tests.dummy_envs import DyingEnv


def _reference(logits: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """π in float64 from the allowed options alone (uniform over all options when none is allowed)."""
    if not valid.any():
        return np.full(len(logits), 1.0 / len(logits))
    z = logits[valid].astype(np.float64)
    e = np.exp(z - z.max())
    probs = np.zeros(len(logits))
    probs[valid] = e / e.sum()
    return probs


@pytest.mark.parametrize("scale", [0.01, 1.0, 30.0, 300.0])
def test_probabilities_match_a_float64_softmax_over_the_allowed_options(scale):
    g = np.random.default_rng(int(scale * 100))
    for m in (1, 2, 7, 64, 3780):
        logits = (g.standard_normal((6, m)) * scale).astype(np.float32)
        valid = g.random((6, m)) < 0.4
        valid[0] = False  # nothing allowed: uniform
        valid[1] = True
        log_p, probs = masked_log_softmax(th.from_numpy(logits), th.from_numpy(valid))
        for row in range(6):
            expected = _reference(logits[row], valid[row])
            np.testing.assert_allclose(probs[row].numpy(), expected, rtol=1e-5, atol=1e-7)
            allowed = valid[row] if valid[row].any() else np.ones(m, dtype=bool)
            assert (probs[row].numpy()[~allowed] == 0).all()  # masked: exactly 0
            tail = expected > 1e-30  # where float32 can hold log π
            np.testing.assert_allclose(log_p[row].numpy()[tail], np.log(expected[tail]), rtol=1e-5, atol=1e-4)
            assert (log_p[row].numpy()[~allowed] < -1e7).all()
        assert th.isfinite(-(probs * log_p).sum(-1)).all()


def test_gradients_match_the_float64_log_softmax_of_the_allowed_subset():
    g = th.Generator().manual_seed(3)
    logits = th.randn(4, 9, generator=g) * 3
    valid = th.rand(4, 9, generator=g) < 0.6
    valid[:, 0] = True
    weights = th.randn(4, 9, generator=g)
    x = logits.clone().requires_grad_(True)
    log_p, probs = masked_log_softmax(x, valid)
    entropy = -(probs * log_p).sum(-1)
    ((log_p * weights * valid).sum() + entropy.sum()).backward()
    # reference: each row's log-softmax over its allowed subset only, float64
    expected = th.zeros(4, 9, dtype=th.float64)
    for row in range(4):
        idx = valid[row].nonzero().squeeze(-1)
        z = logits[row, idx].double().requires_grad_(True)
        lp = z - th.logsumexp(z, 0)
        ((lp * weights[row, idx].double()).sum() - (lp.exp() * lp).sum()).backward()
        expected[row, idx] = z.grad
    th.testing.assert_close(x.grad.double(), expected, rtol=1e-5, atol=1e-6)


def test_product_view_masks_by_enumeration():
    nvec = (3, 2, 4)
    env = TeamEnv(DyingEnv(n_agents=2, nvec=nvec))
    policy = MA2DBT("MlpPolicy", env, policy_kwargs={"split_actions": False, "d_model": 16}, n_steps=8, batch_size=8).policy
    g = np.random.default_rng(0)
    flat = g.random((5, 2 * sum(nvec))) < 0.6
    masks = policy.token_masks(th.from_numpy(flat), 5).numpy()
    assert masks.shape == (5, 2, int(np.prod(nvec)))
    for b, agent in itertools.product(range(5), range(2)):
        per_sub = np.split(flat[b, agent * sum(nvec) : (agent + 1) * sum(nvec)], np.cumsum(nvec)[:-1])
        expected = [all(per_sub[j][c] for j, c in enumerate(combo)) for combo in itertools.product(*map(range, nvec))]
        assert masks[b, agent].tolist() == expected
