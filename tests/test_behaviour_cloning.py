"""Behaviour cloning of the escort env's scripted policy (MA2DBT's optional warm start, issue 14 item 8).

The demonstrations are checked by replaying their actions in a fresh env (same observations, rewards summed by
hand into the returns); the cloning by the share of teacher tokens the cloned policy picks deterministically;
DAgger's labels by asking a fresh teacher about the recorded states, episode by episode.
"""

import gymnasium as gym
import numpy as np
import pytest
import torch as th

import envs  # noqa: F401  (registers the ids)
from envs.escort import EscortVecEnv
from sb3_ma2dbt import MA2DBT
from sb3_ma2dbt.common.evaluation import RandomActor, ScriptedActor
from sb3_ma2dbt.ma2dbt.behaviour_cloning import (
    Demonstrations,
    allowed,
    behaviour_clone,
    collect_corrections,
    collect_demonstrations,
    dagger,
    discounted_returns,
)

KWARGS = {"level": "recon", "max_cycles": 40}


def test_discounted_returns_by_hand():
    returns = discounted_returns([1.0, 0.0, 2.0], 0.5)
    assert returns == pytest.approx([1.0 + 0.5 * 0.0 + 0.25 * 2.0, 0.0 + 0.5 * 2.0, 2.0])


@pytest.fixture(scope="module")
def demos():
    env = gym.make("EscortEnv-v0", **KWARGS)
    out = collect_demonstrations(env, ScriptedActor(), seeds=[5, 6], gamma=0.9)
    env.close()
    return out


def test_demonstrations_replay_in_a_fresh_env(demos):
    lengths = [int(m["length"]) for m in demos.episode_metrics]
    assert len(demos.observations) == len(demos.actions) == len(demos.returns) == sum(lengths)
    env = gym.make("EscortEnv-v0", **KWARGS)
    start = 0
    for seed, length in zip([5, 6], lengths):
        obs, _ = env.reset(seed=seed)
        rewards = []
        for t in range(length):
            np.testing.assert_array_equal(obs, demos.observations[start + t])
            mask = env.unwrapped.action_masks()
            np.testing.assert_array_equal(mask, demos.action_masks[start + t])
            obs, reward, terminated, truncated, _ = env.step(demos.actions[start + t])
            rewards.append(reward)
        assert terminated or truncated
        by_hand = sum(0.9**k * r for k, r in enumerate(rewards))
        assert demos.returns[start] == pytest.approx(by_hand, rel=1e-5)
        start += length
    env.close()


def _accuracy(model, demos) -> float:
    predicted, _ = model.predict(demos.observations, deterministic=True, action_masks=demos.action_masks)
    return float(np.mean(predicted == demos.actions))


@pytest.fixture(scope="module")
def clone(demos):
    """One policy cloned on the demonstrations, with what the fresh policy did before the cloning."""
    venv = EscortVecEnv(2, seed=0, **KWARGS)
    model = MA2DBT("MlpPolicy", venv, seed=0, policy_kwargs={"value_norm": True, "d_model": 32})
    accuracy = _accuracy(model, demos)
    _, _, log_prob = model.policy.sample(th.as_tensor(demos.observations), action_masks=th.as_tensor(demos.action_masks))
    history = behaviour_clone(model, demos, epochs=60, batch_size=64, learning_rate=3e-3)
    yield {"model": model, "history": history, "accuracy_before": accuracy, "log_prob_before": log_prob}
    venv.close()


def test_cloning_makes_the_policy_pick_the_teachers_options(demos, clone):
    history, before = clone["history"], clone["accuracy_before"]
    after = _accuracy(clone["model"], demos)
    assert history[-1]["nll"] < 0.5 * history[0]["nll"]
    assert history[-1]["value_loss"] < history[0]["value_loss"]
    assert after > 0.9 and after > before + 0.3, (before, after)


def test_a_clones_rollout_log_probs_are_its_training_log_probs(demos, clone):
    """A clone is nearly deterministic (large logits): the compiled decision's log π of what it samples still equals
    the teacher-forced pass's, so PPO's first ratios after a warm start are 1 (the fine-tune's step size alone moves
    the policy; docs/results/escort_warm_start_probes_jam3.md)."""
    policy = clone["model"].policy
    obs = th.as_tensor(demos.observations)
    masks = th.as_tensor(demos.action_masks)
    actions, _, log_prob = policy.sample(obs, action_masks=masks)  # the rollout's decision (compiled where it runs)
    _, log_prob_tf, _ = policy.evaluate_actions(obs, actions, masks)
    # the clone is far more certain than the fresh policy (joint log π of its own samples) ...
    assert float(log_prob.sum(-1).mean()) > 0.3 * float(clone["log_prob_before"].sum(-1).mean())
    # ... and its rollout and training passes agree on every token
    th.testing.assert_close(log_prob_tf, log_prob, atol=1e-4, rtol=0)


def test_an_action_outside_the_masks_is_refused(demos):
    venv = EscortVecEnv(1, seed=0, **KWARGS)
    model = MA2DBT("MlpPolicy", venv, seed=0, policy_kwargs={"d_model": 16})
    masks = demos.action_masks.copy()
    masks[:, : model.policy.nvec_agent[0]] = False  # no flight direction of agent 0 allowed ...
    masks[:, 0] = True  # ... but option 0, which the teacher may not have taken
    taken = demos.actions[:, 0] != 0
    assert taken.any()
    bad = type(demos)(demos.observations, demos.actions, masks, demos.returns, demos.episode_metrics)
    assert not allowed(demos.actions, masks, model.policy.nvec_agent)[taken].any()
    assert allowed(demos.actions, demos.action_masks, model.policy.nvec_agent).all()
    with pytest.raises(ValueError, match="probability 0"):
        behaviour_clone(model, bad, epochs=1)
    venv.close()


def test_decisions_outside_the_masks_can_be_dropped(demos):
    nvec = np.array([5, 3, 3])  # recon: flight direction, speed, scan
    masks = demos.action_masks.copy()
    width = int(nvec.sum())
    rows = np.flatnonzero(demos.actions[:, 0] != 0)[:3]  # agent 0 flew: forbid its flight option in three rows
    masks[rows, demos.actions[rows, 0]] = False
    bad = type(demos)(demos.observations, demos.actions, masks, demos.returns, demos.episode_metrics)
    kept, dropped = bad.within_masks(nvec)
    assert dropped == len(rows) == 3 and len(kept.actions) == len(demos.actions) - 3
    assert width == masks.shape[1] // (demos.actions.shape[1] // 3)
    kept_again, none = demos.within_masks(nvec)
    assert none == 0 and len(kept_again.actions) == len(demos.actions)


def _teacher_labels(observations: np.ndarray, lengths: list[int], seeds: list[int]) -> np.ndarray:
    """A fresh scripted policy shown each recorded episode's observations in order: what it would do in each."""
    env = gym.make("EscortEnv-v0", **KWARGS)
    teacher, labels, start = ScriptedActor(), [], 0
    for seed, length in zip(seeds, lengths):
        env.reset(seed=seed)
        teacher.reset(env)
        for t in range(length):
            # the scripted policy reads only the observation (and which agents live, which every row shows)
            labels.append(teacher(observations[start + t], env))
        start += length
    env.close()
    return np.stack(labels)


def test_corrections_label_the_learners_states_with_the_teachers_actions(demos):
    env = gym.make("EscortEnv-v0", **KWARGS)
    seeds = [5, 6]
    corrections = collect_corrections(env, RandomActor(seed=3), ScriptedActor(), seeds, gamma=0.9)
    env.close()
    lengths = [int(m["length"]) for m in corrections.episode_metrics]
    assert len(corrections.observations) == len(corrections.actions) == len(corrections.returns) == sum(lengths)
    # the random learner drove: the states are not the teacher's own episode's ...
    assert not np.array_equal(corrections.observations[:40], demos.observations[:40])
    # ... and the labels are what a fresh teacher does when shown those states in order
    np.testing.assert_array_equal(corrections.actions, _teacher_labels(corrections.observations, lengths, seeds))


def test_corrections_with_the_teacher_always_playing_are_its_demonstrations(demos):
    env = gym.make("EscortEnv-v0", **KWARGS)
    same = collect_corrections(env, RandomActor(seed=3), ScriptedActor(), [5, 6], gamma=0.9, beta=1.0)
    env.close()
    np.testing.assert_array_equal(same.observations, demos.observations)
    np.testing.assert_array_equal(same.actions, demos.actions)
    np.testing.assert_allclose(same.returns, demos.returns)
    with pytest.raises(ValueError, match="beta"):
        collect_corrections(env, RandomActor(), ScriptedActor(), [5], gamma=0.9, beta=1.5)


def test_concat_keeps_every_row_in_order(demos):
    both = Demonstrations.concat([demos, demos])
    n = len(demos.actions)
    assert len(both.actions) == 2 * n and len(both.episode_metrics) == 2 * len(demos.episode_metrics)
    np.testing.assert_array_equal(both.observations[n:], demos.observations)
    np.testing.assert_array_equal(both.action_masks[:n], demos.action_masks)
    unmasked = Demonstrations(demos.observations, demos.actions, None, demos.returns, [])
    with pytest.raises(ValueError, match="masks"):
        Demonstrations.concat([demos, unmasked])


def test_dagger_aggregates_each_rounds_labels_and_fits_them(demos):
    venv = EscortVecEnv(2, seed=0, **KWARGS)
    model = MA2DBT("MlpPolicy", venv, seed=0, policy_kwargs={"value_norm": True, "d_model": 32})
    behaviour_clone(model, demos, epochs=20, batch_size=64, learning_rate=3e-3)
    clone = MA2DBT("MlpPolicy", venv, seed=0, policy_kwargs={"value_norm": True, "d_model": 32})
    clone.policy.load_state_dict(model.policy.state_dict())
    env = gym.make("EscortEnv-v0", **KWARGS)
    rounds = [[7], [8]]
    logged = []
    aggregate, history = dagger(
        model, env, ScriptedActor(), demos, rounds, epochs=30, batch_size=64, learning_rate=3e-3, log=logged.append
    )
    env.close()
    assert logged == history and [h["round"] for h in history] == [1, 2]
    added = sum(h["team_steps"] for h in history)
    assert len(aggregate.actions) == len(demos.actions) + added == history[-1]["aggregate"]
    assert all(h["episodes"] == 1 and 0 <= h["played_success"] <= 1 for h in history)
    # the rows added are the teacher's labels of the clone's own states, and the clone has fitted them
    corrections = Demonstrations(
        aggregate.observations[len(demos.actions) :],
        aggregate.actions[len(demos.actions) :],
        aggregate.action_masks[len(demos.actions) :],
        aggregate.returns[len(demos.actions) :],
        [],
    )
    before, after = _accuracy(clone, corrections), _accuracy(model, corrections)
    # measured: 0.82 before the rounds, 0.90 after (and 0.88 on the teacher's own states)
    assert after > 0.85 and after > before + 0.05, (before, after)
    assert _accuracy(model, aggregate) > 0.85
    venv.close()
