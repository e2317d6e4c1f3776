"""The compiled decision path: same distribution as the torch path, masks, weight refresh, determinism, fallbacks."""

import copy
import ctypes
import pickle
import re

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.utils import FloatSchedule
from torch import nn

from sb3_ma2dbt.common import fast_decode
from sb3_ma2dbt.common.fast_decode import FastDecision, load_library
from envs.native import build
from sb3_ma2dbt.ma2dbt.policies import TeamTransformerPolicy

pytestmark = pytest.mark.skipif(load_library() is None, reason="no C compiler: the compiled path is unavailable")

SMALL = {"d_model": 16, "transformer_kwargs": {"delight_n_min": 2, "delight_n_max": 4}}
VARIANTS = [
    {"block": "delight", "decision_order": "agent"},
    {"block": "delight", "decision_order": "action", "n_blocks": 2},
    {"block": "delight", "d_model": 64, "transformer_kwargs": {}},  # the default DExTra: two groups per layer
    {"block": "vanilla", "decision_order": "agent", "n_head": 2},
    {"block": "vanilla", "decision_order": "action", "n_blocks": 2},
    {"block": "vanilla", "split_actions": False},
    {"block": "delight", "split_actions": False, "n_blocks": 2, "decision_order": "action"},
]
NVEC = (3, 2, 4)


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    """Tiny tensors: one intra-op thread is faster, and spares a busy machine (restored afterwards)."""
    threads = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(threads)


def _policy(n_agents=3, obs_dim=5, seed=0, **kwargs):
    th.manual_seed(seed)
    obs_space = spaces.Box(-1.0, 1.0, (n_agents, obs_dim), dtype=np.float32)
    act_space = spaces.MultiDiscrete(list(NVEC) * n_agents)
    policy = TeamTransformerPolicy(obs_space, act_space, FloatSchedule(1e-3), **{**SMALL, **kwargs})
    policy.set_training_mode(False)
    return policy


def _obs(policy, batch, seed=0):
    generator = np.random.default_rng(seed)
    return th.as_tensor(generator.uniform(-1, 1, (batch, *policy.observation_space.shape)).astype(np.float32))


def _masks(policy, batch, seed=0):
    """Random flat masks that keep at least one option of every sub-action."""
    generator = np.random.default_rng(seed)
    rows = []
    for _ in range(batch):
        row = []
        for m in np.tile(policy.nvec_agent, policy.n_agents):
            mask = generator.random(m) < 0.5
            mask[generator.integers(m)] = True
            row.append(mask)
        rows.append(np.concatenate(row))
    return th.as_tensor(np.stack(rows))


def _sharpen(policy, scale=200.0):
    """Make the action distribution far from uniform (the initial head has gain 0.01 and zero biases)."""
    with th.no_grad():
        policy.action_head.weight.mul_(scale)
        policy.action_head.bias.copy_(th.linspace(-3.0, 3.0, policy.n_options).flip(0)[th.randperm(policy.n_options)])


def test_c_enums_match_the_python_layout():
    source = fast_decode._source()
    for prefix, names in (("H", fast_decode._HEADER), ("B", fast_decode._BLOCK), ("L", fast_decode._LAYER)):
        body = re.search(r"enum\s*\{([^}]*\b" + prefix + r"_SIZE\b[^}]*)\}", source).group(1)
        fields = [w[len(prefix) + 1 :] for w in re.findall(r"\b" + prefix + r"_\w+", body)]
        assert fields == [*names, "SIZE"]


@pytest.mark.parametrize("variant", VARIANTS, ids=lambda v: "-".join(f"{k}={v[k]}" for k in v if k != "transformer_kwargs"))
def test_fast_path_matches_the_torch_path(variant):
    policy = _policy(**variant)
    _sharpen(policy, 50.0)
    obs = _obs(policy, 6)
    for masks in (None, _masks(policy, 6)):
        th.manual_seed(1)
        actions, values, log_prob = policy.sample(obs, action_masks=masks, fast=True)
        assert actions.dtype == th.int64 and actions.shape == (6, policy.action_space.shape[0])
        with th.no_grad():
            values_tf, log_prob_tf, _ = policy.evaluate_actions(obs, actions, masks)
            rep_values = policy.predict_values(obs)
        th.testing.assert_close(log_prob, log_prob_tf, atol=1e-5, rtol=0)
        th.testing.assert_close(values, values_tf, atol=1e-5, rtol=0)
        th.testing.assert_close(values, rep_values, atol=1e-5, rtol=0)
        # deterministic decoding: the same choices and log-probabilities as the torch path
        det_fast = policy.sample(obs, deterministic=True, action_masks=masks, fast=True)
        det_torch = policy.sample(obs, deterministic=True, action_masks=masks, fast=False)
        assert th.equal(det_fast[0], det_torch[0])
        th.testing.assert_close(det_fast[2], det_torch[2], atol=1e-5, rtol=0)
        th.testing.assert_close(det_fast[1], det_torch[1], atol=1e-5, rtol=0)


@pytest.mark.parametrize("n_blocks", [1, 2])
def test_compiled_redecoding_equals_the_cache(n_blocks):
    policy = _policy(n_blocks=n_blocks)
    _sharpen(policy, 20.0)
    obs, masks = _obs(policy, 4), _masks(policy, 4)
    th.manual_seed(2)
    cached = policy._fast_decision(policy, obs, False, masks)
    th.manual_seed(2)
    redecoded = policy._fast_decision(policy, obs, False, masks, redecode=True)
    for a, b in zip(cached, redecoded):
        assert th.equal(a, b)  # the same operations on the same inputs: bit-identical


def _valid(policy, actions, masks):
    offsets = np.concatenate([[0], np.cumsum(np.tile(policy.nvec_agent, policy.n_agents))[:-1]])
    return masks.numpy()[np.arange(len(actions))[:, None], offsets + actions.numpy()].all()


@pytest.mark.parametrize("split", [True, False])
def test_masks_are_respected(split):
    policy = _policy(split_actions=split)
    _sharpen(policy)  # masked options would be the likely ones if masks were ignored
    obs = _obs(policy, 64)
    masks = _masks(policy, 64, seed=3)
    for deterministic in (False, True):
        actions, _, log_prob = policy.sample(obs, deterministic=deterministic, action_masks=masks, fast=True)
        assert _valid(policy, actions, masks)
        assert (log_prob > -1e3).all()
    only = th.ones_like(masks)
    only[:, :3] = th.tensor([False, False, True])  # agent 0, sub-action 0: only option 2
    actions, _, log_prob = policy.sample(obs, action_masks=only, fast=True)
    assert (actions[:, 0] == 2).all()
    if split:  # token 0 is agent 0's first sub-action in both orders: a single valid option has probability 1
        th.testing.assert_close(log_prob[:, 0], th.zeros(64), atol=1e-6, rtol=0)


@pytest.mark.parametrize("split", [True, False])
def test_sampling_frequencies_follow_the_policy(split):
    policy = _policy(split_actions=split)
    _sharpen(policy, 100.0)
    obs = _obs(policy, 1).expand(4000, -1, -1).contiguous()
    th.manual_seed(0)
    actions, _, _ = policy.sample(obs, fast=True)
    tokens = policy.actions_to_tokens(actions)[:, 0]  # token 0 depends on the observation only
    m = int(policy.type_sizes[policy.tok_type[0]])
    probe_tokens = th.zeros(m, policy.n_tokens, dtype=th.long)
    probe_tokens[:, 0] = th.arange(m)  # every option of token 0
    probe = policy.tokens_to_actions(probe_tokens)
    with th.no_grad():
        _, log_prob, _ = policy.evaluate_actions(obs[:m], probe)
    p = log_prob[:, 0].exp().numpy()
    assert abs(p.sum() - 1) < 1e-5 and p.max() > 1.5 / m  # a far-from-uniform distribution
    freq = np.bincount(tokens.numpy(), minlength=m) / len(tokens)
    sigma = np.sqrt(p * (1 - p) / len(tokens))
    assert (np.abs(freq - p) <= 4.5 * sigma + 1e-3).all(), (freq, p)


def test_same_seed_same_actions():
    policy = _policy()
    obs = _obs(policy, 4)
    draws = []
    for seed in (5, 5, 6):
        th.manual_seed(seed)
        draws.append(policy.sample(obs, fast=True))
    assert th.equal(draws[0][0], draws[1][0]) and th.equal(draws[0][2], draws[1][2])
    assert not th.equal(draws[0][0], draws[2][0])


def _check_matches_torch(policy, obs):
    th.manual_seed(0)
    actions, values, log_prob = policy.sample(obs, fast=True)
    with th.no_grad():
        values_tf, log_prob_tf, _ = policy.evaluate_actions(obs, actions)
    th.testing.assert_close(log_prob, log_prob_tf, atol=1e-5, rtol=0)
    th.testing.assert_close(values, values_tf, atol=1e-5, rtol=0)
    det = policy.sample(obs, deterministic=True, fast=True)
    assert th.equal(det[0], policy.sample(obs, deterministic=True, fast=False)[0])
    return log_prob, det[2]


def test_refresh_after_optimizer_step():
    policy = _policy()
    _sharpen(policy, 20.0)
    obs = _obs(policy, 8)
    _, det_before = _check_matches_torch(policy, obs)
    actions, _, _ = policy.sample(obs, fast=True)
    for _ in range(3):  # raise the log-probabilities of the sampled actions
        policy.optimizer.zero_grad()
        _, log_prob, _ = policy.evaluate_actions(obs, actions)
        (-log_prob.sum()).backward()
        policy.optimizer.step()
    # a stale snapshot would score with the old weights: off by far more than 1e-5 after three Adam steps
    _, det_after = _check_matches_torch(policy, obs)
    assert (det_after - det_before).abs().max() > 1e-3


def test_refresh_after_load_state_dict_and_parameter_replacement():
    policy, other = _policy(seed=0), _policy(seed=1)
    _sharpen(other, 30.0)
    obs = _obs(policy, 8)
    first = _check_matches_torch(policy, obs)
    policy.load_state_dict(other.state_dict())
    second = _check_matches_torch(policy, obs)
    assert not th.allclose(first[1], second[1])
    th.testing.assert_close(second[1], other.sample(obs, deterministic=True, fast=False)[2], atol=1e-5, rtol=0)
    with th.no_grad():  # in-place update of a parameter (a constant shift would vanish after the LayerNorm)
        weight = policy.decoder.blocks[0].mlp.c_fc.weight
        weight.add_(th.randn_like(weight))
    third = _check_matches_torch(policy, obs)
    assert not th.allclose(second[1], third[1])
    policy.token_pos_embed.data = th.randn_like(policy.token_pos_embed)  # new storage behind the same parameter
    fourth = _check_matches_torch(policy, obs)
    assert not th.allclose(third[1], fourth[1])
    policy.action_head = nn.Linear(policy.d_model, policy.n_options)  # a replaced submodule
    fifth = _check_matches_torch(policy, obs)
    assert not th.allclose(fourth[1], fifth[1])
    with th.no_grad():  # the documented blind spot: in place through .data, then invalidate
        policy.action_head.weight.data.mul_(3.0)
    policy.invalidate_fast_decode()
    sixth = _check_matches_torch(policy, obs)
    assert not th.allclose(fifth[1], sixth[1])


def test_default_hooks_predict_and_fallbacks(monkeypatch):
    policy = _policy()
    obs = _obs(policy, 3)
    calls = []
    original = FastDecision.decide

    def spy(self, *args, **kwargs):
        out = original(self, *args, **kwargs)
        calls.append(out is not None)
        return out

    monkeypatch.setattr(FastDecision, "decide", spy)
    policy.sample(obs)
    policy.predict(obs[0].numpy())
    policy(obs)
    assert calls == [True, True, True]
    policy.sample(obs, fast=False)
    policy.sample(obs, use_cache=False)
    assert len(calls) == 3
    policy.fast_decode = False
    policy.sample(obs)
    assert len(calls) == 3
    # active dropout: the torch path
    dropped = _policy(dropout=0.1)
    dropped.set_training_mode(True)
    dropped.sample(obs)
    assert len(calls) == 3
    # no compiled library: the torch path, with the same results as fast=False
    monkeypatch.setattr(fast_decode, "load_library", lambda: None)
    th.manual_seed(0)
    a = _policy().sample(obs, deterministic=True)
    assert calls[-1] is False
    assert th.equal(a[0], _policy().sample(obs, deterministic=True, fast=False)[0])


@pytest.mark.parametrize("mat_option", [{"norm": "post"}, {"cross_attention": "mat"}])
@pytest.mark.parametrize("split", [True, False])
def test_mat_blocks_fall_back_to_torch(mat_option, split):
    """The C code has pre-norm blocks with standard cross-attention only: MAT's options decline, never mis-decode."""
    policy = _policy(block="vanilla", split_actions=split, transformer_kwargs=mat_option)
    obs = _obs(policy, 4)
    assert FastDecision().decide(policy, obs, True, None) is None
    _sharpen(policy)
    for masks in (None, _masks(policy, 4)):
        fast = policy.sample(obs, deterministic=True, action_masks=masks)  # fast_decode on: falls back
        torch_path = policy.sample(obs, deterministic=True, action_masks=masks, fast=False)
        redecoded = policy.sample(obs, deterministic=True, action_masks=masks, use_cache=False)
        for a, b, c in zip(fast, torch_path, redecoded, strict=True):
            assert th.equal(a, b)
            th.testing.assert_close(c, a, atol=1e-5, rtol=0)


def test_one_snapshot_object_never_mixes_policies():
    first, second = _policy(seed=0), _policy(seed=1)
    obs = _obs(first, 3)
    shared = FastDecision()
    for policy in (first, second, first):
        got = shared(policy, obs, True, None)
        expected = policy.sample(obs, deterministic=True, fast=False)
        assert th.equal(got[0], expected[0])
        th.testing.assert_close(got[2], expected[2], atol=1e-5, rtol=0)


def test_constructor_parameter_and_copies():
    policy = _policy(fast_decode=False)
    assert policy._get_constructor_parameters()["fast_decode"] is False
    policy = _policy()
    obs = _obs(policy, 2)
    expected = policy.sample(obs, deterministic=True, fast=True)
    for clone in (copy.deepcopy(policy), pickle.loads(pickle.dumps(policy))):
        got = clone.sample(obs, deterministic=True, fast=True)
        assert th.equal(got[0], expected[0])
        th.testing.assert_close(got[2], expected[2], atol=1e-6, rtol=0)


def _dead_agent_inputs(policy, batch, seed=0):
    """Observations and random masks where agent 1 of every other team is dead: zero observation, and only option 0
    of each of its sub-actions (the team view's convention)."""
    obs, masks = _obs(policy, batch, seed), _masks(policy, batch, seed)
    width = int(sum(policy.nvec_agent))
    alive_row = th.zeros(width, dtype=th.bool)
    alive_row[np.concatenate([[0], np.cumsum(policy.nvec_agent)[:-1]])] = True
    obs[::2, 1] = 0.0
    masks[::2, width : 2 * width] = alive_row
    return obs, masks


BATCHED_VARIANTS = [VARIANTS[0], VARIANTS[1], VARIANTS[2], VARIANTS[3], VARIANTS[5]]


@pytest.mark.parametrize("batch", [1, 3, 16])
@pytest.mark.parametrize(
    "variant", BATCHED_VARIANTS, ids=lambda v: "-".join(f"{k}={v[k]}" for k in v if k != "transformer_kwargs")
)
def test_batched_decisions_equal_one_team_at_a_time(variant, batch):
    """Teams decoded together (the default block, blocks of 2 and 5: full 4-row tiles and leftover rows) give the bits
    of one team at a time, with and without masks and dead agents, sampled and deterministic."""
    policy = _policy(**variant)
    _sharpen(policy, 50.0)
    obs, dead_masks = _dead_agent_inputs(policy, batch, seed=batch)
    for masks in (None, _masks(policy, batch, seed=batch + 1), dead_masks):
        for deterministic in (False, True):
            outs = []
            for team_block in (None, 1, 2, 5):
                th.manual_seed(3)
                outs.append(policy._fast_decision(policy, obs, deterministic, masks, team_block=team_block))
            for other in outs[1:]:
                for a, b in zip(outs[0], other, strict=True):
                    assert th.equal(a, b)
        # each team decided on its own (deterministic: no noise to share) is its row of the batch
        together = policy._fast_decision(policy, obs, True, masks)
        for i in range(batch):
            alone = policy._fast_decision(policy, obs[i : i + 1], True, None if masks is None else masks[i : i + 1])
            for a, b in zip(together, alone, strict=True):
                assert th.equal(a[i : i + 1], b)


@pytest.mark.parametrize("batch", [1, 3, 16])
@pytest.mark.parametrize(
    "variant", BATCHED_VARIANTS, ids=lambda v: "-".join(f"{k}={v[k]}" for k in v if k != "transformer_kwargs")
)
def test_batched_decisions_match_the_torch_path(variant, batch):
    """Against an independent computation: the torch path's teacher-forced scores and its deterministic decoding."""
    policy = _policy(**variant)
    _sharpen(policy, 50.0)
    obs, masks = _dead_agent_inputs(policy, batch, seed=batch)
    th.manual_seed(4)
    actions, values, log_prob = policy.sample(obs, action_masks=masks, fast=True)
    assert _valid(policy, actions, masks)
    with th.no_grad():
        values_tf, log_prob_tf, _ = policy.evaluate_actions(obs, actions, masks)
    th.testing.assert_close(log_prob, log_prob_tf, atol=1e-5, rtol=0)
    th.testing.assert_close(values, values_tf, atol=1e-5, rtol=0)
    det_fast = policy.sample(obs, deterministic=True, action_masks=masks, fast=True)
    det_torch = policy.sample(obs, deterministic=True, action_masks=masks, fast=False)
    assert th.equal(det_fast[0], det_torch[0])
    th.testing.assert_close(det_fast[2], det_torch[2], atol=1e-5, rtol=0)
    # a dead agent takes option 0 of every sub-action, with probability 1
    n_sub = len(policy.nvec_agent)
    assert (actions.view(batch, policy.n_agents, n_sub)[::2, 1] == 0).all()
    assert (log_prob[::2][:, policy.tok_agent == 1] == 0).all()


def test_rectangles_cover_the_nonzero_blocks():
    block = th.block_diag(th.randn(3, 4), th.randn(2, 5))[th.tensor([0, 3, 1, 4, 2])]  # rows shuffled
    rects = np.array(fast_decode._rectangles(block)).reshape(-1, 4)
    covered = np.zeros(block.shape, dtype=int)
    for r0, r1, c0, c1 in rects:
        covered[r0:r1, c0:c1] += 1
    assert covered.max() == 1 and ((block != 0).numpy() <= covered).all() and covered.sum() == (block != 0).sum()
    for c in range(block.shape[1]):  # a column's rectangles in increasing row order: the order its sum is taken in
        starts = [r0 for r0, _, c0, c1 in rects if c0 <= c < c1]
        assert starts == sorted(starts)
    scattered = th.randn(40, 40) * (th.rand(40, 40) > 0.5)
    assert fast_decode._rectangles(scattered) == [0, 40, 0, 40]  # beyond the limit: one dense rectangle


def test_plain_c_build_gives_the_same_bits(tmp_path, monkeypatch):
    """Compilers without generic vectors get plain loops of the same arithmetic (``-DMA2DBT_PLAIN_C``): same bits."""
    flags = [*fast_decode._FLAGS, "-DMA2DBT_PLAIN_C", "-Wextra", "-Werror"]
    plain = ctypes.CDLL(str(build(fast_decode._source(), "ma2dbt_decide_plain", tmp_path, flags)))
    plain.ma2dbt_decide.restype = ctypes.c_int
    plain.ma2dbt_decide.argtypes = load_library().ma2dbt_decide.argtypes
    for variant in (VARIANTS[0], VARIANTS[3]):
        policy = _policy(**variant)
        _sharpen(policy, 50.0)
        obs, masks = _dead_agent_inputs(policy, 9)
        th.manual_seed(0)
        expected = policy._fast_decision(policy, obs, False, masks)
        with monkeypatch.context() as patch:
            patch.setattr(fast_decode, "load_library", lambda: plain)
            th.manual_seed(0)
            got = FastDecision()(policy, obs, False, masks)
        for a, b in zip(expected, got, strict=True):
            assert th.equal(a, b)
