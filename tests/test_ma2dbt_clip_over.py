"""``clip_over``: PPO's clipped surrogate with one ratio per token (eq. 14), per agent or per team-step.

The surrogate is checked against a plain loop written from its definition (products of the tokens' ratios per
group, the group's mean advantage, min of the unclipped and clipped terms), and its gradient against the closed
form inside and outside the trust region.
"""

from __future__ import annotations

import csv
import math

import pytest
import torch as th
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.logger import configure

from sb3_ma2dbt import MA2DBT, TeamEnv
from sb3_ma2dbt.ma2dbt.ma2dbt import clipped_surrogate
from tests.dummy_envs import DyingEnv


def _reference(log_ratio: list[list[float]], adv: list[list[float]], eps: float, groups: list[int] | None) -> float:
    """−(1 / (B·L)) Σ over (team-step, group) of min(r A, clip(r) A), r the product of the group's token ratios."""
    terms = []
    for lr_row, adv_row in zip(log_ratio, adv, strict=True):
        members = (
            [[t] for t in range(len(lr_row))]
            if groups is None
            else [[t for t, g in enumerate(groups) if g == k] for k in sorted(set(groups))]
        )
        for tokens in members:
            r = math.exp(sum(lr_row[t] for t in tokens))
            a = sum(adv_row[t] for t in tokens) / len(tokens)
            terms.append(min(r * a, min(max(r, 1 - eps), 1 + eps) * a))
    return -sum(terms) / (len(log_ratio) * len(log_ratio[0]))


@pytest.mark.parametrize("groups", [None, [0, 0, 1, 1, 1, 2], [0, 0, 0, 0, 0, 0], [2, 0, 1, 0, 2, 1]])
def test_surrogate_matches_a_loop_over_groups(groups):
    gen = th.Generator().manual_seed(0)
    log_ratio = 0.3 * th.randn(5, 6, generator=gen, dtype=th.float64)  # large enough that some ratios clip
    adv = th.randn(5, 6, generator=gen, dtype=th.float64)
    g = None if groups is None else th.tensor(groups)
    n_groups = 0 if groups is None else len(set(groups))
    loss, ratio = clipped_surrogate(log_ratio, adv, 0.2, g, n_groups)
    assert loss.item() == pytest.approx(_reference(log_ratio.tolist(), adv.tolist(), 0.2, groups), rel=1e-12)
    assert ratio.shape == (5, 6 if groups is None else n_groups)
    clipped = ((ratio - 1).abs() > 0.2).double().mean().item()
    assert 0.0 < clipped < 1.0  # the case covers both sides of the trust region


def test_one_token_per_group_is_eq_14():
    gen = th.Generator().manual_seed(1)
    log_ratio, adv = 0.3 * th.randn(4, 6, generator=gen), th.randn(4, 6, generator=gen)
    per_token = clipped_surrogate(log_ratio, adv, 0.2, None, 0)[0]
    singletons = clipped_surrogate(log_ratio, adv, 0.2, th.arange(6), 6)[0]
    th.testing.assert_close(per_token, singletons)


def test_team_gradient_is_the_joint_ratio_inside_the_region_and_zero_where_clipped():
    # Team-step 0: joint log-ratio 0.05 (inside), advantage 2. Team-step 1: joint log-ratio 0.5 (r = 1.65 > 1.2),
    # advantage 1: the clipped term is the minimum and has no gradient.
    log_ratio = th.tensor([[0.02, 0.01, 0.02], [0.2, 0.2, 0.1]], dtype=th.float64, requires_grad=True)
    adv = th.tensor([[2.0, 2.0, 2.0], [1.0, 1.0, 1.0]], dtype=th.float64)
    loss, _ = clipped_surrogate(log_ratio, adv, 0.2, th.zeros(3, dtype=th.long), 1)
    loss.backward()
    # loss = −(r_0 · 2 + 1.2 · 1) / (2 · 3) (B = 2 team-steps of L = 3 tokens), d r_0 / d log r_t = r_0 for every
    # token t of team-step 0
    assert loss.item() == pytest.approx(-(2 * math.exp(0.05) + 1.2) / 6)
    th.testing.assert_close(log_ratio.grad[0], th.full((3,), -2 * math.exp(0.05) / 6, dtype=th.float64))
    th.testing.assert_close(log_ratio.grad[1], th.zeros(3, dtype=th.float64))


@pytest.mark.parametrize("groups", [[0, 0, 1, 1, 1, 2], [0, 0, 0, 0, 0, 0], [0, 1, 2, 3, 4, 5]])
def test_at_ratio_one_every_grouping_gives_each_token_eq_14s_gradient(groups):
    # At π = π_old (every ratio 1, nothing clipped) with the team's advantage on every token, as gae gives, eq. 14's
    # loss −(1 / (B·L)) Σ_t r_t Â has d / d log r_t = −Â_b / (B·L) for each token of team-step b; a grouped ratio
    # r_g = Π r_t has d r_g / d log r_t = 1 there, so the grouped loss must give the same per-token gradient (its
    # weight against vf_coef and ent_coef does not depend on clip_over).
    adv_per_step = th.tensor([1.5, -0.5, 2.0, 0.25], dtype=th.float64)
    adv = adv_per_step[:, None].expand(4, 6).clone()
    log_ratio = th.zeros(4, 6, dtype=th.float64, requires_grad=True)
    loss, _ = clipped_surrogate(log_ratio, adv, 0.2, th.tensor(groups), len(set(groups)))
    loss.backward()
    expected = (-adv_per_step / (4 * 6))[:, None].expand(4, 6)
    th.testing.assert_close(log_ratio.grad, expected)
    # its value is G / L of eq. 14's −mean Â: one term per group, each with the gradient of its |g| tokens' terms
    assert loss.item() == pytest.approx(-len(set(groups)) / 6 * adv_per_step.mean().item())


def _env(n_envs: int = 2):
    return make_vec_env(lambda: TeamEnv(DyingEnv(n_agents=3, horizon=4)), n_envs=n_envs, seed=0)


def test_unknown_clip_over_and_a_critic_baseline_are_refused():
    with pytest.raises(ValueError, match="clip_over must be one of"):
        MA2DBT("MlpPolicy", _env(1), clip_over="joint")
    with pytest.raises(ValueError, match="per-token advantages of baseline='counterfactual'"):
        MA2DBT("MlpPolicy", _env(1), clip_over="agent", baseline="counterfactual")


@pytest.mark.parametrize("clip_over", ["agent", "team"])
def test_grouped_clipping_trains_logs_and_is_saved(tmp_path, clip_over):
    model = MA2DBT("MlpPolicy", _env(), n_steps=16, batch_size=8, n_epochs=3, learning_rate=3e-2, clip_over=clip_over, seed=0)
    model.set_logger(configure(str(tmp_path), ["csv"]))
    before = [p.detach().clone() for p in model.policy.parameters()]
    model.learn(64)
    assert any(not th.equal(b, p) for b, p in zip(before, model.policy.parameters(), strict=True))
    with open(tmp_path / "progress.csv") as handle:
        rows = [row for row in csv.DictReader(handle) if row.get("train/clip_fraction")]
    assert rows and all(0.0 <= float(row["train/clip_fraction"]) <= 1.0 for row in rows)
    model.save(tmp_path / "m.zip")
    assert MA2DBT.load(tmp_path / "m.zip").clip_over == clip_over


def test_agent_clipping_with_one_sub_action_per_agent_is_token_clipping():
    # One token per agent: each agent group is one token, so the updates are the same, weight for weight.
    def env():
        return make_vec_env(lambda: TeamEnv(DyingEnv(n_agents=3, horizon=4, nvec=(3,))), n_envs=2, seed=0)

    trained = []
    for clip_over in ("token", "agent", "team"):  # built and trained one after the other: SB3 seeds the global RNGs
        model = MA2DBT(
            "MlpPolicy", env(), n_steps=16, batch_size=8, n_epochs=2, learning_rate=3e-2, clip_over=clip_over, seed=0
        )
        trained.append([p.detach().clone() for p in model.learn(32).policy.parameters()])
    for a, b in zip(trained[0], trained[1], strict=True):
        th.testing.assert_close(a, b, rtol=0, atol=0)
    assert any(not th.equal(a, c) for a, c in zip(trained[0], trained[2], strict=True))  # one team ratio differs
