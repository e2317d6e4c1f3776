"""The encoder–decoder transformer core of MA2DBT: pre-norm blocks of either the vanilla or the DeLighT kind.

The encoder runs bidirectional self-attention over the n agents of a team (no positional encoding here: agent
embeddings are added by the caller, so the encoder is permutation-equivariant over agents). The decoder runs over the
L = n·d sub-action tokens of one joint decision: causal self-attention, attention to the encoder's representations
(queries from the token stream, keys/values from the encoder output) and a feed-forward layer per block. Both stacks
are pre-norm and end with a LayerNorm. ``Decoder.forward`` is the teacher-forced pass used in training;
``Decoder.init_cache`` + ``Decoder.step`` decode one token at a time for the rollout and give the same outputs.
(Pre-norm and standard cross-attention are the defaults; see MAT's options below.)

MAT's own semantics (PKU-MARL/Multi-Agent-Transformer, the ``MAT`` preset) are two options of the vanilla block:
``TransformerConfig.norm="post"`` (post-LN blocks LN(x + f(x)); each stack then normalises its input with ``ln_f``
instead of its output) and ``TransformerConfig.cross_attention="mat"`` (the decoder's second attention takes, for
each token, the encoder row of the token's agent as query and residual, ``token_memory`` (B, L, d_m), and the
action stream as keys/values, causally). Both work in ``forward`` and in ``init_cache`` + ``step``; the compiled
rollout path (``fast_decode``) declines them.

Block types (``TransformerConfig.block``):

- ``"vanilla"``: multi-head attention at width d_m followed by a GELU MLP d_m → 4·d_m → d_m (tanh-approximate
  GELU: the erf form costs ~4x as much at rollout sizes).
- ``"delight"``: DeLighT (Mehta et al., "DeLighT: Deep and Light-weight Transformer", ICLR 2021), following the
  authors' code (sacmehta/delight) where it differs from the paper:

  * DExTra (paper Sec. 3.1, Fig. 2): an input Linear d_m → d_h = d_m/2 with LayerNorm and swish gives X; then N
    group linear layers, each one batched matmul over its groups followed by a per-group LayerNorm and swish. Layers
    1..⌈N/2⌉ expand linearly from d_h to w·d_m features, the remaining layers reduce linearly to d_o = d_m/2 (widths are
    rounded to a multiple of the group counts of the layer and of the next layer; the last width is exactly d_o).
  * Groups start at 2 and double per expansion layer up to g_max = 2^⌈log₂(d_m/32)⌉, mirrored in the reduction
    layers: ``min(2^(k+1), g_max)`` with k = min(l, N−1−l). For d_m ≤ 32 the formula gives g_max ≤ 1, so g_max is
    clamped to 1 and every layer has one group (plain linear layers); d_m = 64 gives g_max = 2.
  * The per-group LayerNorm normalises each group's features with their own statistics and a per-feature affine
    (exactly ``nn.GroupNorm(groups, width)`` applied to one token's features).
  * Feature shuffle after every group layer but the last (whose output goes to a dense layer, where a shuffle would
    only permute weights); the input mixer concatenates all of X to every group's input of layers 2..N; an output
    Linear (d_o + d_h → d_o) takes the last layer's output concatenated with X.
  * Single-head attention at width d_o whose q/k/v are projected from the DExTra output, output projected back to
    d_m; the light FFN d_m → d_m/4 → d_m with swish (paper Sec. 3.2).
  * Block-wise scaling over the B blocks of a stack (paper Sec. 3.3): block b has DExTra depth
    ``floor(linspace(N_min, N_max, B))[b]`` and width multiplier ``linspace(w_m, w_m + N_max/N_min − 1, B)[b]``; a
    stack of one block uses (N_min, w_m). The encoder and the decoder each use this schedule.
  * Decoder blocks (our choice where the MA2DBT paper, section III.B, names only the modules: DeLighT, masked
    self-attention, attention, FFN): DExTra feeds only the causal self-attention; a cross-attention between
    self-attention and FFN is single-head at width d_o too, with queries projected from the normalised residual
    stream (d_m) and keys/values from the encoder output (d_m), output projected back to d_m.
  * Pre-norm (LayerNorm before DExTra, cross-attention and FFN): the authors' language-model code forces it
    (sacmehta/delight: "training is not stable without this"), and it is the safer choice for RL.

Incremental decoding. At the sizes of a rollout (batch 1–16, one token, width 64) eager PyTorch is dominated by the
per-op overhead, so every linear map not separated from the next by a nonlinearity is folded into one matrix, once
per joint decision in ``Decoder.init_cache`` (the parameter-only part can be folded once per rollout with
``Decoder.fold_weights`` and passed in), and ``Decoder.step`` (L times per decision) runs only the remaining ops:

- self-attention: one matmul gives, per head, the scaled query, the key, and the value already multiplied by the
  head's slice of the output projection (plus 1/n_head of its bias); key and projected value are written in place
  into a preallocated buffer (B, n_head, max_len, hs + d_m), scores against the whole buffer with a precomputed
  additive causal mask row (-inf beyond position t; unwritten slots are zeros), and one ``baddbmm`` computes
  residual + Σ_heads softmax·(projected values);
- cross-attention: the keys of the encoder output are folded into the query projection (scores = x̂·A + c with
  A = W_q^T K^T/√hs per batch element) and its values into the output projection, so it costs two ``baddbmm``;
- DeLighT: group linear layers become block-diagonal dense matrices whose rows absorb the previous feature shuffle,
  the input-mixer terms of every layer are one matmul of X, and DExTra's output Linear is folded into the fused
  q/k/v projection.

These are exact algebraic rewrites (equal up to float rounding; the tests check 1e-5). ``step`` skips dropout, so it
equals ``forward`` in eval mode or with dropout 0.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor, nn

BLOCK_TYPES = ("delight", "vanilla")
NORM_TYPES = ("pre", "post")
CROSS_ATTENTION_TYPES = ("standard", "mat")


@dataclass
class TransformerConfig:
    """Sizes of the encoder and the decoder (each has ``n_blocks`` blocks of the same type)."""

    d_model: int = 64  # residual width d_m
    n_head: int = 1  # heads of the vanilla block; DeLighT uses single-head attention at width d_o = d_m/2
    n_blocks: int = 1  # blocks in the encoder and in the decoder each
    block: str = "delight"  # "delight" | "vanilla"
    dropout: float = 0.0  # attention, residual and FFN dropout (forward only; step never drops)
    delight_n_min: int = 4  # DExTra depth of the first block (N_min)
    delight_n_max: int = 8  # DExTra depth of the last block (N_max)
    delight_width_mult: float = 2.0  # w_m: DExTra of the first block expands to w_m·d_m features
    max_len: int = 64  # default decoder cache length (tokens) of init_cache; forward accepts any length
    mlp_ratio: int = 4  # vanilla MLP hidden width = mlp_ratio·d_m
    delight_ffn_reduction: int = 4  # DeLighT light FFN hidden width = d_m / delight_ffn_reduction
    norm: str = "pre"  # "pre" | "post" (MAT's post-LN blocks; vanilla only)
    cross_attention: str = "standard"  # "standard" | "mat" (MAT's decoder second attention; vanilla only)

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Raise ``ValueError`` if the configuration cannot build blocks."""
        if self.block not in BLOCK_TYPES:
            raise ValueError(f"Unknown transformer block {self.block!r}: expected one of {BLOCK_TYPES}")
        if self.norm not in NORM_TYPES:
            raise ValueError(f"Unknown transformer norm {self.norm!r}: expected one of {NORM_TYPES}")
        if self.cross_attention not in CROSS_ATTENTION_TYPES:
            raise ValueError(
                f"Unknown transformer cross_attention {self.cross_attention!r}: expected one of {CROSS_ATTENTION_TYPES}"
            )
        if self.block == "delight" and (self.norm != "pre" or self.cross_attention != "standard"):
            raise ValueError(
                f"norm={self.norm!r} and cross_attention={self.cross_attention!r} are MAT's options of the vanilla block: "
                "DeLighT blocks support only norm='pre' and cross_attention='standard'"
            )
        if self.d_model <= 0 or self.n_blocks <= 0 or self.max_len <= 0:
            raise ValueError(f"d_model, n_blocks and max_len must be positive, got {self}")
        if self.block == "vanilla" and (self.n_head <= 0 or self.d_model % self.n_head):
            raise ValueError(f"d_model={self.d_model} must be a positive multiple of n_head={self.n_head}")
        if self.block == "delight":
            if self.d_model % 2 or self.d_model % self.delight_ffn_reduction:
                raise ValueError(f"DeLighT needs d_model={self.d_model} divisible by 2 and by {self.delight_ffn_reduction}")
            if not 2 <= self.delight_n_min <= self.delight_n_max:
                raise ValueError(
                    f"DeLighT needs 2 <= delight_n_min <= delight_n_max, got {self.delight_n_min}, {self.delight_n_max}"
                )
            if self.delight_width_mult <= 0:
                raise ValueError(f"delight_width_mult must be positive, got {self.delight_width_mult}")


# ----------------------------------------------------------------------------------------------------------------------
# DeLighT structure


def delight_block_scaling(config: TransformerConfig) -> list[tuple[int, float]]:
    """DExTra (depth, width multiplier) of each block of a stack: block-wise scaling (Mehta et al. 2021, Sec. 3.3).

    :param config: the stack's configuration
    :return: ``[(floor(linspace(N_min, N_max, B))[b], linspace(w_m, w_m + N_max/N_min − 1, B)[b]) for b < B]``
    """
    n_min, n_max, w_m, n_blocks = config.delight_n_min, config.delight_n_max, config.delight_width_mult, config.n_blocks
    if n_blocks == 1:
        return [(n_min, w_m)]
    w_last = w_m + n_max / n_min - 1
    return [
        ((n_min * (n_blocks - 1) + (n_max - n_min) * b) // (n_blocks - 1), w_m + (w_last - w_m) * b / (n_blocks - 1))
        for b in range(n_blocks)
    ]


@dataclass(frozen=True)
class DExTraLayout:
    """Sizes of one DExTra unit."""

    d_model: int  # d_m: input width
    d_hidden: int  # d_h = d_m/2: width of the input projection X, mixed into every group of layers 2..N
    d_out: int  # d_o = d_m/2: output width
    groups: tuple[int, ...]  # groups of each group linear layer
    widths: tuple[int, ...]  # output features of each group linear layer (the last is d_o)

    @property
    def depth(self) -> int:
        """Number of group linear layers N."""
        return len(self.groups)


def delight_max_groups(d_model: int) -> int:
    """g_max = 2^⌈log₂(d_m/32)⌉, clamped to at least 1 (d_m ≤ 32 gives one group).

    :param d_model: residual width d_m
    :return: the largest group count of a DExTra layer
    """
    g_max = 1
    while 32 * g_max < d_model:
        g_max *= 2
    return g_max


def dextra_layout(d_model: int, depth: int, width_mult: float) -> DExTraLayout:
    """Group counts and widths of a DExTra unit of ``depth`` group linear layers.

    :param d_model: residual width d_m (even)
    :param depth: number of group linear layers N (≥ 2)
    :param width_mult: w: the widest layer has about w·d_m features
    :return: the layout
    """
    if depth < 2 or d_model % 2:
        raise ValueError(f"DExTra needs depth >= 2 and an even d_model, got depth={depth}, d_model={d_model}")
    d_hidden = d_out = d_model // 2
    g_max = delight_max_groups(d_model)
    groups = tuple(min(2 ** (min(i, depth - 1 - i) + 1), g_max) for i in range(depth))
    n_expand = math.ceil(depth / 2)
    n_reduce = depth - n_expand
    w_max = width_mult * d_model
    widths = []
    for i in range(depth):
        if i == depth - 1:
            widths.append(d_out)
            continue
        if i < n_expand:
            target = d_hidden + (w_max - d_hidden) * (i + 1) / n_expand
        else:
            target = w_max + (d_out - w_max) * (i + 1 - n_expand) / n_reduce
        multiple = math.lcm(groups[i], groups[i + 1])
        widths.append(max(multiple, math.floor(target / multiple + 0.5) * multiple))
    if d_hidden % groups[0] or d_out % groups[-1]:
        raise ValueError(f"d_model={d_model} gives d_m/2={d_hidden}, not divisible by the DExTra group counts {groups}")
    return DExTraLayout(d_model, d_hidden, d_out, groups, tuple(widths))


def _shuffle_index(n_groups: int, group_width: int, device: torch.device) -> Tensor:
    """Position after the feature shuffle of each feature f = k·c + j (group k, feature j): j·g + k."""
    return torch.arange(n_groups * group_width, device=device).view(group_width, n_groups).t().reshape(-1)


class GroupLinear(nn.Module):
    """``n_groups`` independent linear maps, one per feature group, computed as one batched matmul."""

    def __init__(self, n_groups: int, in_group: int, out_group: int) -> None:
        """
        :param n_groups: number of groups g
        :param in_group: input features per group
        :param out_group: output features per group
        """
        super().__init__()
        self.n_groups, self.in_group, self.out_group = n_groups, in_group, out_group
        bound = in_group**-0.5  # nn.Linear's default init, per group
        self.weight = nn.Parameter(torch.empty(n_groups, in_group, out_group).uniform_(-bound, bound))
        self.bias = nn.Parameter(torch.empty(n_groups, out_group).uniform_(-bound, bound))

    def forward(self, x: Tensor) -> Tensor:
        """:param x: (M, g, in_group) grouped features
        :return: (M, g, out_group)
        """
        return torch.baddbmm(self.bias.unsqueeze(1), x.transpose(0, 1), self.weight).transpose(0, 1)  # (g, M, ·) → (M, g, ·)


@dataclass
class _DExTraStepWeights:
    """DExTra followed by a linear head, folded for one-token steps (see the module docstring)."""

    in_weight: Tensor  # (d_m, d_h): input Linear, transposed for addmm
    z_weight: Tensor  # (d_h, Σ): X → [layer-1 pre-activation, mixer term of layers 2..N, X term of out_proj∘head]
    z_bias: Tensor  # (Σ,)
    split_sizes: list[int]  # [w_1, ..., w_N, head width]
    layer_weights: list[Tensor]  # (w_{l-1}, w_l) for layers 2..N: block-diagonal, rows permuted by the shuffle
    out_weight: Tensor  # (d_o, head width): last layer → out_proj∘head


class DExTra(nn.Module):
    """DeLighT transformation: deep, expand-reduce group linear layers with input mixing (Mehta et al. 2021, Sec. 3.1)."""

    def __init__(self, layout: DExTraLayout) -> None:
        """:param layout: group counts and widths, see :func:`dextra_layout`"""
        super().__init__()
        self.layout = layout
        d_m, d_h, d_o = layout.d_model, layout.d_hidden, layout.d_out
        self.in_proj = nn.Linear(d_m, d_h)
        self.in_norm = nn.LayerNorm(d_h)
        self.layers = nn.ModuleList()
        self.norms = nn.ModuleList()
        prev = d_h
        for i, (g, w) in enumerate(zip(layout.groups, layout.widths, strict=True)):
            in_group = prev // g + (d_h if i > 0 else 0)  # input mixer: all of X joins every group after layer 1
            self.layers.append(GroupLinear(g, in_group, w // g))
            self.norms.append(nn.GroupNorm(g, w))  # LayerNorm per group
            prev = w
        self.out_proj = nn.Linear(d_o + d_h, d_o)

    def forward(self, x: Tensor) -> Tensor:
        """:param x: (..., d_m)
        :return: (..., d_o)

        The training pass, written for few large kernels (same maths as the layer-by-layer description of the
        module docstring, equal up to float rounding; ``tests/test_transformer.py`` pins it against a plain
        per-group loop with ``nn.GroupNorm``):

        - the input-mixer term of every layer 2..N (X times the rows of its weight that see X) and the X term of
          the output Linear are one matmul of X, whose slices enter each group's ``addmm`` as its bias;
        - each group of a layer is one ``addmm`` on a strided column slice of the previous output (no copy);
        - the per-group LayerNorm (``nn.GroupNorm`` of one token) is ``F.layer_norm`` over the group's features
          with the group's slice of the affine: fused, where ``F.group_norm`` on (M, C) rows is several times
          slower, its backward most;
        - the feature shuffle is the ``stack`` of the groups' outputs along a new last axis (feature j of group k
          lands at j·g + k), and the swish runs once on the contiguous result (it is elementwise, so it commutes
          with the shuffle).
        """
        lead = x.shape[:-1]
        d_h, d_o = self.layout.d_hidden, self.layout.d_out
        z = F.silu(self.in_norm(self.in_proj(x.reshape(-1, x.shape[-1]))))  # (M, d_h)
        m = z.shape[0]
        w_last, w_z = self.out_proj.weight.split([d_o, d_h], dim=1)  # (d_o, d_o), (d_o, d_h)
        later = list(self.layers)[1:]  # not self.layers[1:]: slicing builds a ModuleList, whose registration hooks fire
        mix_weights = [layer.weight[:, layer.in_group - d_h :].transpose(0, 1).reshape(d_h, -1) for layer in later]
        mix_biases = [layer.bias.reshape(-1) for layer in later]
        mix = torch.addmm(torch.cat([*mix_biases, self.out_proj.bias]), z, torch.cat([*mix_weights, w_z.t()], dim=1))
        mix_parts = mix.split([*self.layout.widths[1:], d_o], dim=1)  # (M, w_i) for layers 2..N, then (M, d_o)
        h = z
        last = len(self.layers) - 1
        for i, (layer, norm) in enumerate(zip(self.layers, self.norms, strict=True)):
            g, width = layer.n_groups, layer.n_groups * layer.out_group
            inputs = h.chunk(g, dim=1)  # g views (M, w_{i-1}/g)
            if i == 0:
                biases: list[Tensor] | tuple[Tensor, ...] = layer.bias.unbind(0)
                weights = layer.weight.unbind(0)
            else:
                biases = mix_parts[i - 1].chunk(g, dim=1)  # (M, out_group): bias + mixer term, per group
                weights = layer.weight[:, : layer.in_group - d_h].unbind(0)
            norm_w, norm_b = norm.weight.view(g, -1), norm.bias.view(g, -1)
            outs = [
                F.layer_norm(torch.addmm(biases[k], inputs[k], weights[k]), (layer.out_group,), norm_w[k], norm_b[k], norm.eps)
                for k in range(g)
            ]  # g tensors (M, out_group): group linear + per-group LayerNorm
            if g == 1:
                h = outs[0]
            elif i < last:
                h = torch.stack(outs, dim=2).view(m, width)  # feature shuffle: feature j of group k → j·g + k
            else:
                h = torch.cat(outs, dim=1)  # group-major, no shuffle before the output Linear
            h = F.silu(h)  # (M, w_i)
        return torch.addmm(mix_parts[-1], h, w_last.t()).view(*lead, -1)  # (..., d_o)

    def step_weights(self, head_weight: Tensor, head_bias: Tensor) -> _DExTraStepWeights:
        """Fold this unit and a following linear head into the matrices :meth:`step` uses.

        :param head_weight: (F, d_o) weight of the linear map applied to the DExTra output
        :param head_bias: (F,) its bias
        :return: the folded weights
        """
        d_h, d_o = self.layout.d_hidden, self.layout.d_out
        z_cols, z_biases, layer_weights = [], [], []
        for i, layer in enumerate(self.layers):
            if i == 0:
                z_cols.append(torch.block_diag(*layer.weight))  # (d_h, w_1)
            else:
                prev = self.layers[i - 1]
                w_prev, w_mix = layer.weight.split([layer.in_group - d_h, d_h], dim=1)  # (g, ·, out_group) each
                shuffle = _shuffle_index(prev.n_groups, prev.out_group, w_prev.device)
                layer_weights.append(torch.block_diag(*w_prev)[shuffle])  # (w_{i-1}, w_i)
                z_cols.append(w_mix.transpose(0, 1).reshape(d_h, -1))  # (d_h, w_i)
            z_biases.append(layer.bias.reshape(-1))
        w_last, w_z = self.out_proj.weight.split([d_o, d_h], dim=1)  # (d_o, d_o), (d_o, d_h)
        z_cols.append(w_z.t() @ head_weight.t())  # (d_h, F)
        z_biases.append(head_weight @ self.out_proj.bias + head_bias)
        return _DExTraStepWeights(
            in_weight=self.in_proj.weight.t(),
            z_weight=torch.cat(z_cols, dim=1),
            z_bias=torch.cat(z_biases),
            split_sizes=[*self.layout.widths, head_weight.shape[0]],
            layer_weights=layer_weights,
            out_weight=w_last.t() @ head_weight.t(),
        )

    def step(self, x: Tensor, sw: _DExTraStepWeights) -> Tensor:
        """head(DExTra(x)) with the folded weights: equal to ``F.linear(self(x), head_weight, head_bias)``.

        :param x: (M, d_m)
        :param sw: weights from :meth:`step_weights`
        :return: (M, F)
        """
        n = self.in_norm
        z = torch.addmm(self.in_proj.bias, x, sw.in_weight)  # (M, d_h)
        z = F.silu(F.layer_norm(z, n.normalized_shape, n.weight, n.bias, n.eps))
        parts = torch.addmm(sw.z_bias, z, sw.z_weight).split(sw.split_sizes, dim=1)
        h = parts[0]  # (M, w_1)
        for i, norm in enumerate(self.norms):
            if i > 0:
                h = torch.addmm(parts[i], h, sw.layer_weights[i - 1])  # (M, w_i)
            h = F.silu(F.group_norm(h, norm.num_groups, norm.weight, norm.bias, norm.eps))
        return torch.addmm(parts[-1], h, sw.out_weight)  # (M, F)


# ----------------------------------------------------------------------------------------------------------------------
# Attention and feed-forward


@dataclass
class _SelfAttentionCache:
    """Keys and output-projected values of the tokens decoded so far, for one block."""

    kv: Tensor  # (B, nh, max_len, hs + d_out): per slot the key and the value times the head's output projection
    keys_t: Tensor  # (B*nh, hs, max_len) view of kv
    values: Tensor  # (B, nh*max_len, d_out) view of kv


@dataclass
class _CrossAttentionCache:
    """Encoder output folded into the cross-attention's projections, for one block."""

    scores_weight: Tensor  # (B, d_q, nh*n): W_q^T K^T / sqrt(hs) per head
    scores_bias: Tensor  # (B, 1, nh*n): b_q K^T / sqrt(hs)
    values: Tensor  # (B, nh*n, d_out): V W_o^T per head + b_o / nh


@dataclass
class _MatCrossAttentionCache:
    """MAT's decoder cross-attention: queries from the per-token encoder rows, keys/values from the action stream."""

    kv: Tensor  # (B, nh, max_len, hs + d_out): per slot the key and the value times the head's output projection
    keys_t: Tensor  # (B*nh, hs, max_len) view of kv
    values: Tensor  # (B, nh*max_len, d_out) view of kv
    queries: Tensor  # (B*nh, L_q, hs): scaled queries of every token, projected from its agent's encoder row
    residual: Tensor  # (B, L_q, d_out): the per-token encoder rows (the residual stream of this sublayer)


def _causal_attention(q: Tensor, k: Tensor, v: Tensor, mask: Tensor | None = None) -> Tensor:
    """softmax(q kᵀ/√hs + causal mask) v: ``F.scaled_dot_product_attention(q, k, v, is_causal=True)`` in three kernels.

    The same attention (equal up to float rounding; ``tests/test_transformer.py`` checks it against SDPA), faster
    forward and backward on CPU at the decoder's sizes (tens of tokens; measured in ``docs/performance.md``), where
    SDPA's flash kernel works in blocks larger than the sequence.

    :param q: (B, nh, T, hs)
    :param k: (B, nh, T, hs)
    :param v: (B, nh, T, hs)
    :param mask: (T, T) additive mask to use instead of the causal one (0 where a query attends, -inf elsewhere;
        every row needs one 0)
    :return: (B, nh, T, hs)
    """
    b, nh, t, hs = q.shape
    if mask is None:
        mask = q.new_full((t, t), float("-inf")).triu(1)  # 0 on and below the diagonal
    scores = torch.baddbmm(mask, q.reshape(b * nh, t, hs), k.reshape(b * nh, t, hs).transpose(1, 2), alpha=hs**-0.5)
    return torch.bmm(scores.softmax(dim=-1), v.reshape(b * nh, t, hs)).view(b, nh, t, hs)  # (B, nh, T, hs)


class SelfAttention(nn.Module):
    """Multi-head self-attention, causal (decoder) or bidirectional (encoder)."""

    def __init__(self, d_in: int, d_attn: int, d_out: int, n_head: int, causal: bool, dropout: float) -> None:
        """
        :param d_in: width of the q/k/v inputs
        :param d_attn: attention width (n_head · head size)
        :param d_out: width of the output projection (the residual width)
        :param n_head: number of heads
        :param causal: token t attends only to tokens <= t
        :param dropout: attention-probability and output dropout
        """
        super().__init__()
        self.d_in, self.d_attn, self.d_out, self.n_head = d_in, d_attn, d_out, n_head
        self.causal, self.dropout = causal, dropout
        self.c_attn = nn.Linear(d_in, 3 * d_attn)  # fused q, k, v
        self.c_proj = nn.Linear(d_attn, d_out)
        self.resid_dropout = nn.Dropout(dropout)

    def forward(self, x: Tensor, mask: Tensor | None = None) -> Tensor:
        """:param x: (B, T, d_in)
        :param mask: (T, T) additive attention mask (0: attend, -inf: not; every row needs one 0) in place of the
            causal one (a causal block) or of none (bidirectional); it must itself be causal in a causal block
        :return: (B, T, d_out)
        """
        b, t, _ = x.shape
        nh, hs = self.n_head, self.d_attn // self.n_head
        q, k, v = self.c_attn(x).split(self.d_attn, dim=2)
        q, k, v = (u.view(b, t, nh, hs).transpose(1, 2) for u in (q, k, v))  # (B, nh, T, hs)
        dropout = self.dropout if self.training else 0.0
        if dropout == 0.0 and (self.causal or mask is not None):
            y = _causal_attention(q, k, v, mask)
        elif mask is not None:
            y = F.scaled_dot_product_attention(q, k, v, attn_mask=mask, dropout_p=dropout)
        else:
            y = F.scaled_dot_product_attention(q, k, v, dropout_p=dropout, is_causal=self.causal)
        y = y.transpose(1, 2).reshape(b, t, self.d_attn)  # (B, T, d_attn)
        return self.resid_dropout(self.c_proj(y))

    def step_projection(self) -> tuple[Tensor, Tensor]:
        """One linear map from the input to, per head, [q·hs^-1/2, k, v W_o,h^T + b_o/nh].

        :return: weight (nh·(2·hs + d_out), d_in) and bias (nh·(2·hs + d_out),)
        """
        nh, hs, d_in, d_out = self.n_head, self.d_attn // self.n_head, self.d_in, self.d_out
        w_q, w_k, w_v = self.c_attn.weight.split(self.d_attn)  # (d_attn, d_in) each
        b_q, b_k, b_v = self.c_attn.bias.split(self.d_attn)
        w_o = self.c_proj.weight.view(d_out, nh, hs).transpose(0, 1)  # (nh, d_out, hs)
        w_vo = torch.bmm(w_o, w_v.view(nh, hs, d_in))  # (nh, d_out, d_in)
        b_vo = torch.bmm(w_o, b_v.view(nh, hs, 1)).squeeze(2) + self.c_proj.bias / nh  # (nh, d_out)
        scale = hs**-0.5
        weight = torch.cat([w_q.view(nh, hs, d_in) * scale, w_k.view(nh, hs, d_in), w_vo], dim=1)  # (nh, 2hs + d_out, d_in)
        bias = torch.cat([b_q.view(nh, hs) * scale, b_k.view(nh, hs), b_vo], dim=1)
        return weight.reshape(-1, d_in), bias.reshape(-1)

    def init_step(self, batch_size: int, max_len: int, like: Tensor) -> _SelfAttentionCache:
        """Allocate the key/value buffer of incremental decoding.

        :param batch_size: B
        :param max_len: tokens the buffer holds
        :param like: tensor whose dtype and device the buffer takes
        :return: the empty cache
        """
        nh, hs = self.n_head, self.d_attn // self.n_head
        kv = like.new_zeros(batch_size, nh, max_len, hs + self.d_out)
        keys_t = kv[..., :hs].view(batch_size * nh, max_len, hs).transpose(1, 2)
        values = kv[..., hs:].view(batch_size, nh * max_len, self.d_out)
        return _SelfAttentionCache(kv, keys_t, values)

    def step(self, x: Tensor, qkv: Tensor, cache: _SelfAttentionCache, t: int, mask_row: Tensor) -> Tensor:
        """Attend from token t to tokens <= t and add the result to the residual stream.

        :param x: (B, 1, d_out) residual stream of token t
        :param qkv: (B, nh·(2·hs + d_out)) token t's input mapped by :meth:`step_projection`
        :param cache: buffer holding tokens < t; token t's key and value are written into slot t
        :param t: position of the token
        :param mask_row: (max_len,) additive mask, 0 up to t and -inf after
        :return: (B, 1, d_out) x + attention output
        """
        b, nh, hs = x.shape[0], self.n_head, self.d_attn // self.n_head
        cache.kv.select(2, t).copy_(qkv.view(b, nh, -1)[:, :, hs:])  # key and projected value into slot t
        q = qkv.view(b * nh, 1, -1)[:, :, :hs]  # (B*nh, 1, hs)
        att = torch.baddbmm(mask_row, q, cache.keys_t).softmax(dim=-1)  # (B*nh, 1, max_len)
        return torch.baddbmm(x, att.view(b, 1, -1), cache.values)  # (B, 1, d_out): sums the heads too


class CrossAttention(nn.Module):
    """Multi-head attention from the token stream (queries) to the encoder output (keys and values)."""

    def __init__(self, d_q: int, d_kv: int, d_attn: int, d_out: int, n_head: int, dropout: float) -> None:
        """
        :param d_q: width of the query input (the residual stream)
        :param d_kv: width of the encoder output
        :param d_attn: attention width (n_head · head size)
        :param d_out: width of the output projection
        :param n_head: number of heads
        :param dropout: attention-probability and output dropout
        """
        super().__init__()
        self.d_q, self.d_attn, self.d_out, self.n_head, self.dropout = d_q, d_attn, d_out, n_head, dropout
        self.q_proj = nn.Linear(d_q, d_attn)
        self.kv_proj = nn.Linear(d_kv, 2 * d_attn)
        self.c_proj = nn.Linear(d_attn, d_out)
        self.resid_dropout = nn.Dropout(dropout)

    def forward(self, x: Tensor, memory: Tensor, causal: bool = False, mask: Tensor | None = None) -> Tensor:
        """:param x: (B, T, d_q)
        :param memory: (B, n, d_kv)
        :param causal: query t attends only to memory rows <= t (MAT's decoder: memory is the action stream, n = T)
        :param mask: (T, n) additive mask (0: attend, -inf: not; every row needs one 0); not with ``causal``
        :return: (B, T, d_out)
        """
        b, t, _ = x.shape
        nh, hs = self.n_head, self.d_attn // self.n_head
        q = self.q_proj(x).view(b, t, nh, hs).transpose(1, 2)  # (B, nh, T, hs)
        k, v = self.kv_proj(memory).split(self.d_attn, dim=2)
        k, v = (u.view(b, -1, nh, hs).transpose(1, 2) for u in (k, v))  # (B, nh, n, hs)
        dropout = self.dropout if self.training else 0.0
        y = F.scaled_dot_product_attention(q, k, v, attn_mask=mask, dropout_p=dropout, is_causal=causal)
        y = y.transpose(1, 2).reshape(b, t, self.d_attn)  # (B, T, d_attn)
        return self.resid_dropout(self.c_proj(y))

    def init_step(self, memory: Tensor) -> _CrossAttentionCache:
        """Fold the encoder output into the query and output projections.

        :param memory: (B, n, d_kv)
        :return: the folded tensors
        """
        b, n, _ = memory.shape
        nh, hs = self.n_head, self.d_attn // self.n_head
        k, v = self.kv_proj(memory).split(self.d_attn, dim=2)
        k, v = k.reshape(b, n, nh, hs), v.reshape(b, n, nh, hs)
        scale = hs**-0.5
        w_q = self.q_proj.weight.view(nh, hs, self.d_q) * scale
        b_q = self.q_proj.bias.view(nh, hs) * scale
        w_o = self.c_proj.weight.view(self.d_out, nh, hs)
        return _CrossAttentionCache(
            scores_weight=torch.einsum("hsq,bjhs->bqhj", w_q, k).reshape(b, self.d_q, nh * n),
            scores_bias=torch.einsum("hs,bjhs->bhj", b_q, k).reshape(b, 1, nh * n),
            values=torch.einsum("bjhs,ohs->bhjo", v, w_o).reshape(b, nh * n, self.d_out) + self.c_proj.bias / nh,
        )

    def step(self, x: Tensor, xq: Tensor, cache: _CrossAttentionCache, mask_row: Tensor | None = None) -> Tensor:
        """:param x: (B, 1, d_out) residual stream
        :param xq: (B, 1, d_q) normalised query input
        :param cache: from :meth:`init_step`
        :param mask_row: (n,) additive mask over the memory rows (a row of :meth:`forward`'s ``mask``), or None
        :return: (B, 1, d_out) x + attention output
        """
        att = torch.baddbmm(cache.scores_bias, xq, cache.scores_weight)  # (B, 1, nh*n)
        if mask_row is not None:
            att = att + mask_row.repeat(self.n_head)  # the same row for every head
        if self.n_head == 1:
            att = att.softmax(dim=-1)
        else:
            b = x.shape[0]
            att = att.view(b, self.n_head, -1).softmax(dim=-1).view(b, 1, -1)  # softmax per head
        return torch.baddbmm(x, att, cache.values)  # (B, 1, d_out)

    def kv_step_projection(self) -> tuple[Tensor, Tensor]:
        """One linear map from a key/value input to, per head, [k, v W_o,h^T + b_o/nh] (MAT's causal form).

        :return: weight (nh·(hs + d_out), d_kv) and bias (nh·(hs + d_out),)
        """
        nh, hs, d_out = self.n_head, self.d_attn // self.n_head, self.d_out
        w_k, w_v = self.kv_proj.weight.split(self.d_attn)  # (d_attn, d_kv) each
        b_k, b_v = self.kv_proj.bias.split(self.d_attn)
        d_kv = w_k.shape[1]
        w_o = self.c_proj.weight.view(d_out, nh, hs).transpose(0, 1)  # (nh, d_out, hs)
        w_vo = torch.bmm(w_o, w_v.view(nh, hs, d_kv))  # (nh, d_out, d_kv)
        b_vo = torch.bmm(w_o, b_v.view(nh, hs, 1)).squeeze(2) + self.c_proj.bias / nh  # (nh, d_out)
        weight = torch.cat([w_k.view(nh, hs, d_kv), w_vo], dim=1)  # (nh, hs + d_out, d_kv)
        bias = torch.cat([b_k.view(nh, hs), b_vo], dim=1)
        return weight.reshape(-1, d_kv), bias.reshape(-1)

    def init_step_mat(self, token_memory: Tensor, max_len: int) -> _MatCrossAttentionCache:
        """Project the per-token queries and allocate the key/value buffer of the action stream.

        :param token_memory: (B, L_q, d_q) query and residual rows, one per token
        :param max_len: tokens the buffer holds
        :return: the empty cache
        """
        b, n_q, _ = token_memory.shape
        nh, hs = self.n_head, self.d_attn // self.n_head
        q = self.q_proj(token_memory) * hs**-0.5  # (B, L_q, d_attn)
        queries = q.view(b, n_q, nh, hs).transpose(1, 2).reshape(b * nh, n_q, hs)
        kv = token_memory.new_zeros(b, nh, max_len, hs + self.d_out)
        keys_t = kv[..., :hs].view(b * nh, max_len, hs).transpose(1, 2)
        values = kv[..., hs:].view(b, nh * max_len, self.d_out)
        return _MatCrossAttentionCache(kv, keys_t, values, queries, token_memory)

    def step_mat(self, kvp: Tensor, cache: _MatCrossAttentionCache, t: int, mask_row: Tensor) -> Tensor:
        """Token t's encoder row attends to the action stream at positions <= t; the result joins that row.

        :param kvp: (B, nh·(hs + d_out)) token t's action-stream input mapped by :meth:`kv_step_projection`
        :param cache: buffer holding tokens < t; token t's key and value are written into slot t
        :param t: position of the token
        :param mask_row: (max_len,) additive mask, 0 up to t and -inf after
        :return: (B, 1, d_out) token_memory[:, t] + attention output
        """
        b, nh = kvp.shape[0], self.n_head
        cache.kv.select(2, t).copy_(kvp.view(b, nh, -1))
        att = torch.baddbmm(mask_row, cache.queries[:, t : t + 1], cache.keys_t).softmax(dim=-1)  # (B*nh, 1, max_len)
        return torch.baddbmm(cache.residual[:, t : t + 1], att.view(b, 1, -1), cache.values)  # (B, 1, d_out)


class MLP(nn.Module):
    """Position-wise feed-forward layer d → d_hidden → d."""

    def __init__(self, d_model: int, d_hidden: int, activation: Callable[[Tensor], Tensor], dropout: float) -> None:
        """
        :param d_model: input and output width
        :param d_hidden: hidden width
        :param activation: elementwise nonlinearity (``gelu_tanh``, ``F.silu``)
        :param dropout: output dropout
        """
        super().__init__()
        self.c_fc = nn.Linear(d_model, d_hidden)
        self.c_proj = nn.Linear(d_hidden, d_model)
        self.act = activation
        self.dropout = nn.Dropout(dropout)

    def forward(self, x: Tensor) -> Tensor:
        """:param x: (..., d_model)
        :return: (..., d_model)
        """
        return self.dropout(self.c_proj(self.act(self.c_fc(x))))

    def step(self, x: Tensor, fc_weight: Tensor, proj_weight: Tensor) -> Tensor:
        """Forward without dropout, with pre-transposed weights (saves the transposes of ``F.linear``).

        :param x: (M, d_model)
        :param fc_weight: ``c_fc.weight.t()``
        :param proj_weight: ``c_proj.weight.t()``
        :return: (M, d_model)
        """
        return torch.addmm(self.c_proj.bias, self.act(torch.addmm(self.c_fc.bias, x, fc_weight)), proj_weight)


def gelu_tanh(x: Tensor) -> Tensor:
    """GELU, tanh approximation (GPT-2's; several times faster than the erf form on one CPU thread).

    :param x: any tensor
    :return: elementwise GELU of x
    """
    return F.gelu(x, approximate="tanh")


def _layer_norm(ln: nn.LayerNorm, x: Tensor) -> Tensor:
    return F.layer_norm(x, ln.normalized_shape, ln.weight, ln.bias, ln.eps)


# ----------------------------------------------------------------------------------------------------------------------
# Blocks and stacks


@dataclass
class _FoldedBlock:
    """Parameter-only folded matrices of one decoder block."""

    qkv_weight: Tensor | None  # vanilla: fused q/k/v projection (d_m, F), transposed for addmm; None for DeLighT
    qkv_bias: Tensor | None  # (F,)
    dextra: _DExTraStepWeights | None  # DeLighT: DExTra folded with the q/k/v projection
    mlp_fc_weight: Tensor  # (d_m, d_hidden): c_fc.weight.t()
    mlp_proj_weight: Tensor  # (d_hidden, d_m): c_proj.weight.t()
    cross_kv_weight: Tensor | None = None  # MAT cross-attention: fused key / projected-value map (d_m, F), transposed
    cross_kv_bias: Tensor | None = None  # (F,)


@dataclass
class _BlockCache:
    """Everything one decoder block needs for one-token steps."""

    weights: _FoldedBlock
    self_attn: _SelfAttentionCache
    cross_attn: _CrossAttentionCache | _MatCrossAttentionCache


class Block(nn.Module):
    """Transformer block: self-attention, cross-attention (decoder only), feed-forward.

    DeLighT blocks feed the self-attention from a DExTra unit, attend with one head at width d_m/2 and use the light
    FFN d_m → d_m/4 → d_m; vanilla blocks attend with ``n_head`` heads at width d_m and use a 4x GELU MLP.

    ``config.norm``: ``"pre"`` adds each sublayer of the normalised stream to the stream (x + f(LN(x))); ``"post"``
    normalises after the residual sum (LN(x + f(x)), MAT's blocks). ``config.cross_attention`` (decoder):
    ``"standard"`` attends from the token stream to the encoder output; ``"mat"`` is MAT's second decoder attention:
    the query and the residual come from the encoder row of the token's agent (``token_memory``), the keys and values
    from the action stream (the self-attention sublayer's output, normalised first under pre-norm), causally (token t
    attends to action-stream positions <= t); the sublayer's output replaces the stream: ``token_memory + attn``
    (pre) or ``LN(token_memory + attn)`` (post).
    """

    def __init__(self, config: TransformerConfig, index: int, causal: bool, cross: bool) -> None:
        """
        :param config: stack configuration
        :param index: position of the block in its stack (sets the DeLighT depth and width)
        :param causal: causal self-attention (decoder)
        :param cross: attention to the encoder output (decoder)
        """
        super().__init__()
        config.validate()
        d = config.d_model
        self.dextra: DExTra | None = None
        self.post_norm = config.norm == "post"
        self.mat_cross = cross and config.cross_attention == "mat"
        if config.block == "delight":
            depth, width_mult = delight_block_scaling(config)[index]
            self.dextra = DExTra(dextra_layout(d, depth, width_mult))
            d_attn, n_head, d_in = d // 2, 1, self.dextra.layout.d_out
            ffn = MLP(d, d // config.delight_ffn_reduction, F.silu, config.dropout)
        else:
            d_attn, n_head, d_in = d, config.n_head, d
            ffn = MLP(d, config.mlp_ratio * d, gelu_tanh, config.dropout)
        self.ln_1 = nn.LayerNorm(d)
        self.attn = SelfAttention(d_in, d_attn, d, n_head, causal, config.dropout)
        self.ln_2 = nn.LayerNorm(d) if cross else None
        self.cross_attn = CrossAttention(d, d, d_attn, d, n_head, config.dropout) if cross else None
        self.ln_3 = nn.LayerNorm(d)
        self.mlp = ffn

    def forward(
        self,
        x: Tensor,
        memory: Tensor | None = None,
        token_memory: Tensor | None = None,
        mask: Tensor | None = None,
        cross_mask: Tensor | None = None,
    ) -> Tensor:
        """:param x: (B, T, d_m)
        :param memory: (B, n, d_m) encoder output (decoder blocks with standard cross-attention)
        :param token_memory: (B, T, d_m) the encoder row of each token's agent (decoder blocks with MAT cross-attention)
        :param mask: (T, T) additive self-attention mask in place of the block's own (see :class:`SelfAttention`)
        :param cross_mask: (T, n) additive mask of the standard cross-attention (see :class:`CrossAttention`)
        :return: (B, T, d_m)
        """
        if self.post_norm:
            x = self.ln_1(x + self.attn(x, mask))
        else:
            h = self.ln_1(x)
            x = x + self.attn(h if self.dextra is None else self.dextra(h), mask)
        if self.cross_attn is not None:
            if self.mat_cross:
                if token_memory is None or token_memory.shape != x.shape:
                    shape = None if token_memory is None else tuple(token_memory.shape)
                    raise ValueError(
                        f"MAT cross-attention needs `token_memory` of the tokens' shape {tuple(x.shape)}, got {shape}"
                    )
                x = token_memory + self.cross_attn(token_memory, x if self.post_norm else self.ln_2(x), causal=True)
                if self.post_norm:
                    x = self.ln_2(x)
            else:
                if memory is None:
                    raise ValueError("a decoder block needs the encoder output `memory`")
                if self.post_norm:
                    x = self.ln_2(x + self.cross_attn(x, memory, mask=cross_mask))
                else:
                    x = x + self.cross_attn(self.ln_2(x), memory, mask=cross_mask)
        return self.ln_3(x + self.mlp(x)) if self.post_norm else x + self.mlp(self.ln_3(x))

    def fold(self) -> _FoldedBlock:
        """Fold the linear maps of the q/k/v path (DExTra included) for one-token steps.

        :return: matrices that depend on the parameters only
        """
        w, b = self.attn.step_projection()
        mlp = (self.mlp.c_fc.weight.t(), self.mlp.c_proj.weight.t())
        if self.dextra is not None:
            return _FoldedBlock(None, None, self.dextra.step_weights(w, b), *mlp)
        if self.mat_cross:
            assert self.cross_attn is not None
            w_kv, b_kv = self.cross_attn.kv_step_projection()
            return _FoldedBlock(w.t(), b, None, *mlp, cross_kv_weight=w_kv.t(), cross_kv_bias=b_kv)
        return _FoldedBlock(w.t(), b, None, *mlp)

    def init_step(
        self, memory: Tensor, max_len: int, weights: _FoldedBlock, token_memory: Tensor | None = None
    ) -> _BlockCache:
        """Fold the encoder output into the cross-attention and allocate the key/value buffer(s).

        :param memory: (B, n, d_m) encoder output
        :param max_len: tokens the buffer holds
        :param weights: from :meth:`fold`
        :param token_memory: (B, L, d_m) the encoder row of each token's agent (MAT cross-attention only)
        :return: the block's cache
        """
        if self.cross_attn is None:
            raise ValueError("only decoder blocks (cross=True) decode incrementally")
        if self.mat_cross:
            if token_memory is None:
                raise ValueError("MAT cross-attention needs `token_memory` (B, L, d_m) to decode incrementally")
            cross: _CrossAttentionCache | _MatCrossAttentionCache = self.cross_attn.init_step_mat(token_memory, max_len)
        else:
            cross = self.cross_attn.init_step(memory)
        return _BlockCache(
            weights=weights,
            self_attn=self.attn.init_step(memory.shape[0], max_len, memory),
            cross_attn=cross,
        )

    def step(self, x: Tensor, cache: _BlockCache, t: int, mask_row: Tensor, cross_row: Tensor | None = None) -> Tensor:
        """One token through the block (no dropout).

        :param x: (B, 1, d_m) residual stream of token t
        :param cache: from :meth:`init_step`, holding tokens < t
        :param t: position of the token
        :param mask_row: (max_len,) additive causal mask of row t
        :param cross_row: (n,) additive mask of token t's standard cross-attention, or None
        :return: (B, 1, d_m)
        """
        b, w = x.shape[0], cache.weights
        post = self.post_norm
        h = (x if post else _layer_norm(self.ln_1, x)).view(b, -1)  # (B, d_m)
        qkv = torch.addmm(w.qkv_bias, h, w.qkv_weight) if w.dextra is None else self.dextra.step(h, w.dextra)
        x = self.attn.step(x, qkv, cache.self_attn, t, mask_row)
        if post:
            x = _layer_norm(self.ln_1, x)
        if self.mat_cross:
            kv_in = (x if post else _layer_norm(self.ln_2, x)).view(b, -1)
            kvp = torch.addmm(w.cross_kv_bias, kv_in, w.cross_kv_weight)
            x = self.cross_attn.step_mat(kvp, cache.cross_attn, t, mask_row)
            if post:
                x = _layer_norm(self.ln_2, x)
        elif post:
            x = _layer_norm(self.ln_2, self.cross_attn.step(x, x, cache.cross_attn, cross_row))
        else:
            x = self.cross_attn.step(x, _layer_norm(self.ln_2, x), cache.cross_attn, cross_row)
        if post:
            h = self.mlp.step(x.view(b, -1), w.mlp_fc_weight, w.mlp_proj_weight)  # (B, d_m)
            return _layer_norm(self.ln_3, x + h.unsqueeze(1))
        h = self.mlp.step(_layer_norm(self.ln_3, x).view(b, -1), w.mlp_fc_weight, w.mlp_proj_weight)  # (B, d_m)
        return x + h.unsqueeze(1)


class Encoder(nn.Module):
    """Bidirectional self-attention blocks over the agents of a team, then a LayerNorm.

    Post-LN (``config.norm == "post"``, MAT's layout): the LayerNorm ``ln_f`` is applied to the input instead (the
    last block's output is normalised already).
    """

    def __init__(self, config: TransformerConfig) -> None:
        """:param config: sizes and block type"""
        super().__init__()
        config.validate()
        self.config = config
        self.blocks = nn.ModuleList(Block(config, i, causal=False, cross=False) for i in range(config.n_blocks))
        self.ln_f = nn.LayerNorm(config.d_model)

    def forward(self, x: Tensor, mask: Tensor | None = None) -> Tensor:
        """:param x: (B, n, d_m) agent embeddings
        :param mask: (n, n) additive attention mask (0: agent i attends to agent j, -inf: not), or None (every agent
            attends to every agent)
        :return: (B, n, d_m) representations
        """
        post = self.config.norm == "post"
        if post:
            x = self.ln_f(x)
        for block in self.blocks:
            x = block(x, mask=mask)
        return x if post else self.ln_f(x)


@dataclass
class DecoderWeights:
    """A decoder's folded q/k/v-path matrices (:meth:`Decoder.fold_weights`), valid while its parameters are unchanged."""

    blocks: list[_FoldedBlock]


@dataclass
class DecoderCache:
    """State of incremental decoding of one batch of joint decisions."""

    blocks: list[_BlockCache]  # per decoder block: folded weights, key/value buffer, folded encoder output
    mask: Tensor  # (max_len, max_len) additive causal mask: 0 on and below the diagonal, -inf above
    max_len: int  # tokens the buffers hold
    pos: int = 0  # position of the next token to decode
    limit: int | None = None  # tokens that can be decoded (max_len, or fewer rows of token_memory); None: max_len
    cross_mask: Tensor | None = None  # (max_len, n) additive mask of the cross-attention, or None


class Decoder(nn.Module):
    """Causal self-attention + attention to the encoder output + FFN per block, then a LayerNorm.

    ``forward`` is the teacher-forced pass over all tokens; ``init_cache`` and ``step`` decode one token at a time
    with the same result. Post-LN (``config.norm == "post"``): ``ln_f`` normalises the input instead of the output,
    as in MAT. With ``config.cross_attention == "mat"`` every call also takes ``token_memory`` (B, L, d_m): for each
    token, the encoder row of the agent it decides for (see :class:`Block`).
    """

    def __init__(self, config: TransformerConfig) -> None:
        """:param config: sizes and block type"""
        super().__init__()
        config.validate()
        self.config = config
        self.blocks = nn.ModuleList(Block(config, i, causal=True, cross=True) for i in range(config.n_blocks))
        self.ln_f = nn.LayerNorm(config.d_model)

    @property
    def needs_token_memory(self) -> bool:
        """Whether ``forward`` and ``init_cache`` need ``token_memory`` (MAT cross-attention)."""
        return self.config.cross_attention == "mat"

    def forward(
        self,
        x: Tensor,
        memory: Tensor,
        token_memory: Tensor | None = None,
        mask: Tensor | None = None,
        cross_mask: Tensor | None = None,
    ) -> Tensor:
        """:param x: (B, L, d_m) token inputs (token t's input encodes token t−1's choice)
        :param memory: (B, n, d_m) encoder output
        :param token_memory: (B, L, d_m) the encoder row of each token's agent; needed by MAT cross-attention only
            (its first L rows are used when it is longer than x)
        :param mask: (L_max, L_max) additive self-attention mask in place of the causal one (it must be causal
            itself: 0 only on or below the diagonal; its first L rows and columns are used), or None
        :param cross_mask: (L_max, n) additive mask of the standard cross-attention (first L rows used), or None
        :return: (B, L, d_m); output t depends on inputs <= t only
        """
        post = self.config.norm == "post"
        t = x.shape[1]
        if token_memory is not None and self.needs_token_memory:
            token_memory = token_memory[:, :t]
        mask = None if mask is None else mask[:t, :t]
        cross_mask = None if cross_mask is None else cross_mask[:t]
        if post:
            x = self.ln_f(x)
        for block in self.blocks:
            x = block(x, memory, token_memory, mask, cross_mask)
        return x if post else self.ln_f(x)

    def fold_weights(self) -> DecoderWeights:
        """Fold the parameter-only matrices of :meth:`step` once, e.g. once per rollout (weights fixed while collecting).

        Passing the result to :meth:`init_cache` saves most of its cost (for DeLighT, one matrix per group layer).
        It is not refreshed automatically: fold again after every parameter update.

        :return: the folded matrices
        """
        return DecoderWeights([block.fold() for block in self.blocks])

    def init_cache(
        self,
        memory: Tensor,
        max_len: int | None = None,
        weights: DecoderWeights | None = None,
        token_memory: Tensor | None = None,
        mask: Tensor | None = None,
        cross_mask: Tensor | None = None,
    ) -> DecoderCache:
        """Prepare incremental decoding of one joint decision: call once, then :meth:`step` per token.

        :param memory: (B, n, d_m) encoder output
        :param max_len: tokens to decode at most (default ``config.max_len``)
        :param weights: from :meth:`fold_weights` with the current parameters; folded here when None
        :param token_memory: (B, L, d_m) the encoder row of each token's agent, L >= the tokens to decode (MAT
            cross-attention only; ignored otherwise)
        :param mask: (>= max_len, >= max_len) causal additive self-attention mask, as :meth:`forward`'s, or None
        :param cross_mask: (>= max_len, n) additive cross-attention mask, as :meth:`forward`'s, or None
        :return: an empty cache at position 0
        """
        max_len = self.config.max_len if max_len is None else max_len
        weights = self.fold_weights() if weights is None else weights
        if mask is None:
            mask = memory.new_full((max_len, max_len), float("-inf")).triu(1)
        else:
            mask = mask[:max_len, :max_len]
        if not self.needs_token_memory:
            token_memory = None
        elif token_memory is None:
            raise ValueError("MAT cross-attention needs `token_memory` (B, L, d_m) to decode incrementally")
        blocks = [
            block.init_step(memory, max_len, w, token_memory) for block, w in zip(self.blocks, weights.blocks, strict=True)
        ]
        limit = max_len if token_memory is None else min(max_len, token_memory.shape[1])
        return DecoderCache(blocks, mask, max_len, limit=limit, cross_mask=cross_mask)

    def step(self, x_t: Tensor, cache: DecoderCache) -> Tensor:
        """Decode token t = ``cache.pos``: equal to ``forward(x[:, :t+1], memory)[:, t:t+1]``.

        Appends the token's keys/values to the cache and advances its position. No dropout.

        :param x_t: (B, 1, d_m) input of token t
        :param cache: from :meth:`init_cache`
        :return: (B, 1, d_m)
        """
        t = cache.pos
        if t >= cache.max_len:
            raise IndexError(f"decoder cache holds {cache.max_len} tokens; pass a larger max_len to init_cache")
        if cache.limit is not None and t >= cache.limit:
            raise IndexError(f"token_memory has {cache.limit} rows; pass one per token to init_cache")
        mask_row = cache.mask[t]
        cross_row = None if cache.cross_mask is None else cache.cross_mask[t]
        post = self.config.norm == "post"
        if post:
            x_t = _layer_norm(self.ln_f, x_t)
        for block, block_cache in zip(self.blocks, cache.blocks, strict=True):
            x_t = block.step(x_t, block_cache, t, mask_row, cross_row)
        cache.pos = t + 1
        return x_t if post else _layer_norm(self.ln_f, x_t)
