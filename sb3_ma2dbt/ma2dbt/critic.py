"""MA2DBT's Q critic (paper section III.C, Fig. 3): Q for every option of every token, in one pass.

COMA-style (Foerster et al., AAAI 2018): for token t (its agent and sub-action type), given the state and
the other tokens' actions, the critic outputs Q_t(s, a_context, a′) for every option a′ of token t. The
context is a linear map of the one-hot actions of the context tokens — written as a sum of learned
per-(position, option) embeddings, which is exactly a linear layer over their concatenated one-hots:

* ``context="all"``: every other token (a₋ₜ, the paper's form, eq. 19);
* ``context="prefix"``: the earlier tokens a₍<t₎ only (the unbiased form for an autoregressive policy).

Both are one batched pass over all L tokens: ``ctx = C @ E[a]`` with a fixed (L, L) context matrix C.

With ``obs_dim > 0`` each token also sees its own agent's observation (the agent's input to the critic in the
paper's Fig. 3), embedded by a network shared by the agents and added to the token's input.
"""

from __future__ import annotations

import numpy as np
import torch as th
from torch import nn

__all__ = ["CRITIC_CONTEXTS", "TokenQCritic"]

CRITIC_CONTEXTS = ("all", "prefix")


class TokenQCritic(nn.Module):
    """Q of every option of every decision token.

    :param state_dim: length of the state vector (the env's ``state()`` or the flat joint observation)
    :param tok_col_index: ``(L, m_max)`` head column of each option of each token (the actor's table)
    :param tok_col_valid: ``(L, m_max)`` which of those options exist (padding is False)
    :param n_options: number of head columns (Σ of the sub-action types' sizes)
    :param context: ``"all"`` (all other tokens) or ``"prefix"`` (earlier tokens only)
    :param d_model: hidden width
    :param n_layers: hidden layers after the input sum
    :param obs_dim: width of one agent's observation, given to the tokens of that agent (0: the state only)
    :param tok_agent: ``(L,)`` the agent of every token (needed with ``obs_dim > 0``)
    """

    def __init__(
        self,
        state_dim: int,
        tok_col_index: th.Tensor,
        tok_col_valid: th.Tensor,
        n_options: int,
        context: str = "all",
        d_model: int = 64,
        n_layers: int = 2,
        obs_dim: int = 0,
        tok_agent: th.Tensor | None = None,
    ) -> None:
        super().__init__()
        if context not in CRITIC_CONTEXTS:
            raise ValueError(f"Unknown critic context {context!r}; choose one of {CRITIC_CONTEXTS}.")
        if state_dim < 1:
            raise ValueError(f"The critic needs a state of length ≥ 1, got {state_dim}.")
        self.context = context
        n_tokens, m_max = tok_col_index.shape
        self.n_tokens, self.m_max = int(n_tokens), int(m_max)
        self.register_buffer("tok_col_index", tok_col_index.clone().long(), persistent=False)
        self.register_buffer("tok_col_valid", tok_col_valid.clone().bool(), persistent=False)
        ones = np.ones((n_tokens, n_tokens), dtype=np.float32)
        matrix = ones - np.eye(n_tokens, dtype=np.float32) if context == "all" else np.tril(ones, k=-1)
        self.register_buffer("context_matrix", th.as_tensor(matrix), persistent=False)  # (L, L): C[t, t'] = t' in ctx(t)
        self.state_net = nn.Sequential(nn.LayerNorm(state_dim), nn.Linear(state_dim, d_model), nn.GELU())
        self.obs_dim = int(obs_dim)
        self.obs_net: nn.Module | None = None
        if self.obs_dim > 0:
            if tok_agent is None or tuple(tok_agent.shape) != (n_tokens,):
                raise ValueError(f"obs_dim > 0 needs tok_agent, the agent of each of the {n_tokens} tokens")
            self.register_buffer("tok_agent", tok_agent.clone().long(), persistent=False)
            self.obs_net = nn.Sequential(nn.LayerNorm(self.obs_dim), nn.Linear(self.obs_dim, d_model), nn.GELU())
        self.token_embed = nn.Parameter(th.randn(n_tokens, d_model) * 0.02)  # the token's agent and sub-action type
        self.action_embed = nn.Parameter(th.randn(n_tokens, m_max, d_model) * 0.02)  # option a of context token t'
        layers: list[nn.Module] = []
        for _ in range(n_layers):
            layers += [nn.Linear(d_model, d_model), nn.GELU()]
        self.mlp = nn.Sequential(*layers)
        self.head = nn.Linear(d_model, n_options)

    def forward(self, state: th.Tensor, tokens: th.Tensor, obs: th.Tensor | None = None) -> th.Tensor:
        """Q of every option of every token.

        :param state: ``(B, state_dim)``
        :param tokens: ``(B, L)`` the taken options (decision order)
        :param obs: ``(B, n, obs_dim)`` the agents' observations (needed, and only read, with ``obs_dim > 0``)
        :return: ``(B, L, m_max)`` (padded options hold 0)
        """
        batch = state.shape[0]
        positions = th.arange(self.n_tokens, device=tokens.device)
        chosen = self.action_embed[positions, tokens.long()]  # (B, L, d): embedding of each token's taken option
        ctx = th.einsum("ts,bsd->btd", self.context_matrix, chosen)  # (B, L, d): sum over each token's context
        h = self.state_net(state.float()).unsqueeze(1) + self.token_embed + ctx  # (B, L, d)
        if self.obs_net is not None:
            if obs is None:
                raise ValueError("this critic sees the agents' observations (obs_dim > 0): pass obs")
            h = h + self.obs_net(obs.float())[:, self.tok_agent]  # (B, n, d) → each token its agent's
        q = self.head(self.mlp(h))  # (B, L, n_options)
        q = th.gather(q, 2, self.tok_col_index.unsqueeze(0).expand(batch, -1, -1))  # (B, L, m_max)
        return q.masked_fill(~self.tok_col_valid, 0.0)

    def taken(self, state: th.Tensor, tokens: th.Tensor, obs: th.Tensor | None = None) -> th.Tensor:
        """Q of the taken option of every token ``(B, L)`` (each an estimate of the joint action's Q)."""
        return th.gather(self(state, tokens, obs), 2, tokens.long().unsqueeze(-1)).squeeze(-1)

    def joint_q(self, state: th.Tensor, tokens: th.Tensor, obs: th.Tensor | None = None) -> th.Tensor:
        """Q(s, a) of the taken joint action ``(B,)``.

        ``"all"``: the mean of the tokens' Q_t(s, a₋ₜ, a_t) (each conditions on the whole joint action);
        ``"prefix"``: the last token's Q, the only one that sees the whole joint action.
        """
        taken = self.taken(state, tokens, obs)
        return taken.mean(-1) if self.context == "all" else taken[:, -1]
