"""Tests of the transformer core: incremental decoding == teacher forcing, causality, equivariance, DeLighT structure."""

from collections.abc import Iterator

import pytest
import torch

from sb3_ma2dbt.common.transformer import (
    DExTra,
    Decoder,
    Encoder,
    GroupLinear,
    TransformerConfig,
    delight_block_scaling,
    delight_max_groups,
    dextra_layout,
)

CONFIGS = [
    pytest.param(dict(block=block, n_blocks=n_blocks, **extra), id=f"{block}-{n_blocks}{'-' + name if name else ''}")
    for block, extra, name in [
        ("delight", {}, ""),
        ("delight", {"d_model": 32}, "d32"),  # g_max = 1: one group per layer
        ("vanilla", {}, ""),
        ("vanilla", {"n_head": 4}, "4heads"),
        ("vanilla", {"norm": "post"}, "post"),
        ("vanilla", {"cross_attention": "mat"}, "mat"),
        ("vanilla", {"norm": "post", "cross_attention": "mat", "n_head": 4}, "post-mat-4heads"),  # MAT's own blocks
    ]
    for n_blocks in (1, 2)
]
N_AGENTS, SEQ_LEN, BATCH = 4, 12, 3


@pytest.fixture(autouse=True, scope="module")
def one_thread() -> Iterator[None]:
    """Tiny tensors: one thread is faster and does not fight other processes for cores."""
    n_threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n_threads)


def make(config_kwargs: dict, seed: int = 0) -> tuple[TransformerConfig, Encoder, Decoder]:
    torch.manual_seed(seed)
    config = TransformerConfig(**config_kwargs)
    return config, Encoder(config).eval(), Decoder(config).eval()


def inputs(config: TransformerConfig, batch: int = BATCH) -> tuple[torch.Tensor, torch.Tensor]:
    return torch.randn(batch, N_AGENTS, config.d_model), torch.randn(batch, SEQ_LEN, config.d_model)


TOKEN_AGENT = torch.arange(SEQ_LEN) % N_AGENTS  # the agent each token decides for (as the policy's tok_agent)


def token_memory(decoder: Decoder, memory: torch.Tensor) -> torch.Tensor | None:
    """The encoder row of each token's agent, where the decoder needs it (MAT cross-attention)."""
    return memory[:, TOKEN_AGENT] if decoder.needs_token_memory else None


@pytest.mark.parametrize("config_kwargs", CONFIGS)
@pytest.mark.parametrize("max_len", [SEQ_LEN, None])
def test_cache_matches_teacher_forcing(config_kwargs: dict, max_len: int | None) -> None:
    config, encoder, decoder = make(config_kwargs)
    obs, x = inputs(config)
    with torch.no_grad():
        memory = encoder(obs)
        tm = token_memory(decoder, memory)
        full = decoder(x, memory, tm)
        cache = decoder.init_cache(memory, max_len, token_memory=tm)
        assert cache.max_len == (config.max_len if max_len is None else max_len)
        for t in range(SEQ_LEN):
            assert cache.pos == t
            out = decoder.step(x[:, t : t + 1], cache)
            assert out.shape == (BATCH, 1, config.d_model)
            torch.testing.assert_close(out, full[:, t : t + 1], atol=1e-5, rtol=0)
        # a fresh cache decodes the next decision from scratch
        cache = decoder.init_cache(memory, max_len, token_memory=tm)
        torch.testing.assert_close(decoder.step(x[:, :1], cache), full[:, :1], atol=1e-5, rtol=0)


@pytest.mark.parametrize(
    "extra", [{"block": "delight"}, {"block": "vanilla"}, {"block": "vanilla", "norm": "post", "cross_attention": "mat"}]
)
def test_weights_folded_once_serve_many_decisions(extra: dict) -> None:
    config, encoder, decoder = make({**extra, "n_blocks": 2})
    with torch.no_grad():
        weights = decoder.fold_weights()
        for _ in range(2):
            obs, x = inputs(config, batch=16)
            memory = encoder(obs)
            tm = token_memory(decoder, memory)
            full = decoder(x, memory, tm)
            cache = decoder.init_cache(memory, SEQ_LEN, weights=weights, token_memory=tm)
            out = torch.cat([decoder.step(x[:, t : t + 1], cache) for t in range(SEQ_LEN)], dim=1)
            torch.testing.assert_close(out, full, atol=1e-5, rtol=0)


def test_step_past_max_len_raises() -> None:
    _, encoder, decoder = make({})
    memory = encoder(torch.randn(1, N_AGENTS, 64))
    cache = decoder.init_cache(memory, max_len=2)
    with torch.no_grad():
        decoder.step(torch.randn(1, 1, 64), cache)
        decoder.step(torch.randn(1, 1, 64), cache)
        with pytest.raises(IndexError, match="2 tokens"):
            decoder.step(torch.randn(1, 1, 64), cache)


@pytest.mark.parametrize("config_kwargs", CONFIGS)
def test_causality_and_memory_dependence(config_kwargs: dict) -> None:
    config, encoder, decoder = make(config_kwargs)
    obs, x = inputs(config)
    with torch.no_grad():
        memory = encoder(obs)
        tm = token_memory(decoder, memory)
        out = decoder(x, memory, tm)
        for t in (0, 5, SEQ_LEN - 1):
            x_changed = x.clone()
            x_changed[:, t:] += torch.randn_like(x_changed[:, t:])
            out_changed = decoder(x_changed, memory, tm)
            torch.testing.assert_close(out_changed[:, :t], out[:, :t], atol=1e-6, rtol=0)
            assert not torch.allclose(out_changed[:, t], out[:, t], atol=1e-4)
        other_memory = encoder(torch.randn_like(obs))
        other = decoder(x, other_memory, token_memory(decoder, other_memory))
        assert (other - out).abs().amax(dim=-1).min() > 1e-4  # every token sees the encoder output


@pytest.mark.parametrize("config_kwargs", CONFIGS)
def test_encoder_is_permutation_equivariant(config_kwargs: dict) -> None:
    config, encoder, _ = make(config_kwargs)
    obs, _ = inputs(config)
    perm = torch.randperm(N_AGENTS)
    with torch.no_grad():
        out = encoder(obs)
        torch.testing.assert_close(encoder(obs[:, perm]), out[:, perm], atol=1e-5, rtol=0)
    assert out.shape == obs.shape


def test_delight_max_groups() -> None:
    # g_max = 2^ceil(log2(d_m / 32)), at least 1
    assert [delight_max_groups(d) for d in (16, 32, 48, 64, 128, 256, 512)] == [1, 1, 2, 2, 4, 8, 16]


def test_delight_block_wise_scaling_by_hand() -> None:
    config = TransformerConfig(d_model=256, n_blocks=3)  # N_min 4, N_max 8, w_m 2; g_max = 8
    # depth floor(linspace(4, 8, 3)); width linspace(2, 2 + 8/4 - 1, 3)
    assert delight_block_scaling(config) == [(4, 2.0), (6, 2.5), (8, 3.0)]
    assert delight_block_scaling(TransformerConfig(n_blocks=1)) == [(4, 2.0)]
    two_blocks = TransformerConfig(n_blocks=2, delight_n_min=3, delight_n_max=8)
    assert delight_block_scaling(two_blocks) == [(3, 2.0), (8, 2 + 8 / 3 - 1)]
    # groups 2, 4, 8, ... up to g_max, mirrored; widths from d_h = 128 up to w·256 over ceil(N/2) layers, then down to 128,
    # rounded to multiples of the group counts of the layer and the next one
    expected = [
        ((2, 4, 4, 2), (320, 512, 320, 128)),
        ((2, 4, 8, 8, 4, 2), (300, 472, 640, 472, 300, 128)),  # 298.7 -> 300, 469.3 -> 472
        ((2, 4, 8, 8, 8, 8, 4, 2), (288, 448, 608, 768, 608, 448, 288, 128)),
    ]
    for (depth, width_mult), (groups, widths) in zip(delight_block_scaling(config), expected, strict=True):
        layout = dextra_layout(256, depth, width_mult)
        assert (layout.groups, layout.widths, layout.d_hidden, layout.d_out) == (groups, widths, 128, 128)
    for stack in (Encoder(config), Decoder(config)):
        for block, (groups, widths) in zip(stack.blocks, expected, strict=True):
            layers = block.dextra.layers
            assert all(isinstance(layer, GroupLinear) for layer in layers)
            assert tuple(layer.n_groups for layer in layers) == groups
            assert tuple(layer.n_groups * layer.out_group for layer in layers) == widths
            # input mixer: layers after the first see their share of the previous output plus all of X (d_h = 128)
            in_groups = [128 // groups[0]] + [w // g + 128 for w, g in zip(widths[:-1], groups[1:], strict=True)]
            assert [layer.in_group for layer in layers] == in_groups
            assert block.dextra.out_proj.in_features == 128 + 128 and block.dextra.out_proj.out_features == 128
            assert block.attn.n_head == 1 and block.attn.d_attn == 128 and block.attn.d_out == 256
            assert block.mlp.c_fc.out_features == 64


def test_dextra_parameter_count_by_hand() -> None:
    layout = dextra_layout(64, 4, 2.0)  # d_h = d_o = 32, g_max = 2
    assert layout.groups == (2, 2, 2, 2) and layout.widths == (80, 128, 80, 32)
    expected = [
        (64 * 32 + 32, 2 * 32),  # input Linear d_m -> d_h, LayerNorm
        (2 * 16 * 40 + 80, 2 * 80),  # layer 1: 2 groups of 16 -> 40, GroupNorm
        (2 * (40 + 32) * 64 + 128, 2 * 128),  # layer 2: (80/2 + all of X) -> 64 per group
        (2 * (64 + 32) * 40 + 80, 2 * 80),
        (2 * (40 + 32) * 16 + 32, 2 * 32),
        (64 * 32 + 32, 0),  # output Linear (d_o + d_h -> d_o)
    ]
    assert sum(p.numel() for p in DExTra(layout).parameters()) == sum(map(sum, expected)) == 25664


def test_parameter_counts_delight_vs_vanilla() -> None:
    counts = {}
    for block in ("delight", "vanilla"):
        config = TransformerConfig(block=block)
        counts[block] = [sum(p.numel() for p in m.parameters()) for m in (Encoder(config), Decoder(config))]
    print(f"parameters (encoder, decoder), 1 block, d_model 64: {counts}")
    assert counts == {"delight": [33456, 41936], "vanilla": [50112, 66880]}
    # DeLighT is deeper but lighter than the vanilla block at the same width
    assert all(d < v for d, v in zip(counts["delight"], counts["vanilla"], strict=True))


def test_bad_block_name_raises() -> None:
    with pytest.raises(ValueError, match="'fancy'"):
        TransformerConfig(block="fancy")
    config = TransformerConfig()
    config.block = "postnorm"
    for stack in (Encoder, Decoder):
        with pytest.raises(ValueError, match="'postnorm'"):
            stack(config)
    with pytest.raises(ValueError, match="n_head"):
        TransformerConfig(block="vanilla", d_model=64, n_head=3)


def test_bad_norm_and_cross_attention_raise() -> None:
    with pytest.raises(ValueError, match="norm 'mid'"):
        TransformerConfig(block="vanilla", norm="mid")
    with pytest.raises(ValueError, match="cross_attention 'sideways'"):
        TransformerConfig(block="vanilla", cross_attention="sideways")
    for option in ({"norm": "post"}, {"cross_attention": "mat"}):
        with pytest.raises(ValueError, match="DeLighT"):
            TransformerConfig(block="delight", **option)
    _, encoder, decoder = make({"block": "vanilla", "cross_attention": "mat"})
    memory = encoder(torch.randn(1, N_AGENTS, 64))
    with pytest.raises(ValueError, match="token_memory"):
        decoder(torch.randn(1, SEQ_LEN, 64), memory)
    with pytest.raises(ValueError, match="token_memory"):
        decoder.init_cache(memory)
    cache = decoder.init_cache(memory, max_len=4, token_memory=memory[:, :2])  # rows for two tokens only
    with torch.no_grad():
        decoder.step(torch.randn(1, 1, 64), cache)
        decoder.step(torch.randn(1, 1, 64), cache)
        with pytest.raises(IndexError, match="2 rows"):
            decoder.step(torch.randn(1, 1, 64), cache)


def test_mat_blocks_by_hand() -> None:
    """One post-LN MAT decoder block written out: LN1(x + SA(x)); LN2(r + CA(q=r, kv=·, causal)); LN3(· + MLP(·))."""
    config, encoder, decoder = make({"block": "vanilla", "norm": "post", "cross_attention": "mat"})
    obs, x = inputs(config)
    with torch.no_grad():
        memory = encoder(obs)
        tm = memory[:, TOKEN_AGENT]
        block = decoder.blocks[0]
        h = decoder.ln_f(x)  # post-LN: the input is normalised, the output is the last block's
        h = block.ln_1(h + block.attn(h))
        h = block.ln_2(tm + block.cross_attn(tm, h, causal=True))
        h = block.ln_3(h + block.mlp(h))
        torch.testing.assert_close(decoder(x, memory, tm), h)
        e = encoder.ln_f(obs)
        e = encoder.blocks[0].ln_1(e + encoder.blocks[0].attn(e))
        torch.testing.assert_close(memory, encoder.blocks[0].ln_3(e + encoder.blocks[0].mlp(e)))


@pytest.mark.parametrize("config_kwargs", CONFIGS)
def test_gradients_reach_every_parameter(config_kwargs: dict) -> None:
    config, encoder, decoder = make(config_kwargs)
    encoder.train(), decoder.train()
    obs, x = inputs(config)
    memory = encoder(obs)
    out = decoder(x, memory, token_memory(decoder, memory))
    (out * torch.randn_like(out)).sum().backward()
    for module in (encoder, decoder):
        for name, param in module.named_parameters():
            assert param.grad is not None, name
            assert torch.isfinite(param.grad).all() and param.grad.abs().sum() > 0, name


def test_dropout_only_in_training_forward() -> None:
    config, encoder, decoder = make({"dropout": 0.5})
    obs, x = inputs(config)
    memory = encoder(obs)
    decoder.train()
    assert not torch.allclose(decoder(x, memory), decoder(x, memory))
    decoder.eval()
    with torch.no_grad():
        full = decoder(x, memory)
        cache = decoder.init_cache(memory)
        torch.testing.assert_close(decoder.step(x[:, :1], cache), full[:, :1], atol=1e-5, rtol=0)


# ----------------------------------------------------------------------------------------------------------------------
# The fast training pass against plain reference computations


def _dextra_reference(unit: DExTra, x: torch.Tensor) -> torch.Tensor:
    """DExTra written out from its definition: per-group loops, ``nn.GroupNorm``, an explicit feature shuffle."""
    d_h = unit.layout.d_hidden
    z = torch.nn.functional.silu(unit.in_norm(unit.in_proj(x)))  # (M, d_h)
    h = z
    for i, (layer, norm) in enumerate(zip(unit.layers, unit.norms, strict=True)):
        g = layer.n_groups
        outs = []
        for k in range(g):
            x_k = h[:, k * (h.shape[1] // g) : (k + 1) * (h.shape[1] // g)]
            if i > 0:
                x_k = torch.cat([x_k, z], dim=1)  # input mixer
            outs.append(x_k @ layer.weight[k] + layer.bias[k])
        h = torch.nn.functional.silu(norm(torch.cat(outs, dim=1)))  # nn.GroupNorm over (M, w)
        if i < len(unit.layers) - 1:
            c = h.shape[1] // g
            shuffled = torch.empty_like(h)
            for k in range(g):
                for j in range(c):
                    shuffled[:, j * g + k] = h[:, k * c + j]
            h = shuffled
    assert h.shape[1] == unit.layout.d_out and z.shape[1] == d_h
    return unit.out_proj(torch.cat([h, z], dim=1))


@pytest.mark.parametrize(
    ("d_model", "depth", "width_mult"), [(64, 4, 2.0), (64, 7, 3.0), (32, 4, 2.0), (128, 8, 2.0), (256, 5, 1.5)]
)
def test_dextra_forward_matches_per_group_reference(d_model: int, depth: int, width_mult: float) -> None:
    torch.manual_seed(0)
    unit = DExTra(dextra_layout(d_model, depth, width_mult))
    for norm in unit.norms:  # non-trivial affine, so a wrong group slice of it shows
        torch.nn.init.normal_(norm.weight, 1.0, 0.5)
        torch.nn.init.normal_(norm.bias, 0.0, 0.5)
    x = torch.randn(2, 5, d_model)
    expected = _dextra_reference(unit, x.reshape(-1, d_model)).view(2, 5, -1)
    torch.testing.assert_close(unit(x), expected, atol=1e-5, rtol=1e-5)
    grads = torch.autograd.grad(unit(x).square().sum(), list(unit.parameters()))
    expected_grads = torch.autograd.grad(expected.square().sum(), list(unit.parameters()))
    for got, want in zip(grads, expected_grads, strict=True):
        torch.testing.assert_close(got, want, atol=1e-4, rtol=1e-4)


def test_group_linear_matches_per_group_loop() -> None:
    torch.manual_seed(0)
    layer = GroupLinear(3, 4, 5)
    x = torch.randn(7, 3, 4)
    expected = torch.stack([x[:, k] @ layer.weight[k] + layer.bias[k] for k in range(3)], dim=1)
    torch.testing.assert_close(layer(x), expected)


@pytest.mark.parametrize("n_head", [1, 4])
def test_causal_attention_matches_sdpa(n_head: int) -> None:
    from sb3_ma2dbt.common.transformer import _causal_attention

    torch.manual_seed(0)
    q, k, v = (torch.randn(3, n_head, 9, 8, requires_grad=True) for _ in range(3))
    expected = torch.nn.functional.scaled_dot_product_attention(q, k, v, is_causal=True)
    got = _causal_attention(q, k, v)
    torch.testing.assert_close(got, expected, atol=1e-6, rtol=1e-5)
    grads = torch.autograd.grad(got.square().sum(), (q, k, v))
    for got_g, want_g in zip(grads, torch.autograd.grad(expected.square().sum(), (q, k, v)), strict=True):
        torch.testing.assert_close(got_g, want_g, atol=1e-5, rtol=1e-5)
