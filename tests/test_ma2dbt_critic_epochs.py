"""``critic_epochs``: the Q critic's own number of passes over each rollout, counted in optimizer steps."""

from __future__ import annotations

import pytest
import torch as th

from sb3_ma2dbt import MA2DBT

SMALL = {"d_model": 16, "transformer_kwargs": {"delight_n_min": 2, "delight_n_max": 4}}
N_STEPS, BATCH = 16, 8  # one env: two minibatches per pass


def _model(**kwargs) -> MA2DBT:
    settings = {"n_steps": N_STEPS, "batch_size": BATCH, "n_epochs": 2, "baseline": "counterfactual", "seed": 0}
    settings.update(kwargs)
    return MA2DBT("CoordinationGame-v0", policy_kwargs=SMALL, device="cpu", **settings)


def _count_steps(optimizer: th.optim.Optimizer) -> list[int]:
    calls = [0]
    step = optimizer.step

    def counted(*args, **kwargs):
        calls[0] += 1
        return step(*args, **kwargs)

    optimizer.step = counted  # type: ignore[method-assign]
    return calls


@pytest.mark.parametrize(("critic_epochs", "critic_steps"), [(None, 4), (1, 2), (2, 4), (5, 10)])
def test_the_critic_takes_one_step_per_minibatch_of_each_of_its_passes(critic_epochs, critic_steps):
    model = _model(critic_epochs=critic_epochs)
    assert model.n_envs == 1
    actor, critic = _count_steps(model.policy.optimizer), _count_steps(model.critic_optimizer)
    model.learn(N_STEPS)  # one rollout, one update
    assert actor[0] == 2 * N_STEPS // BATCH  # the actor's schedule does not change
    assert critic[0] == critic_steps


def test_the_critics_extra_passes_leave_the_actor_as_it_was():
    vectors = {}
    for critic_epochs in (None, 5):
        model = _model(critic_epochs=critic_epochs)
        model.learn(N_STEPS)
        vectors[critic_epochs] = (
            th.nn.utils.parameters_to_vector(model.policy.parameters()).detach(),
            th.nn.utils.parameters_to_vector(model.critic.parameters()).detach(),
        )
    assert th.equal(vectors[None][0], vectors[5][0])  # the advantages were fixed before the update
    assert not th.equal(vectors[None][1], vectors[5][1])


def test_a_target_kl_stop_ends_the_actor_not_the_critics_own_passes():
    # A KL bound no update can meet: the first minibatch (ratio 1, KL 0) steps, the second stops the update.
    for critic_epochs, critic_steps in ((None, 1), (3, 1 + 4)):
        model = _model(critic_epochs=critic_epochs, target_kl=1e-12)
        actor, critic = _count_steps(model.policy.optimizer), _count_steps(model.critic_optimizer)
        model.learn(N_STEPS)
        assert actor[0] == 1
        # critic_epochs=3: one step beside the actor's, then the stopped epoch counts as done and passes 1 and 2
        # remain, two steps each; unset, the critic stops with the actor.
        assert critic[0] == critic_steps


@pytest.mark.parametrize(("kwargs", "needle"), [({"critic_epochs": 0}, "must be ≥ 1"), ({"baseline": "gae"}, "Q baseline")])
def test_a_bad_critic_epochs_is_refused_by_name(kwargs, needle):
    with pytest.raises(ValueError, match=needle):
        _model(**{"critic_epochs": 3, **kwargs})
