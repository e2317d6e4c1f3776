"""The MA2DBT actor-critic: an encoder over agents and an autoregressive decoder over sub-action tokens.

Paper: Gao et al., "A Sequential Decision Algorithm of Reinforcement Learning for Composite Action
Space" (IEEE Access), section III, Fig. 2. One joint decision of n agents with d sub-actions each is a
sequence of L = n·d single categorical choices (*tokens*), decided one after another (section III.A):

* **order** — ``decision_order="agent"``: agent 0's d sub-actions, then agent 1's, ... (the paper's
  better order); ``"action"``: sub-action 0 of every agent, then sub-action 1, ... (paper Fig. 6);
* **encoder** — each agent's observation → Linear + GELU + agent embedding → bidirectional blocks over
  the agents → representations (B, n, d_model) and a value V(oⁱ) per agent;
* **decoder** — token t's input is the embedding of token t−1's chosen option (a start token at
  t = 0), plus a learned embedding of token t's position (its agent and sub-action type), plus a
  projection of its own agent's representation; causal self-attention over earlier tokens and
  attention to every agent's representation; one output head per sub-action type;
* ``split_actions=False`` gives MAT's view instead: one token per agent over the product of its
  sub-actions (first sub-action most significant);
* ``autoregressive=False`` (an ablation beyond the paper) feeds every token the start embedding instead of
  the previous choice, so that no token sees an earlier token's choice: the joint policy factorises,
  π(a | o) = Π_t π_t(a_t | o), over the same network (MAPPO's independent heads, with MA2DBT's encoder and
  decoder).
* ``team_attention=False`` (an ablation beyond the paper) keeps every agent's tokens to that agent: its encoder row
  attends to itself only, its tokens attend to its own earlier tokens and to its own encoder row only, and its
  first token starts from the start token, so that π(a | o) = Πᵢ πⁱ(aⁱ | oⁱ): a decentralised actor, as MAPPO's,
  autoregressive over each agent's own sub-actions (with ``autoregressive=False`` also factorised within them).

At rollout the decoder runs incrementally with a key/value cache (one token per step); in training one
teacher-forced pass scores the stored sequence. Invalid options (the env's action masks) are masked
in both paths alike.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th
import torch.nn.functional as F
from gymnasium import spaces
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from torch import nn

from sb3_ma2dbt.common.fast_decode import FastDecision
from sb3_ma2dbt.common.masked_softmax import masked_log_softmax
from sb3_ma2dbt.common.team_policies import TeamPredict, team_spaces
from sb3_ma2dbt.common.transformer import Decoder, Encoder, TransformerConfig
from sb3_ma2dbt.common.value_norm import ValueNorm
from sb3_ma2dbt.common.optim import make_optimizer

__all__ = ["DECISION_ORDERS", "MlpPolicy", "TeamTransformerPolicy"]

DECISION_ORDERS = ("agent", "action")


class TeamTransformerPolicy(TeamPredict, ActorCriticPolicy):
    """Encoder–decoder transformer actor with per-agent values (the MA2DBT / MAT actor).

    :param observation_space: the team observation space ``Box(n_agents, obs_dim)``
    :param action_space: the flat joint ``MultiDiscrete`` action space (agent-major)
    :param lr_schedule: learning-rate schedule of the actor optimizer
    :param d_model: transformer width
    :param n_blocks: blocks in the encoder and in the decoder each
    :param n_head: attention heads of a ``vanilla`` block
    :param block: ``"delight"`` (DeLighT blocks, the default) or ``"vanilla"``
    :param decision_order: ``"agent"`` (agent priority, the default) or ``"action"`` (action priority)
    :param split_actions: one token per sub-action (True, MA2DBT) or one token per agent over the product
        of its sub-actions (False, MAT's view)
    :param dropout: dropout inside the blocks
    :param transformer_kwargs: further fields of :class:`~sb3_ma2dbt.common.transformer.TransformerConfig`
        (DeLighT depths and width multiplier; ``norm="post"`` and ``cross_attention="mat"``: MAT's vanilla blocks, ...)
    :param ortho_init: orthogonal initialisation of the linear layers outside the blocks
    :param optimizer_class: the optimizer
    :param optimizer_kwargs: its keyword arguments
    :param use_sde: must be False (SB3 passes it)
    :param value_norm: the value head predicts standardised values, mapped to return units by running statistics
        of the value targets (MAPPO's value normalisation, :class:`~sb3_ma2dbt.common.value_norm.ValueNorm`): every
        value this policy returns is in return units except those of :meth:`evaluate_actions`, which the loss
        compares with standardised targets
    :param fast_decode: decide with the compiled inference path of :mod:`sb3_ma2dbt.common.fast_decode` where it
        can run (CPU, no active dropout, a C compiler available); same distribution as the torch path, an order of
        magnitude faster (the times: ``docs/results/decision_time.md``)
    :param separate_value_encoder: the values come from an encoder of their own (its own observation embedding,
        agent embeddings and blocks, same configuration) instead of the actor's encoder (False, the paper's
        Sec. III.C: "the encoder in the transformer was used to calculate the state value"). Beyond the paper,
        as MAPPO's separate critic: the value loss then no longer moves the actor's representations. Costs one
        more encoder pass per forward (the agents, not the tokens)
    :param autoregressive: token t's decoder input is the embedding of token t−1's choice (True, the paper's
        Sec. III.A); False gives every token the start embedding instead, so that the tokens are independent
        given the observations (a factorised policy on the same network: the ablation of the decoder's
        conditioning on earlier choices, beyond the paper)
    :param state_value: the values come from a network of their own on the agent-specific global state
        ``[s, oⁱ, onehot(i)]`` (MAPPO's centralised critic input; ``s`` is the env's ``state()``, or the flat joint
        observation where the env has none) instead of the encoder (False, the paper's). Beyond the paper; the
        algorithm sets ``state_dim`` and feeds the states (:meth:`state_values`); for ``baseline="gae"``
    :param state_dim: width of ``s`` for ``state_value`` (set by :class:`~sb3_ma2dbt.ma2dbt.ma2dbt.MA2DBT`)
    :param team_attention: the attention layers see the whole team (True, the paper's). False keeps each agent's
        tokens to that agent (encoder: each agent attends to itself; decoder: to its own earlier tokens and its own
        encoder row; its first token's input is the start token), so that each agent's composite action depends on
        its own observation only: the ablation of the attention across agents, beyond the paper. The values then
        come from each agent's own representation too, unless ``state_value`` or ``separate_value_encoder`` (whose
        encoder keeps attending to the team) gives them. Needs each agent's tokens in a row (``decision_order=
        "agent"``, or one token per agent) and the standard cross-attention
    """

    def __init__(
        self,
        observation_space: spaces.Box,
        action_space: spaces.MultiDiscrete,
        lr_schedule: Schedule,
        d_model: int = 64,
        n_blocks: int = 1,
        n_head: int = 1,
        block: str = "delight",
        decision_order: str = "agent",
        split_actions: bool = True,
        dropout: float = 0.0,
        transformer_kwargs: dict[str, Any] | None = None,
        ortho_init: bool = True,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
        use_sde: bool = False,
        value_norm: bool = False,
        fast_decode: bool = True,
        separate_value_encoder: bool = False,
        autoregressive: bool = True,
        state_value: bool = False,
        state_dim: int = 0,
        team_attention: bool = True,
    ) -> None:
        if use_sde:
            raise ValueError("gSDE exploration is for continuous actions; MA2DBT's actions are discrete.")
        if decision_order not in DECISION_ORDERS:
            raise ValueError(f"Unknown decision_order {decision_order!r}; choose one of {DECISION_ORDERS}.")
        if block not in ("delight", "vanilla"):
            raise ValueError(f"Unknown block {block!r}; choose 'delight' or 'vanilla'.")
        self.n_agents, self.obs_dim, self.nvec_agent = team_spaces(observation_space, action_space)
        self.d_model, self.n_blocks, self.n_head, self.block = d_model, n_blocks, n_head, block
        self.decision_order, self.split_actions, self.dropout = decision_order, bool(split_actions), dropout
        self.transformer_kwargs = dict(transformer_kwargs or {})
        self.fast_decode = bool(fast_decode)
        self.use_value_norm = bool(value_norm)
        self.separate_value_encoder = bool(separate_value_encoder)
        self.autoregressive = bool(autoregressive)
        self.state_value, self.state_dim = bool(state_value), int(state_dim)
        self.team_attention = bool(team_attention)
        if self.state_value and self.state_dim < 1:
            raise ValueError(f"state_value=True needs the width of the state, state_dim >= 1 (got {state_dim}).")
        if self.state_value and separate_value_encoder:
            raise ValueError("state_value and separate_value_encoder are two sources of the values; choose one.")
        self._fast_decision = FastDecision()
        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            net_arch=[],
            ortho_init=ortho_init,
            optimizer_class=optimizer_class,
            optimizer_kwargs=optimizer_kwargs,
        )

    # ------------------------------------------------------------------ construction
    def _token_tables(self) -> None:
        """Index tables of the token sequence (decision order), the option embeddings and the masks."""
        n, d = self.n_agents, len(self.nvec_agent)
        sub_size = int(self.nvec_agent.sum())
        sub_offset = np.concatenate([[0], np.cumsum(self.nvec_agent)[:-1]])
        if self.split_actions:
            if self.decision_order == "agent":
                tok_agent, tok_type = np.repeat(np.arange(n), d), np.tile(np.arange(d), n)
            else:
                tok_agent, tok_type = np.tile(np.arange(n), d), np.repeat(np.arange(d), n)
            type_sizes = self.nvec_agent.copy()
            tok_env_index = tok_agent * d + tok_type
            m_max = int(type_sizes.max())
            # mask_index[t, k]: position in the flat env mask of option k of token t; padding -> the extra False slot
            mask_index = np.full((len(tok_agent), m_max), n * sub_size, dtype=np.int64)
            for t, (i, j) in enumerate(zip(tok_agent, tok_type)):
                mask_index[t, : type_sizes[j]] = i * sub_size + sub_offset[j] + np.arange(type_sizes[j])
            digits = np.zeros((1, d), dtype=np.int64)
        else:
            tok_agent, tok_type = np.arange(n), np.zeros(n, dtype=np.int64)
            product = int(np.prod(self.nvec_agent))
            type_sizes = np.array([product])
            tok_env_index = np.arange(n)  # unused in the product view
            m_max = product
            mask_index = np.zeros((n, 1), dtype=np.int64)
            # digits[k, j]: sub-action j of product option k, the first sub-action most significant
            digits = np.stack(np.unravel_index(np.arange(product), tuple(self.nvec_agent)), axis=1).astype(np.int64)
        self.n_tokens = len(tok_agent)
        self.type_sizes = type_sizes
        self.m_max = m_max
        type_offset = np.concatenate([[0], np.cumsum(type_sizes)[:-1]])
        self.n_options = int(type_sizes.sum())
        self.start_index = self.n_options
        col_index = np.zeros((len(type_sizes), m_max), dtype=np.int64)
        col_valid = np.zeros((len(type_sizes), m_max), dtype=bool)
        for j, m in enumerate(type_sizes):
            col_index[j, :m] = type_offset[j] + np.arange(m)
            col_valid[j, :m] = True
        buffers = {
            "tok_agent": tok_agent,
            "tok_type": tok_type,
            "tok_env_index": tok_env_index,
            "tok_col_index": col_index[tok_type],  # (L, m_max) head column of each option of each token
            "tok_col_valid": col_valid[tok_type],  # (L, m_max)
            "tok_type_offset": type_offset[tok_type],  # (L,)
            "mask_index": mask_index,
            "digits": digits,
            "sub_offset": sub_offset,
            "product_weights": np.array([int(np.prod(self.nvec_agent[j + 1 :])) for j in range(d)], dtype=np.int64),
        }
        for name, value in buffers.items():
            self.register_buffer(name, th.as_tensor(np.asarray(value)), persistent=False)
        self._agent_masks(tok_agent)
        # (first, last + 1) head rows of each token's sub-action type
        self._tok_slices = [(int(type_offset[j]), int(type_offset[j] + type_sizes[j])) for j in tok_type]
        # one token type filling the head (the product view, or a single sub-action): no gather of head columns
        self._head_is_token_layout = len(type_sizes) == 1

    def _agent_masks(self, tok_agent: np.ndarray) -> None:
        """The additive attention masks of ``team_attention=False`` (buffers None otherwise).

        ``enc_mask`` (n, n): agent i attends to itself; ``dec_mask`` (L, L): token t to its agent's tokens <= t;
        ``cross_mask`` (L, n): token t to its agent's encoder row; ``first_of_agent`` (L,): the tokens whose input is
        the start token.

        :param tok_agent: (L,) the agent of every token, decision order
        """
        masks: dict[str, th.Tensor | None] = dict.fromkeys(("enc_mask", "dec_mask", "cross_mask", "first_of_agent"))
        if not self.team_attention:
            first = np.r_[True, tok_agent[1:] != tok_agent[:-1]]
            if first.sum() != self.n_agents:
                raise ValueError(
                    "team_attention=False needs each agent's tokens in a row: use decision_order='agent' (the "
                    f"tokens are now ordered by agent {tok_agent.tolist()})"
                )
            n_tokens = len(tok_agent)

            def additive(allowed: np.ndarray) -> th.Tensor:
                return th.where(th.as_tensor(allowed), 0.0, float("-inf")).float()

            same = tok_agent[:, None] == tok_agent[None, :]
            masks.update(
                enc_mask=additive(np.eye(self.n_agents, dtype=bool)),
                dec_mask=additive(same & np.tri(n_tokens, dtype=bool)),
                cross_mask=additive(tok_agent[:, None] == np.arange(self.n_agents)[None, :]),
                first_of_agent=th.as_tensor(first),
            )
        for name, value in masks.items():
            self.register_buffer(name, value, persistent=False)

    def _build(self, lr_schedule: Schedule) -> None:
        self._token_tables()
        cfg = TransformerConfig(
            d_model=self.d_model,
            n_head=self.n_head,
            n_blocks=self.n_blocks,
            block=self.block,
            dropout=self.dropout,
            max_len=self.n_tokens,
            **self.transformer_kwargs,
        )
        self.transformer_config = cfg
        if not self.team_attention and cfg.cross_attention != "standard":
            raise ValueError(
                f"team_attention=False needs the standard cross-attention, not cross_attention={cfg.cross_attention!r}"
            )
        d_model = self.d_model
        self.obs_embed = nn.Sequential(nn.LayerNorm(self.obs_dim), nn.Linear(self.obs_dim, d_model), nn.GELU())
        self.agent_embed = nn.Parameter(th.zeros(self.n_agents, d_model))
        self.encoder = Encoder(cfg)
        self.value_head = nn.Sequential(nn.Linear(d_model, d_model), nn.GELU(), nn.Linear(d_model, 1))
        if self.separate_value_encoder:  # only then: zips saved without it keep loading
            self.value_obs_embed = nn.Sequential(nn.LayerNorm(self.obs_dim), nn.Linear(self.obs_dim, d_model), nn.GELU())
            self.value_agent_embed = nn.Parameter(th.zeros(self.n_agents, d_model))
            self.value_encoder = Encoder(cfg)
        if self.state_value:  # only then: zips saved without it keep loading
            width = self.state_dim + self.obs_dim + self.n_agents
            self.state_value_net = nn.Sequential(
                nn.LayerNorm(width), nn.Linear(width, d_model), nn.ReLU(), nn.Linear(d_model, d_model), nn.ReLU(),
                nn.Linear(d_model, 1),
            )  # fmt: skip
        self.option_embed = nn.Embedding(self.n_options + 1, d_model)  # every option of every type, then the start token
        self.token_pos_embed = nn.Parameter(th.zeros(self.n_tokens, d_model))
        self.rep_proj = nn.Linear(d_model, d_model)
        self.decoder = Decoder(cfg)
        self.action_head = nn.Linear(d_model, self.n_options)  # rows of type j: one head per sub-action type
        if self.use_value_norm:  # only then: zips saved without it keep loading
            self.value_norm = ValueNorm()
        nn.init.normal_(self.agent_embed, std=0.02)
        nn.init.normal_(self.token_pos_embed, std=0.02)
        if self.separate_value_encoder:
            nn.init.normal_(self.value_agent_embed, std=0.02)
        if self.ortho_init:
            gains = [(self.obs_embed[1], np.sqrt(2)), (self.value_head[0], np.sqrt(2)), (self.rep_proj, 1.0)]
            if self.separate_value_encoder:
                gains.insert(1, (self.value_obs_embed[1], np.sqrt(2)))  # this order: the RNG draws of the measured runs
            if self.state_value:
                net = self.state_value_net
                gains += [(net[1], np.sqrt(2)), (net[3], np.sqrt(2)), (net[5], 1.0)]
            for module, gain in gains:
                nn.init.orthogonal_(module.weight, gain=gain)
                nn.init.zeros_(module.bias)
            nn.init.orthogonal_(self.value_head[2].weight, gain=1.0)
            nn.init.orthogonal_(self.action_head.weight, gain=0.01)
            nn.init.zeros_(self.action_head.bias)
        self.optimizer = make_optimizer(self.optimizer_class, self.parameters(), lr_schedule(1), self.optimizer_kwargs)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        for key in ("net_arch", "activation_fn", "log_std_init", "squash_output", "full_std", "use_expln", "use_sde"):
            data.pop(key, None)
        for key in ("features_extractor_class", "features_extractor_kwargs", "share_features_extractor", "normalize_images"):
            data.pop(key, None)
        data.update(
            d_model=self.d_model,
            n_blocks=self.n_blocks,
            n_head=self.n_head,
            block=self.block,
            decision_order=self.decision_order,
            split_actions=self.split_actions,
            dropout=self.dropout,
            transformer_kwargs=self.transformer_kwargs,
            value_norm=self.use_value_norm,
            fast_decode=self.fast_decode,
            separate_value_encoder=self.separate_value_encoder,
            autoregressive=self.autoregressive,
            state_value=self.state_value,
            state_dim=self.state_dim,
            team_attention=self.team_attention,
        )
        return data

    # ------------------------------------------------------------------ pieces
    def encode(self, obs: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """Encode the agents' observations.

        :param obs: ``(B, n, obs_dim)``
        :return: representations ``(B, n, d_model)`` and values ``(B, n)``
        """
        x = self.obs_embed(obs.float()) + self.agent_embed  # (B, n, d_model)
        rep = self.encoder(x, self.enc_mask)  # (B, n, d_model)
        if self.separate_value_encoder:
            return rep, self.separate_values(obs)
        return rep, self.value_head(rep).squeeze(-1)

    def separate_values(self, obs: th.Tensor) -> th.Tensor:
        """Values ``(B, n)`` from the value encoder of ``separate_value_encoder`` (standardised with ``value_norm``).

        :param obs: ``(B, n, obs_dim)``
        :return: the value head's output on the value encoder's representations
        """
        x = self.value_obs_embed(obs.float()) + self.value_agent_embed  # (B, n, d_model)
        return self.value_head(self.value_encoder(x)).squeeze(-1)

    def state_values(self, states: th.Tensor, obs: th.Tensor) -> th.Tensor:
        """Values ``(B, n)`` of ``state_value`` from the agent-specific global states (standardised with
        ``value_norm``, as the value head's).

        :param states: ``(B, state_dim)`` the env's states (or flat joint observations)
        :param obs: ``(B, n, obs_dim)``
        :return: the state-value network's output for every agent
        """
        if not self.state_value:
            raise RuntimeError("This policy's values come from its encoder (state_value=False); use predict_values(obs).")
        batch = obs.shape[0]
        states = states.float().reshape(batch, 1, self.state_dim).expand(-1, self.n_agents, -1)
        ids = th.eye(self.n_agents, device=obs.device).expand(batch, -1, -1)
        return self.state_value_net(th.cat([states, obs.float(), ids], dim=-1)).squeeze(-1)

    def denormalize_values(self, values: th.Tensor) -> th.Tensor:
        """The value head's output in return units (the identity without value normalisation).

        :param values: the value head's output
        :return: values in return units
        """
        return self.value_norm.denormalize(values) if self.use_value_norm else values

    def _token_memory(self, rep: th.Tensor) -> th.Tensor | None:
        """The encoder row of each token's agent ``(B, L, d_model)`` where the decoder needs it (MAT cross-attention)."""
        return rep[:, self.tok_agent] if self.decoder.needs_token_memory else None

    def token_masks(self, action_masks: th.Tensor | None, batch: int) -> th.Tensor:
        """Valid options per token, decision order.

        :param action_masks: ``(B, n * sum(nvec_agent))`` flat env masks, or None (all valid)
        :param batch: B
        :return: ``(B, L, m_max)`` bool
        """
        valid = self.tok_col_valid.unsqueeze(0).expand(batch, -1, -1)
        if action_masks is None:
            return valid
        flat = action_masks.to(dtype=th.bool, device=valid.device).reshape(batch, -1)
        if self.split_actions:
            padded = th.cat([flat, th.zeros(batch, 1, dtype=th.bool, device=flat.device)], dim=1)
            return padded[:, self.mask_index] & valid  # (B, L, m_max)
        # A product option is allowed when each of its sub-actions is: the outer product of the sub-action masks,
        # the first sub-action most significant (as ``digits``), built one factor at a time.
        sub = flat.reshape(batch, self.n_agents, -1)  # (B, n, sum m)
        valid = sub[:, :, : self.nvec_agent[0]]
        for lo, m in zip(self.sub_offset[1:].tolist(), self.nvec_agent[1:]):
            valid = (valid.unsqueeze(-1) & sub[:, :, None, lo : lo + m]).reshape(batch, self.n_agents, -1)
        return valid  # (B, n, K)

    def actions_to_tokens(self, actions: th.Tensor) -> th.Tensor:
        """Flat env actions ``(B, n * d)`` (agent-major) → token choices ``(B, L)`` in decision order."""
        actions = actions.long()
        if self.split_actions:
            return actions[:, self.tok_env_index]
        per_agent = actions.reshape(actions.shape[0], self.n_agents, -1)
        return (per_agent * self.product_weights).sum(-1)

    def tokens_to_actions(self, tokens: th.Tensor) -> th.Tensor:
        """Token choices ``(B, L)`` in decision order → flat env actions ``(B, n * d)`` (agent-major)."""
        if self.split_actions:
            actions = th.empty_like(tokens)
            actions[:, self.tok_env_index] = tokens
            return actions
        return self.digits[tokens].reshape(tokens.shape[0], -1)

    def _token_logits(self, h: th.Tensor) -> th.Tensor:
        """Logits ``(B, L, m_max)`` of every token from decoder outputs ``(B, L, d_model)`` (padding: any value)."""
        logits = self.action_head(h)  # (B, L, n_options)
        if self._head_is_token_layout:  # the product view: the head's columns are already every token's options
            return logits
        return th.gather(logits, 2, self.tok_col_index.unsqueeze(0).expand(h.shape[0], -1, -1))  # (B, L, m_max)

    # ------------------------------------------------------------------ the two paths
    def _teacher_forced(
        self, obs: th.Tensor, actions: th.Tensor, action_masks: th.Tensor | None
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor, th.Tensor]:
        """One teacher-forced pass: values ``(B, n)``, tokens ``(B, L)``, and the masked log π and π of every option
        ``(B, L, m_max)`` (π exactly 0 on masked options and padding)."""
        batch = obs.shape[0]
        rep, values = self.encode(obs)
        tokens = self.actions_to_tokens(actions)  # (B, L)
        gid = tokens + self.tok_type_offset  # (B, L) option ids
        if self.autoregressive:
            start = th.full((batch, 1), self.start_index, dtype=th.long, device=gid.device)
            prev = th.cat([start, gid[:, :-1]], dim=1)  # shift right: token t sees the option chosen at t-1
            if self.first_of_agent is not None:  # team_attention=False: an agent's first token sees the start token
                prev = prev.masked_fill(self.first_of_agent, self.start_index)
        else:  # every token sees the start token: no token depends on an earlier choice
            prev = th.full_like(gid, self.start_index)
        x = self.option_embed(prev) + self.token_pos_embed + self.rep_proj(rep)[:, self.tok_agent]  # (B, L, d_model)
        h = self.decoder(x, rep, self._token_memory(rep), self.dec_mask, self.cross_mask)  # (B, L, d_model)
        log_p, probs = masked_log_softmax(self._token_logits(h), self.token_masks(action_masks, batch))
        return values, tokens, log_p, probs  # (B, n), (B, L), (B, L, m_max), (B, L, m_max)

    def evaluate_actions(  # type: ignore[override]
        self, obs: th.Tensor, actions: th.Tensor, action_masks: th.Tensor | None = None
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        """Teacher-forced pass: values, per-token log-probabilities and entropies of stored actions.

        :param obs: ``(B, n, obs_dim)``
        :param actions: ``(B, n * d)`` flat env actions
        :param action_masks: ``(B, n * sum(nvec_agent))`` or None
        :return: values ``(B, n)`` (standardised with ``value_norm``), log_prob ``(B, L)``, entropy ``(B, L)``
            (decision order)
        """
        values, tokens, log_p, probs = self._teacher_forced(obs, actions, action_masks)
        log_prob = th.gather(log_p, 2, tokens.unsqueeze(-1)).squeeze(-1)
        entropy = -(probs * log_p).sum(-1)  # masked options: 0 · (−1e8) = 0
        return values, log_prob, entropy

    @th.no_grad()
    def token_probs(
        self, obs: th.Tensor, actions: th.Tensor, action_masks: th.Tensor | None = None
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        """The masked π of every token given the stored earlier tokens (what the baselines average over).

        :param obs: ``(B, n, obs_dim)``
        :param actions: ``(B, n * d)`` flat env actions
        :param action_masks: ``(B, n * sum(nvec_agent))`` or None
        :return: values ``(B, n)``, tokens ``(B, L)``, probabilities ``(B, L, m_max)`` (0 on masked options)
        """
        values, tokens, _, probs = self._teacher_forced(obs, actions, action_masks)
        return self.denormalize_values(values), tokens, probs

    @th.no_grad()
    def sample(
        self,
        obs: th.Tensor,
        deterministic: bool = False,
        action_masks: th.Tensor | None = None,
        use_cache: bool = True,
        fast: bool | None = None,
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        """Autoregressive decoding: with the key/value cache, one decoder step per token.

        :param obs: ``(B, n, obs_dim)``
        :param deterministic: take each token's most likely option instead of sampling
        :param action_masks: ``(B, n * sum(nvec_agent))`` or None
        :param use_cache: False re-runs the decoder over the whole prefix for every token (MAT's way;
            for benchmarks and tests)
        :param fast: use the compiled path (:mod:`~sb3_ma2dbt.common.fast_decode`: same distribution, sampled with
            one ``torch.rand`` draw per decision) where it can run; None: the policy's ``fast_decode``. Only with
            ``use_cache``; never while dropout is active
        :return: flat env actions ``(B, n * d)``, values ``(B, n)``, per-token log_prob ``(B, L)``
        """
        if use_cache and (self.fast_decode if fast is None else fast) and not (self.training and self.dropout > 0):
            out = self._fast_decision.decide(self, obs, deterministic, action_masks)
            if out is not None:
                values = self.separate_values(obs) if self.separate_value_encoder else out[1]  # compiled: shared
                return out[0], self.denormalize_values(values), out[2]
        batch = obs.shape[0]
        rep, values = self.encode(obs)
        pos = self.token_pos_embed + self.rep_proj(rep)[:, self.tok_agent]  # (B, L, d_model), fixed per decision
        token_memory = self._token_memory(rep)
        masks = {"mask": self.dec_mask, "cross_mask": self.cross_mask}
        cache = self.decoder.init_cache(rep, self.n_tokens, token_memory=token_memory, **masks) if use_cache else None
        inputs = th.empty(batch, self.n_tokens, self.d_model, device=obs.device)  # the prefix, when re-decoding
        # Everything that does not depend on the choices is prepared once per decision, so that one token
        # costs one decoder step and a handful of small ops (the rollout is the hot loop).
        pos_t = pos.unsqueeze(2).unbind(1)  # L views (B, 1, d_model)
        valid = self.token_masks(action_masks, batch)  # (B, L, m_max)
        valid_t = [v[:, : hi - lo] for v, (lo, hi) in zip(valid.unbind(1), self._tok_slices)]
        weight, bias = self.action_head.weight, self.action_head.bias
        heads = [(weight[lo:hi], bias[lo:hi], lo) for lo, hi in self._tok_slices]
        emb = self.option_embed.weight
        choices, log_probs = [], []
        start = emb[self.start_index].expand(batch, 1, -1)  # (B, 1, d_model)
        restart = [not self.autoregressive] * self.n_tokens  # the tokens whose input is the start token
        if self.first_of_agent is not None:
            restart = [r or f for r, f in zip(restart, self.first_of_agent.tolist())]
        x = start + pos_t[0]  # (B, 1, d_model)
        for t in range(self.n_tokens):
            if cache is not None:
                h = self.decoder.step(x, cache)[:, 0]  # (B, d_model)
            else:
                inputs[:, t : t + 1] = x
                h = self.decoder(inputs[:, : t + 1], rep, token_memory, **masks)[:, t]  # (B, d_model)
            w, b, lo = heads[t]
            log_p, probs = masked_log_softmax(F.linear(h, w, b), valid_t[t])  # (B, m_t) each
            choice = log_p.argmax(-1, keepdim=True) if deterministic else th.multinomial(probs, 1)  # (B, 1)
            choices.append(choice)
            log_probs.append(log_p.gather(1, choice))
            if t + 1 < self.n_tokens:
                prev = start if restart[t + 1] else F.embedding(choice + lo, emb)
                x = prev + pos_t[t + 1]  # (B, 1, d_model): the next token's input
        tokens, log_prob = th.cat(choices, dim=1), th.cat(log_probs, dim=1)  # (B, L)
        return self.tokens_to_actions(tokens), self.denormalize_values(values), log_prob

    def invalidate_fast_decode(self) -> None:
        """Make the compiled path repack the parameters before its next decision.

        Needed only after writing into a parameter through ``p.data`` in place (``p.data.copy_(...)``), which
        PyTorch hides from the version counters the compiled path watches; optimizer steps, ``load_state_dict``
        and in-place updates of the parameters themselves are detected.
        """
        self._fast_decision.invalidate()

    # ------------------------------------------------------------------ the SB3 policy API
    def _check_obs(self, obs: th.Tensor) -> None:
        if not th.isfinite(obs).all():
            raise ValueError("NaN or infinite values in the observation given to the MA2DBT policy.")

    def forward(  # type: ignore[override]
        self, obs: th.Tensor, deterministic: bool = False, action_masks: th.Tensor | None = None
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        """Actions, per-agent values and per-token log-probabilities (rollout path)."""
        self._check_obs(obs)
        return self.sample(obs, deterministic=deterministic, action_masks=action_masks)

    def _predict(
        self, observation: PyTorchObs, deterministic: bool = False, action_masks: th.Tensor | None = None
    ) -> th.Tensor:  # type: ignore[override]
        # TeamPredict.predict checked the observation already
        return self.sample(observation, deterministic=deterministic, action_masks=action_masks)[0]  # type: ignore[arg-type]

    def predict_values(self, obs: PyTorchObs) -> th.Tensor:  # type: ignore[override]
        """Per-agent values ``(B, n)`` in return units."""
        if self.state_value:
            raise RuntimeError(
                "This policy's values read the env's state (state_value=True): "
                "use denormalize_values(state_values(states, obs))."
            )
        if self.separate_value_encoder:  # the actor's encoder is not needed for the values
            return self.denormalize_values(self.separate_values(obs))  # type: ignore[arg-type]
        return self.denormalize_values(self.encode(obs)[1])  # type: ignore[arg-type]

    def get_distribution(self, obs: PyTorchObs) -> Any:  # type: ignore[override]
        """Not available: the joint distribution is autoregressive; use :meth:`evaluate_actions` or :meth:`sample`."""
        raise TypeError(
            "An autoregressive team policy has no single SB3 Distribution object; use evaluate_actions() for "
            "log-probabilities of given actions or sample() to draw them."
        )


#: The SB3 alias (``MA2DBT("MlpPolicy", env)``).
MlpPolicy = TeamTransformerPolicy
