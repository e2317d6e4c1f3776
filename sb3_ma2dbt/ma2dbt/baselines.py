"""Per-token advantages X̂ of MA2DBT's baselines (paper section III.C, eqs. 15–21) and the critic's TD(λ) targets.

Every function here is plain tensor arithmetic on given Q values and policy probabilities, so the tests can
check them against hand computations. Shapes: B team-steps, L tokens, m options (padded to the largest
sub-action; padded and masked options have probability 0 and never contribute).

============================  =========================================================================
baseline                      X̂ for token t
============================  =========================================================================
``gae``                       GAE(γ, λ) from the actor's per-agent V (computed by the rollout buffer)
``q_minus_v``                 eq. 18: Q(s, a) − V(s), the same for every token of an agent
``counterfactual``            eq. 19 (COMA): Q_t(s, a₋ₜ, a_t) − Σ_a′ π_t(a′) Q_t(s, a₋ₜ, a′), a₋ₜ = all other tokens
``counterfactual_prefix``     eq. 19 with Q_t conditioned on the earlier tokens a₍<t₎ only
``optimal``                   eq. 21: Q_t(s, a₋ₜ, a_t) − Σ w Q_t / Σ w, w = π (1 + ‖π‖² − 2π)
============================  =========================================================================

Why the prefix form: in an autoregressive policy the later tokens depend on a_t, so a baseline that
conditions on a₍>t₎ (the paper's "all other actions") is not independent of a_t and biases the policy
gradient (eq. 15 needs b independent of a_t). Conditioned on a₍<t₎ only, the baseline is a function of
what token t's distribution already sees, and the per-token advantages telescope:
Σ_t [Q_t(s, a₍≤t₎) − E_{π_t} Q_t(s, a₍<t₎, ·)] = Q(s, a) − V(s) when Q_t(s, a₍≤t₎) = E_π[Q(s, a) | a₍≤t₎]
(the multi-agent multi-action advantage decomposition, eq. 13).

The optimal weights: for a softmax policy with logits z, ∇_z log π(a) = e_a − π, so
‖∇_z log π(a)‖² = 1 − 2π_a + ‖π‖², and eq. 21's ratio of expectations over a ~ π has weights
w_a = π_a (1 + ‖π‖² − 2π_a).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch as th

__all__ = [
    "BASELINES",
    "BASELINE_REGISTRY",
    "CRITIC_BASELINES",
    "AdvantageBaseline",
    "CriticOutputs",
    "counterfactual_advantage",
    "expected_bootstrap",
    "expected_q",
    "get_baseline",
    "optimal_advantage",
    "optimal_weights",
    "q_minus_v_advantage",
    "td_lambda_targets",
]


def _taken(q: th.Tensor, tokens: th.Tensor) -> th.Tensor:
    """Q of the taken option of every token: ``(B, L, m)``, ``(B, L)`` → ``(B, L)``."""
    return th.gather(q, 2, tokens.long().unsqueeze(-1)).squeeze(-1)


def expected_q(q: th.Tensor, probs: th.Tensor) -> th.Tensor:
    """Σ_a′ π_t(a′) Q_t(a′) per token (the counterfactual baseline of eq. 19).

    :param q: ``(B, L, m)`` Q of every option of every token
    :param probs: ``(B, L, m)`` the (masked) policy's probabilities
    :return: ``(B, L)``
    """
    return (probs * q).sum(-1)


def counterfactual_advantage(q: th.Tensor, probs: th.Tensor, tokens: th.Tensor) -> th.Tensor:
    """Eq. 19: X̂_t = Q_t(a_t) − Σ_a′ π_t(a′) Q_t(a′).

    With Q conditioned on all other tokens this is the paper's (COMA's) form; with Q conditioned on the
    earlier tokens only it is the unbiased ``counterfactual_prefix`` form.

    :param q: ``(B, L, m)``
    :param probs: ``(B, L, m)``
    :param tokens: ``(B, L)`` the taken options
    :return: ``(B, L)``
    """
    return _taken(q, tokens) - expected_q(q, probs)


def optimal_weights(probs: th.Tensor) -> th.Tensor:
    """Eq. 21's weights for a softmax policy: w = π (1 + ‖π‖² − 2π) = π ‖e_a − π‖².

    :param probs: ``(B, L, m)``
    :return: ``(B, L, m)`` (0 wherever π is 0)
    """
    norm2 = (probs * probs).sum(-1, keepdim=True)
    return probs * (1.0 + norm2 - 2.0 * probs)


def optimal_advantage(q: th.Tensor, probs: th.Tensor, tokens: th.Tensor) -> th.Tensor:
    """Eq. 21: X̂_t = Q_t(a_t) − Σ_a w_a Q_t(a) / Σ_a w_a.

    A deterministic token (π one-hot) has all weights 0: its gradient is 0 whatever the baseline, and its
    baseline falls back to the counterfactual one.

    :param q: ``(B, L, m)``
    :param probs: ``(B, L, m)``
    :param tokens: ``(B, L)``
    :return: ``(B, L)``
    """
    w = optimal_weights(probs)
    total = w.sum(-1)
    baseline = th.where(total > 1e-12, (w * q).sum(-1) / total.clamp_min(1e-12), expected_q(q, probs))
    return _taken(q, tokens) - baseline


def q_minus_v_advantage(q_joint: th.Tensor, values: th.Tensor, token_agent: th.Tensor) -> th.Tensor:
    """Eq. 18: X̂ = Q(s, a) − V(s), V from the token's agent.

    :param q_joint: ``(B,)`` Q of the taken joint action
    :param values: ``(B, n)`` per-agent values
    :param token_agent: ``(L,)`` agent of every token
    :return: ``(B, L)``
    """
    return q_joint.unsqueeze(-1) - values[:, token_agent]


def expected_bootstrap(q: th.Tensor, probs: th.Tensor, context: str) -> th.Tensor:
    """Eq. 22's expected bootstrap Σ_i ω_i Q̂_i with ω = π, one value per team-step.

    Per token t, ``Σ_i π_t(i) Q̂_t(s, a₋ₜ, i)`` (:func:`expected_q`). With the ``"all"`` context every token's
    expectation estimates the same E over π of Q(s, ·) with the other tokens as taken, so their mean is used; with
    ``"prefix"`` the first token's Q conditions on nothing but the state, so its expectation is V̂(s) itself.

    :param q: ``(B, L, m)`` the target critic's Q of every option of every token
    :param probs: ``(B, L, m)`` the masked policy's probabilities (0 on masked options)
    :param context: the critic's context, ``"all"`` or ``"prefix"``
    :return: ``(B,)``
    """
    per_token = expected_q(q, probs)
    return per_token.mean(-1) if context == "all" else per_token[:, 0]


def td_lambda_targets(rewards: th.Tensor, next_q: th.Tensor, dones: th.Tensor, gamma: float, gae_lambda: float) -> th.Tensor:
    """TD(λ) returns of the taken joint actions (COMA's critic targets), backwards over time.

    G_t = r_t + γ (1 − done_t) [(1 − λ) Q̂(s_{t+1}, a_{t+1}) + λ G_{t+1}], with G_T replaced by Q̂ at the
    last step (so the last step's target is the one-step TD target).

    :param rewards: ``(T, E)`` team rewards (time-limit ends already bootstrapped into them)
    :param next_q: ``(T, E)`` target-network Q̂ of the next step's state and taken joint action
    :param dones: ``(T, E)`` 1 where step t ended an episode (no bootstrap across it)
    :param gamma: discount
    :param gae_lambda: λ
    :return: ``(T, E)`` targets
    """
    targets = th.zeros_like(rewards)
    following = next_q[-1]
    for t in reversed(range(rewards.shape[0])):
        not_done = 1.0 - dones[t]
        if t == rewards.shape[0] - 1:
            bootstrap = next_q[t]
        else:
            bootstrap = (1.0 - gae_lambda) * next_q[t] + gae_lambda * following
        targets[t] = rewards[t] + gamma * not_done * bootstrap
        following = targets[t]
    return targets


# ---------------------------------------------------------------------------------------------- the registry
@dataclass(frozen=True)
class CriticOutputs:
    """What a critic baseline's advantage reads, for B team-steps of L tokens over m options.

    :param q: ``(B, L, m)`` the critic's Q of every option of every token, in the baseline's context
    :param q_joint: ``(B,)`` the critic's Q of the taken joint action
    :param probs: ``(B, L, m)`` the masked policy's probabilities
    :param tokens: ``(B, L)`` the taken options
    :param values: ``(B, n)`` the actor's per-agent values
    :param token_agent: ``(L,)`` the agent of every token
    """

    q: th.Tensor
    q_joint: th.Tensor
    probs: th.Tensor
    tokens: th.Tensor
    values: th.Tensor
    token_agent: th.Tensor


@dataclass(frozen=True)
class AdvantageBaseline:
    """One per-token advantage form (the table in this module's docstring).

    :param name: the ``baseline=`` value
    :param context: what the Q critic conditions on besides the state: ``"all"`` (every other token),
        ``"prefix"`` (the earlier tokens), or None (no critic: GAE from the actor's V, in the rollout buffer)
    :param advantage: ``(CriticOutputs) -> (B, L)`` advantages (None without a critic)
    """

    name: str
    context: str | None
    advantage: Callable[[CriticOutputs], th.Tensor] | None

    @property
    def needs_critic(self) -> bool:
        """Whether the baseline needs the Q critic (and so the env's state or the joint observation)."""
        return self.context is not None


#: ``baseline=`` value -> its form; an algorithm looks its baseline up here, so an unknown name cannot fall through.
BASELINE_REGISTRY: dict[str, AdvantageBaseline] = {
    b.name: b
    for b in (
        AdvantageBaseline("gae", None, None),
        AdvantageBaseline("q_minus_v", "all", lambda o: q_minus_v_advantage(o.q_joint, o.values, o.token_agent)),
        AdvantageBaseline("counterfactual", "all", lambda o: counterfactual_advantage(o.q, o.probs, o.tokens)),
        AdvantageBaseline("counterfactual_prefix", "prefix", lambda o: counterfactual_advantage(o.q, o.probs, o.tokens)),
        AdvantageBaseline("optimal", "all", lambda o: optimal_advantage(o.q, o.probs, o.tokens)),
    )
}
BASELINES = tuple(BASELINE_REGISTRY)
#: Baselines that need the Q critic (and so the env's state or the joint observation).
CRITIC_BASELINES = tuple(name for name, b in BASELINE_REGISTRY.items() if b.needs_critic)


def get_baseline(name: str) -> AdvantageBaseline:
    """The registered baseline called ``name``.

    :param name: a ``baseline=`` value
    :return: its form
    :raises ValueError: naming the registered baselines, for an unknown name
    """
    if name not in BASELINE_REGISTRY:
        raise ValueError(f"Unknown baseline {name!r}; choose one of {BASELINES}.")
    return BASELINE_REGISTRY[name]
