"""The critic baselines (paper section III.C) against hand and exhaustive computations, and training with each."""

import csv
import itertools

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3.common.logger import configure

from sb3_ma2dbt import MA2DBT, MA2DT, MA2T, MAT, TeamEnv
from sb3_ma2dbt.ma2dbt.baselines import (
    BASELINES,
    counterfactual_advantage,
    optimal_advantage,
    optimal_weights,
    q_minus_v_advantage,
    td_lambda_targets,
)
from sb3_ma2dbt.ma2dbt.critic import TokenQCritic
from tests.dummy_envs import DyingEnv

SMALL = {"d_model": 16, "transformer_kwargs": {"delight_n_min": 2, "delight_n_max": 4}}
FAST = {"n_steps": 16, "batch_size": 16, "n_epochs": 2}


# ---------------------------------------------------------------- formulas, by hand
def test_counterfactual_by_hand():
    q = th.tensor([[[1.0, 4.0, -2.0], [0.5, 0.0, 3.0]]])  # (B=1, L=2, m=3)
    pi = th.tensor([[[0.2, 0.5, 0.3], [0.0, 0.25, 0.75]]])
    tokens = th.tensor([[1, 2]])
    adv = counterfactual_advantage(q, pi, tokens)
    # token 0: 4 - (0.2·1 + 0.5·4 + 0.3·(−2)) = 4 - 1.6 = 2.4; token 1: 3 - (0.25·0 + 0.75·3) = 0.75
    th.testing.assert_close(adv, th.tensor([[2.4, 0.75]]))


def test_optimal_weights_by_hand_and_by_autograd():
    pi = th.tensor([0.2, 0.5, 0.3])
    # ‖π‖² = 0.04 + 0.25 + 0.09 = 0.38; w = π (1.38 − 2π) = [0.2·0.98, 0.5·0.38, 0.3·0.78]
    th.testing.assert_close(optimal_weights(pi.view(1, 1, 3)).view(3), th.tensor([0.196, 0.19, 0.234]))
    # w_a = π_a ‖∇_z log softmax(z)_a‖² for the logits z of π
    z = th.log(pi).requires_grad_(True)
    norms = []
    for a in range(3):
        (grad,) = th.autograd.grad(th.log_softmax(z, -1)[a], z)
        norms.append(grad.pow(2).sum())
    th.testing.assert_close(optimal_weights(pi.view(1, 1, 3)).view(3), pi * th.stack(norms))


def test_optimal_baseline_minimises_the_gradient_variance():
    pi = th.tensor([0.1, 0.6, 0.3])
    q = th.tensor([5.0, -1.0, 2.0])
    z = th.log(pi)
    grads = th.eye(3) - pi  # ∇_z log π(a) = e_a − π, row a

    def variance(b: float) -> float:  # trace of Cov over a ~ π of (Q(a) − b) ∇ log π(a)
        g = (q - b).unsqueeze(1) * grads
        mean = (pi.unsqueeze(1) * g).sum(0)
        return float((pi * ((g - mean) ** 2).sum(1)).sum())

    best = float(q[1] - optimal_advantage(q.view(1, 1, 3), pi.view(1, 1, 3), th.tensor([[1]])).item())
    scan = np.linspace(-5, 8, 2601)
    assert abs(scan[np.argmin([variance(b) for b in scan])] - best) < 0.01
    assert th.allclose(th.softmax(z, -1), pi)


def test_optimal_advantage_by_hand_and_masked_options_never_count():
    q = th.tensor([[[1.0, 4.0, 100.0]]])
    pi = th.tensor([[[0.5, 0.5, 0.0]]])  # option 2 masked: π = 0, its Q must not matter
    # w = π (1 + 0.5 − 2π) = [0.25, 0.25, 0]; b = (0.25 + 1) / 0.5 = 2.5
    th.testing.assert_close(optimal_advantage(q, pi, th.tensor([[1]])), th.tensor([[1.5]]))
    th.testing.assert_close(counterfactual_advantage(q, pi, th.tensor([[0]])), th.tensor([[-1.5]]))


def test_q_minus_v_by_hand():
    adv = q_minus_v_advantage(th.tensor([3.0]), th.tensor([[1.0, 2.5]]), th.tensor([0, 0, 1, 1]))
    th.testing.assert_close(adv, th.tensor([[2.0, 2.0, 0.5, 0.5]]))


def test_td_lambda_targets_by_hand():
    gamma, lam = 0.9, 0.8
    rewards = th.tensor([[1.0], [2.0], [3.0]])
    next_q = th.tensor([[10.0], [20.0], [30.0]])  # Q̂(s_{t+1}, a_{t+1})
    dones = th.tensor([[0.0], [0.0], [0.0]])
    g2 = 3 + 0.9 * 30
    g1 = 2 + 0.9 * (0.2 * 20 + 0.8 * g2)
    g0 = 1 + 0.9 * (0.2 * 10 + 0.8 * g1)
    th.testing.assert_close(td_lambda_targets(rewards, next_q, dones, gamma, lam), th.tensor([[g0], [g1], [g2]]))
    dones = th.tensor([[0.0], [1.0], [0.0]])  # step 1 ends an episode: nothing flows back across it
    g1 = 2.0
    g0 = 1 + 0.9 * (0.2 * 10 + 0.8 * g1)
    th.testing.assert_close(td_lambda_targets(rewards, next_q, dones, gamma, lam), th.tensor([[g0], [g1], [g2]]))
    # λ = 1 with no bootstrap inside: Monte Carlo returns plus the final bootstrap
    mc = td_lambda_targets(rewards, next_q, th.zeros(3, 1), 0.5, 1.0)
    th.testing.assert_close(mc, th.tensor([[1 + 0.5 * 2 + 0.25 * 3 + 0.125 * 30], [2 + 0.5 * 3 + 0.25 * 30], [3 + 0.5 * 30]]))


# ---------------------------------------------------------------- an autoregressive toy: exact expectations
def _toy():
    """Two tokens of 3 options: π₁(a₁) and π₂(a₂ | a₁) from logits, and a joint Q table."""
    g = th.Generator().manual_seed(0)
    theta1 = th.randn(3, generator=g, dtype=th.float64).requires_grad_(True)
    theta2 = th.randn(3, 3, generator=g, dtype=th.float64).requires_grad_(True)  # row a₁
    q = 20.0 + 3.0 * th.randn(3, 3, generator=g, dtype=th.float64)  # large offset: a baseline matters
    return theta1, theta2, q


def _estimators(theta1, theta2, q, kind):
    """E[g] and tr Cov[g] of g(a) = Σ_t X̂_t(a) ∇ log π_t(a_t | a_<t), by enumerating the 9 joint actions."""
    pi1, pi2 = th.softmax(theta1, -1), th.softmax(theta2, -1)
    grads, probs = [], []
    for a1, a2 in itertools.product(range(3), range(3)):
        p = (pi1[a1] * pi2[a1, a2]).detach()
        q1_prefix = (pi2[a1] * q[a1]).sum().detach()  # Q₁(a₁) = E[Q | a₁] (the prefix critic, exact)
        if kind == "none":
            x1 = x2 = q[a1, a2]
        elif kind == "prefix":
            x1 = q1_prefix - (pi1 * (pi2 * q).sum(1)).sum().detach()  # Q₁(a₁) − V
            x2 = q[a1, a2] - q1_prefix  # Q(a₁, a₂) − Σ π₂ Q(a₁, ·)
        elif kind in ("counterfactual", "optimal"):
            # the paper's form: each token's baseline conditions on the other token's taken option
            q_t1 = q[:, a2]  # Q(·, a₂): token 1's options with token 2 held at a₂
            q_t2 = q[a1, :]
            if kind == "counterfactual":
                x1 = q[a1, a2] - (pi1 * q_t1).sum().detach()
                x2 = q[a1, a2] - (pi2[a1] * q_t2).sum().detach()
            else:
                w1, w2 = (
                    optimal_weights(pi1.detach().view(1, 1, 3)).view(3),
                    optimal_weights(pi2[a1].detach().view(1, 1, 3)).view(3),
                )
                x1 = q[a1, a2] - (w1 * q_t1).sum() / w1.sum()
                x2 = q[a1, a2] - (w2 * q_t2).sum() / w2.sum()
        log_p = th.log(pi1[a1]) * float(x1) + th.log(pi2[a1, a2]) * float(x2)
        grad = th.autograd.grad(log_p, [theta1, theta2], retain_graph=True)
        grads.append(th.cat([g.reshape(-1) for g in grad]))
        probs.append(p)
    grads_t, probs_t = th.stack(grads), th.stack(probs)
    mean = (probs_t.unsqueeze(1) * grads_t).sum(0)
    variance = (probs_t * ((grads_t - mean) ** 2).sum(1)).sum()
    return mean, float(variance)


def _true_gradient(theta1, theta2, q):
    pi1, pi2 = th.softmax(theta1, -1), th.softmax(theta2, -1)
    value = (pi1.unsqueeze(1) * pi2 * q).sum()
    grad = th.autograd.grad(value, [theta1, theta2])
    return th.cat([g.reshape(-1) for g in grad])


def test_prefix_baseline_is_unbiased_and_the_all_others_form_is_not():
    theta1, theta2, q = _toy()
    truth = _true_gradient(theta1, theta2, q)
    none_mean, _ = _estimators(theta1, theta2, q, "none")
    prefix_mean, _ = _estimators(theta1, theta2, q, "prefix")
    cf_mean, _ = _estimators(theta1, theta2, q, "counterfactual")
    th.testing.assert_close(none_mean, truth)  # REINFORCE is unbiased
    th.testing.assert_close(prefix_mean, truth)  # and so is the prefix baseline
    assert (cf_mean - truth).abs().max() > 1e-2  # the paper's form is biased for an autoregressive policy


def test_baselines_reduce_the_gradient_variance():
    theta1, theta2, q = _toy()
    _, v_none = _estimators(theta1, theta2, q, "none")
    _, v_prefix = _estimators(theta1, theta2, q, "prefix")
    _, v_cf = _estimators(theta1, theta2, q, "counterfactual")
    _, v_opt = _estimators(theta1, theta2, q, "optimal")
    assert v_prefix < 0.1 * v_none
    assert v_cf < 0.1 * v_none
    assert v_opt < 0.1 * v_none


def test_prefix_advantages_sum_to_q_minus_v():
    theta1, theta2, q = _toy()
    pi1, pi2 = th.softmax(theta1, -1).detach(), th.softmax(theta2, -1).detach()
    q1 = (pi2 * q).sum(1)  # Q₁(a₁) = E[Q | a₁]
    v = (pi1 * q1).sum()
    for a1, a2 in itertools.product(range(3), range(3)):
        q_tokens = th.stack([q1, q[a1]]).unsqueeze(0)  # (1, L=2, 3): token 0 over a₁, token 1 over a₂ given a₁
        probs = th.stack([pi1, pi2[a1]]).unsqueeze(0)
        adv = counterfactual_advantage(q_tokens, probs, th.tensor([[a1, a2]]))
        th.testing.assert_close(adv.sum(), q[a1, a2] - v)


# ---------------------------------------------------------------- the critic network
def test_critic_context_forms():
    col_index = th.tensor([[0, 1, 2], [3, 4, 0], [5, 6, 7]])
    col_valid = th.tensor([[True, True, True], [True, True, False], [True, True, True]])
    tokens = th.tensor([[0, 1, 2]])
    state = th.randn(1, 4)
    for context in ("all", "prefix"):
        critic = TokenQCritic(4, col_index, col_valid, 8, context=context, d_model=8)
        q = critic(state, tokens)
        assert q.shape == (1, 3, 3) and q[0, 1, 2] == 0.0  # padding holds 0
        for t in range(3):
            for changed in range(3):
                other = tokens.clone()
                other[0, changed] = (other[0, changed] + 1) % 2
                moved = not th.allclose(critic(state, other)[0, t], q[0, t])
                sees = changed != t if context == "all" else changed < t
                assert moved == sees, (context, t, changed)
    with pytest.raises(ValueError, match="critic context"):
        TokenQCritic(4, col_index, col_valid, 8, context="future")


# ---------------------------------------------------------------- training with every baseline
@pytest.mark.parametrize("order", ["agent", "action"])
@pytest.mark.parametrize("baseline", BASELINES)
def test_every_baseline_and_order_trains(baseline, order):
    model = MA2DBT(
        "MlpPolicy", "CoordinationGame-v0", baseline=baseline, policy_kwargs={**SMALL, "decision_order": order}, seed=0, **FAST
    )
    before = [p.detach().clone() for p in model.policy.parameters()]
    model.learn(32)
    assert all(th.isfinite(p).all() for p in model.policy.parameters())
    assert any(not th.equal(a, b) for a, b in zip(before, model.policy.parameters()))
    if baseline != "gae":
        assert model.critic is not None and model.state_source == "state" and model.state_dim == 3
        assert np.isfinite(model.rollout_buffer.critic_targets).all()


def test_critic_baselines_under_vec_normalize():
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    venv = VecNormalize(make_vec_env("CoordinationGame-v0", n_envs=2, seed=0), norm_obs=False)
    model = MA2DBT("MlpPolicy", venv, baseline="counterfactual", policy_kwargs=SMALL, seed=0, **FAST)
    model.learn(64)
    assert model.rollout_buffer.states.reshape(-1, 3).sum(1).min() == 1.0  # real one-hot states, never zeros


def test_critic_logs_and_falls_back_to_the_joint_observation(tmp_path):
    class NoState(DyingEnv):
        state = None  # no state(): the critic sees the joint observation

        def __init__(self):
            super().__init__(n_agents=2, horizon=3)
            del self.state_space

    model = MA2DBT("MlpPolicy", TeamEnv(NoState()), baseline="optimal", policy_kwargs=SMALL, seed=0, **FAST)
    assert model.state_source == "obs" and model.state_dim == 4
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn(32)
    with open(tmp_path / "progress.csv") as f:
        header = next(csv.reader(f))
    for key in ("train/critic_loss", "train/q_explained_variance", "train/advantage_mean", "train/advantage_std"):
        assert key in header


def test_save_load_restores_critic_target_and_optimizer(tmp_path):
    model = MA2DBT("MlpPolicy", "CoordinationGame-v0", baseline="counterfactual_prefix", policy_kwargs=SMALL, seed=1, **FAST)
    model.learn(48)
    model.save(tmp_path / "m.zip")
    loaded = MA2DBT.load(tmp_path / "m.zip", env=gym.make("CoordinationGame-v0"))
    assert loaded.baseline == "counterfactual_prefix" and loaded.critic.context == "prefix"
    for name in ("critic", "critic_target"):
        for (key, a), (_, b) in zip(getattr(model, name).state_dict().items(), getattr(loaded, name).state_dict().items()):
            assert th.equal(a, b), (name, key)
    assert not all(th.equal(a, b) for a, b in zip(model.critic.parameters(), model.critic_target.parameters()))
    saved_state = model.critic_optimizer.state_dict()["state"]
    loaded_state = loaded.critic_optimizer.state_dict()["state"]
    assert saved_state.keys() == loaded_state.keys()
    for key in saved_state:
        assert th.equal(saved_state[key]["exp_avg"], loaded_state[key]["exp_avg"])
    loaded.learn(16, reset_num_timesteps=False)


def test_same_seed_same_critic():
    def run(seed):
        model = MA2DBT("MlpPolicy", "CoordinationGame-v0", baseline="optimal", policy_kwargs=SMALL, seed=seed, **FAST)
        model.learn(48)
        return [p.detach().clone() for p in (*model.policy.parameters(), *model.critic.parameters())]

    assert all(th.equal(a, b) for a, b in zip(run(5), run(5)))


def test_presets():
    ma2dt, ma2t, mat = MA2DT("CoordinationGame-v0"), MA2T("CoordinationGame-v0"), MAT("CoordinationGame-v0", n_steps=32)
    assert (ma2dt.policy.block, ma2dt.policy.split_actions, ma2dt.baseline) == ("delight", True, "gae")
    assert (ma2t.policy.block, ma2t.policy.split_actions, ma2t.baseline) == ("vanilla", True, "gae")
    assert (mat.policy.block, mat.policy.split_actions, mat.baseline, mat.n_epochs) == ("vanilla", False, "gae", 15)
    assert mat.batch_size == 32 and mat.critic is None  # one minibatch of the whole rollout
    assert MA2DBT("CoordinationGame-v0").baseline == "gae"  # the best measured so far (see MA2DBT's docstring)
    assert MA2T("CoordinationGame-v0", policy_kwargs={"d_model": 32}).policy.d_model == 32
    # MAT's own blocks: post-LN, and the encoder row as query/residual of the decoder's second attention
    cfg = mat.policy.transformer_config
    assert (cfg.norm, cfg.cross_attention) == ("post", "mat")
    assert (ma2t.policy.transformer_config.norm, ma2t.policy.transformer_config.cross_attention) == ("pre", "standard")
    # the user's transformer_kwargs merge key by key with the preset's
    merged = MAT("CoordinationGame-v0", policy_kwargs={"transformer_kwargs": {"norm": "pre"}}).policy.transformer_config
    assert (merged.norm, merged.cross_attention) == ("pre", "mat")


def test_unknown_baseline():
    with pytest.raises(ValueError, match="baseline"):
        MA2DBT("CoordinationGame-v0", baseline="coma")


def test_the_baseline_registry_names_every_form_and_refuses_unknown_ones():
    from sb3_ma2dbt.ma2dbt.baselines import BASELINE_REGISTRY, CriticOutputs, get_baseline

    assert list(BASELINE_REGISTRY) == ["gae", "q_minus_v", "counterfactual", "counterfactual_prefix", "optimal"]
    assert not get_baseline("gae").needs_critic and get_baseline("gae").advantage is None
    assert get_baseline("counterfactual_prefix").context == "prefix" and get_baseline("counterfactual").context == "all"
    # One team-step, one agent, one token over two options: Q = (1, 3), π = (0.25, 0.75), option 1 taken, V = 2.
    q = th.tensor([[[1.0, 3.0]]])
    out = CriticOutputs(
        q=q, q_joint=th.tensor([3.0]), probs=th.tensor([[[0.25, 0.75]]]), tokens=th.tensor([[1]]),
        values=th.tensor([[2.0]]), token_agent=th.tensor([0]),
    )  # fmt: skip
    assert get_baseline("q_minus_v").advantage(out).item() == pytest.approx(3.0 - 2.0)
    assert get_baseline("counterfactual").advantage(out).item() == pytest.approx(3.0 - (0.25 * 1 + 0.75 * 3))
    # eq. 21's weights w = π (1 + ‖π‖² − 2π): ‖π‖² = 0.625 → w = (0.25 · 1.125, 0.75 · 0.125)
    w0, w1 = 0.25 * 1.125, 0.75 * 0.125
    assert get_baseline("optimal").advantage(out).item() == pytest.approx(3.0 - (w0 * 1 + w1 * 3) / (w0 + w1))
    with pytest.raises(ValueError, match=r"Unknown baseline 'coma'; choose one of \('gae'"):
        get_baseline("coma")
