"""The policies' optimizers take torch's multi-tensor (``foreach``) form unless the user chose another, and it trains
bitwise as the per-parameter loop does."""

from __future__ import annotations

import pytest
import torch as th

from sb3_ma2dbt import MA2DBT
from sb3_ma2dbt.common.optim import make_optimizer
from sb3_ma2dbt.maddpg import MADDPG
from sb3_ma2dbt.mappo import MAPPO

SMALL = {"d_model": 16, "transformer_kwargs": {"delight_n_min": 2, "delight_n_max": 4}}


def _params() -> list[th.nn.Parameter]:
    return [th.nn.Parameter(th.ones(3)), th.nn.Parameter(th.zeros(2, 2))]


@pytest.mark.parametrize(
    ("kwargs", "foreach", "fused"),
    [({}, True, None), ({"foreach": False}, False, None), ({"fused": True}, None, True), ({"eps": 1e-5}, True, None)],
)
def test_foreach_is_added_only_where_the_user_chose_neither_foreach_nor_fused(kwargs, foreach, fused):
    given = dict(kwargs)
    group = make_optimizer(th.optim.Adam, _params(), 1e-3, kwargs).param_groups[0]
    assert group["foreach"] is foreach
    assert group["fused"] is fused
    assert group["lr"] == 1e-3
    assert kwargs == given  # the caller's dict is left as it was


def test_an_optimizer_without_foreach_is_built_as_asked():
    optimizer = make_optimizer(th.optim.LBFGS, _params(), 0.5)
    assert "foreach" not in optimizer.param_groups[0]


def test_the_foreach_step_equals_the_loop_step_bitwise():
    """Independent of the package: torch's two forms of Adam over the same gradients."""
    results = []
    for foreach in (False, True):
        params = [th.nn.Parameter(th.linspace(-1.0, 1.0, 12).reshape(3, 4)), th.nn.Parameter(th.full((5,), 0.3))]
        optimizer = th.optim.Adam(params, lr=1e-2, eps=1e-5, foreach=foreach)
        generator = th.Generator().manual_seed(0)
        for _ in range(20):
            for p in params:
                p.grad = th.randn(p.shape, generator=generator)
            optimizer.step()
        results.append([p.detach().clone() for p in params])
    assert all(th.equal(a, b) for a, b in zip(*results, strict=True))


def _trained_ma2dbt(policy_kwargs: dict | None = None, **kwargs) -> MA2DBT:
    settings = {"n_steps": 16, "batch_size": 8, "n_epochs": 2, "seed": 0, "device": "cpu"}
    model = MA2DBT("CoordinationGame-v0", policy_kwargs=policy_kwargs or SMALL, **settings, **kwargs)
    return model.learn(32)


def test_ma2dbt_trains_bitwise_as_with_the_loop_optimizer_and_its_critic_uses_foreach():
    default = _trained_ma2dbt(baseline="counterfactual")
    loop = _trained_ma2dbt(
        baseline="counterfactual", policy_kwargs={**SMALL, "optimizer_kwargs": {"eps": 1e-5, "foreach": False}}
    )
    assert default.policy.optimizer.param_groups[0]["foreach"] is True
    assert loop.policy.optimizer.param_groups[0]["foreach"] is False
    assert default.critic_optimizer.param_groups[0]["foreach"] is True
    for a, b in zip(default.policy.parameters(), loop.policy.parameters(), strict=True):
        assert th.equal(a, b)
    untrained = MA2DBT("CoordinationGame-v0", baseline="counterfactual", seed=0, device="cpu", policy_kwargs=SMALL)
    assert not th.equal(default.policy.action_head.weight, untrained.policy.action_head.weight)  # it did train


def test_mappo_and_maddpg_use_foreach_by_default():
    mappo = MAPPO("MlpPolicy", "CoordinationGame-v0", n_steps=8, batch_size=8, seed=0, device="cpu")
    maddpg = MADDPG("MlpPolicy", "CoordinationGame-v0", seed=0, device="cpu")
    assert mappo.policy.optimizer.param_groups[0]["foreach"] is True
    assert maddpg.policy.actor_optimizer.param_groups[0]["foreach"] is True
    assert maddpg.policy.critic_optimizer.param_groups[0]["foreach"] is True


def test_the_optimizer_benchmark_times_every_form_and_leaves_the_parameters_as_they_were():
    from sb3_ma2dbt.benchmarks.optimizer_step import FORMS, time_steps

    params = _params()
    before = [p.detach().clone() for p in params]
    times = time_steps(params, steps=2, repeats=2)
    assert {"loop", "foreach"} <= set(times) <= set(FORMS) and all(t > 0 for t in times.values())
    assert all(th.equal(p, q) for p, q in zip(params, before, strict=True))
