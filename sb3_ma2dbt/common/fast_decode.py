"""A compiled inference path for :meth:`TeamTransformerPolicy.sample`: one C call per joint decision.

Why. At rollout sizes (batch 1–16, width 64) eager PyTorch pays a fixed overhead on every small op, and a joint
decision of 36 DeLighT tokens is ~36 × 50 ops plus an encoder of ~100 ops; ``torch.jit.script``, ``torch.compile``
and numpy did not remove that overhead, C did, by an order of magnitude (the options measured side by side:
``docs/performance.md``; today's times: ``docs/results/decision_time.md``). So the whole decision —
observation embedding, encoder, value head, incremental decoder with its key/value cache, output heads, action
masks and sampling — is one small C function (``fast_decode.c``, shipped beside this module), compiled once with
the system C compiler (``$CC``, else ``cc``) by :func:`envs.native.build` into a cache folder
(``$SB3_MA2DBT_CACHE``, else ``$XDG_CACHE_HOME/sb3_ma2dbt`` or ``~/.cache/sb3_ma2dbt``, else the temporary folder;
C99 with ``_FLAGS``, no torch headers, no machine-specific flags) and called through ``ctypes``.
Without a working compiler, :func:`load_library` returns None, a warning is issued once and the policy keeps using
the torch path.

Batched. The teams of a batch advance together, ``_TEAM_BLOCK`` at a time, token by token: every linear layer is one
matrix-matrix product whose rows are the block's teams (the decoder) or its teams × agents (the encoder), in register
tiles of 4 rows × 8 columns (GCC's and clang's generic vectors, on any target, each input broadcast once per pass;
plain loops elsewhere, or with ``-DMA2DBT_PLAIN_C``); everything else runs row by row on contiguous features, written
so that the compiler vectorises it (``-fno-trapping-math`` lets it if-convert the clamps of the exponential).
DExTra's group linear layers fold into block-diagonal matrices; their all-zero blocks are skipped
(:func:`_rectangles`). Every output element adds its products in input order whatever the tile it falls in
(``-ffp-contract=off``: no fused multiply-adds), so a team's results do not depend on the teams decoded beside it:
``team_block=1`` (one team at a time, matrix-vector products) gives the same bits. The source is ``-Wall -Wextra``
clean (a test builds it with ``-Werror``).

The maths is that of the torch path (same folded rewrites as ``Decoder.step``, tests check 1e-5 against
``evaluate_actions``), with three implementation choices:

- sampling by inverse CDF: token t takes the first option whose cumulative probability (in double) exceeds U_t·Z,
  an exact draw from its (masked) distribution; masked options have probability exactly 0 and are never taken. The
  uniforms U (float64, one per token) of a whole decision are drawn from torch's global generator in one
  ``torch.rand`` call, so the same ``torch.manual_seed`` gives the same actions (different draws from the torch
  path's ``torch.multinomial``, same distribution);
- masked options get logit −1e8 as in the torch path; deterministic decoding takes the first most likely option;
- the exponentials of swish and of the attention softmax are a vectorisable polynomial (Cephes' ``expf``, within
  ~2 ulp), normalisation statistics are float sums in eight lanes; the sampling softmax is in double (``exp``).

Weights. :class:`FastDecision` snapshots (folds and packs) the parameters into one float32 buffer and repacks before
a decision whenever any parameter changed: it compares every parameter's storage address and ``_version`` counter,
which in-place updates bump (optimizer steps, ``load_state_dict``, ``p.copy_``, ``p.add_``, ``nn.init``), and
assigning ``p.data = ...`` changes the address. The one change it cannot see is an in-place write through ``p.data``
(``p.data.copy_(...)``: ``.data`` is an alias with its own version counter, by PyTorch's design); after such a write
call :meth:`FastDecision.invalidate` (``policy.invalidate_fast_decode()``), or pass ``fast=False``.

Layout of the packed network (written by :class:`_Packer`, read by the C code): ``W`` is one float32 array; ``M`` is
an int32 array whose first ``len(_HEADER)`` entries are the header fields named in ``_HEADER`` (sizes, and offsets
into ``W`` of every parameter), followed by the token table (per token: agent, first head row, option count), the
block table (offset in ``M`` of each block descriptor, encoder blocks then decoder blocks), the block descriptors
(fields ``_BLOCK``), the DExTra layer descriptors (fields ``_LAYER``) and the rectangle lists (``r0, r1, c0, c1``
per rectangle, see :func:`_rectangles`). Matrices are stored row-major with inputs as rows (``x @ W``); a norm is
stored as ``[eps, weight, bias]``.
"""

from __future__ import annotations

import ctypes
import operator
import os
import pathlib
import subprocess
import tempfile
import warnings
import weakref
from typing import TYPE_CHECKING

import numpy as np
import torch as th
import torch.nn.functional as F
from torch import nn

from envs.native import build as _build_source
from envs.native import cache_dir as _cache_dir
from envs.native import compiler as _compiler  # noqa: F401 - kept under its old name
from envs.native import source as _read_source
from sb3_ma2dbt.common.transformer import Block

if TYPE_CHECKING:
    from sb3_ma2dbt.ma2dbt.policies import TeamTransformerPolicy

__all__ = ["FastDecision", "load_library"]

# field names of the C enums, in order (tests check that they match the C source)
_HEADER = (
    "D N OBS L MMAX NENC NDEC START OBS_LN OBS_W OBS_B AGENT ENC_LNF VAL_W1 VAL_B1 VAL_W2 VAL_B2 "
    "OPT_EMB TOK_POS REP_W REP_B DEC_LNF HEAD_W HEAD_B NOPT TOK_TABLE BLOCK_TABLE MAXW LOCAL"
).split()
_BLOCK = (
    "TYPE NH HS HID ACT LN1 LN2 LN3 QKV_W QKV_B CQ_W CQ_B CKV_W CKV_B CO_W CO_B FC_W FC_B PR_W PR_B "
    "DH IN_W IN_B IN_NORM Z_W Z_B S DEPTH OUT_W DO LAYERS Z_NRECT Z_RECTS"
).split()
_LAYER = "WIDTH GROUPS NORM W PART NRECT RECTS".split()

_VERSION = operator.attrgetter("_version")
_LIBRARY: ctypes.CDLL | None = None
_LOAD_TRIED = False


_TEAM_BLOCK = 32  # teams decoded together: their rows of every matrix product, and their caches, stay in L2
_FLAGS = ["-O3", "-std=c99", "-ffp-contract=off", "-fno-trapping-math", "-Wall", "-fPIC", "-shared"]


def _source() -> str:
    """The C source compiled: ``fast_decode.c``, shipped beside this module."""
    return _read_source(__package__, "fast_decode.c")


def _build(directory: pathlib.Path) -> pathlib.Path:
    """Compile :func:`_source` into ``directory`` (once per source, compiler and flags) and return the library's path."""
    return _build_source(_source(), "ma2dbt_decide", directory, _FLAGS)


def load_library() -> ctypes.CDLL | None:
    """The compiled decision function, built on first use; None (with one warning) when it cannot be built.

    :return: the loaded library, or None
    """
    global _LIBRARY, _LOAD_TRIED
    if _LOAD_TRIED:
        return _LIBRARY
    _LOAD_TRIED = True
    errors = []
    user = os.getuid() if hasattr(os, "getuid") else 0
    for directory in (_cache_dir(), pathlib.Path(tempfile.gettempdir()) / f"sb3_ma2dbt-{user}"):
        try:
            lib = ctypes.CDLL(str(_build(directory)))
        except (OSError, RuntimeError, subprocess.SubprocessError) as error:
            errors.append(f"{directory}: {error}")
            continue
        fn = lib.ma2dbt_decide
        fn.restype = ctypes.c_int
        fn.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int] + [ctypes.c_void_p] * 6 + [ctypes.c_int] * 2
        _LIBRARY = lib
        return lib
    warnings.warn(
        "sb3_ma2dbt: the compiled decision path could not be built, so the policy uses the (slower) torch path. "
        + "; ".join(errors),
        RuntimeWarning,
        stacklevel=2,
    )
    return None


class _Packer:
    """Collects float32 arrays into one buffer, returning each one's offset."""

    def __init__(self) -> None:
        self.parts: list[np.ndarray] = []
        self.size = 0

    def add(self, tensor: th.Tensor | np.ndarray) -> int:
        array = tensor.detach().cpu().numpy() if isinstance(tensor, th.Tensor) else np.asarray(tensor)
        array = np.ascontiguousarray(array, dtype=np.float32).reshape(-1)
        offset = self.size
        self.parts.append(array)
        self.size += array.size
        return offset

    def norm(self, module: nn.LayerNorm | nn.GroupNorm) -> int:
        if module.weight is None or module.bias is None:
            raise ValueError("the compiled path needs norms with affine parameters")
        return self.add(th.cat([module.weight.new_tensor([module.eps]), module.weight, module.bias]))

    def buffer(self) -> np.ndarray:
        return np.concatenate(self.parts) if self.parts else np.zeros(0, dtype=np.float32)


def _is_gelu(module: nn.Module, approximate: str) -> bool:
    return isinstance(module, nn.GELU) and module.approximate == approximate


_STRUCTURE = [0]  # bumped whenever any module registers a parameter or a submodule (attribute assignment included)
_HOOKS: list = []


def _structure_changed(*_args: object) -> None:
    _STRUCTURE[0] += 1


def _install_hooks() -> None:
    if not _HOOKS:
        _HOOKS.append(nn.modules.module.register_module_parameter_registration_hook(_structure_changed))
        _HOOKS.append(nn.modules.module.register_module_module_registration_hook(_structure_changed))


class FastDecision:
    """The compiled joint decision of one :class:`~sb3_ma2dbt.ma2dbt.policies.TeamTransformerPolicy`.

    Holds only numpy arrays and the policy's parameter list (no library handle), so the policy stays picklable and
    deep-copyable; the policy is passed to every call. See the module docstring for when the snapshot is refreshed.
    Listing a module's parameters costs about as much as a decision (``docs/performance.md``), so the list is kept
    and listed again only when some module registered a parameter or a submodule since (torch's global
    registration hooks); what a decision pays is comparing the kept parameters' addresses and versions.
    """

    def __init__(self) -> None:
        _install_hooks()
        self._owner: weakref.ref | None = None  # the policy the kept parameter list belongs to
        self._structure = -1
        self._params: list[nn.Parameter] = []
        self._key: list[int] | None = None
        self._supported = False
        self._weights: np.ndarray | None = None
        self._meta: np.ndarray | None = None
        self._tables: dict[str, np.ndarray] = {}
        self._pointers = (0, 0)

    def __getstate__(self) -> dict:
        return {"snapshot": None}  # a copy repacks from its own parameters

    def __setstate__(self, state: dict) -> None:
        self.__init__()  # type: ignore[misc]

    def invalidate(self) -> None:
        """Forget the snapshot: the next decision repacks the parameters."""
        self._key = None

    def _parameters_key(self, policy: TeamTransformerPolicy) -> list[int]:
        if self._structure != _STRUCTURE[0] or self._owner is None or self._owner() is not policy:
            self._params = list(policy.parameters())
            self._owner = weakref.ref(policy)
            self._structure = _STRUCTURE[0]
            self._key = None
        return [*map(_VERSION, self._params), *map(th.Tensor.data_ptr, self._params)]

    def refresh(self, policy: TeamTransformerPolicy) -> bool:
        """Repack the parameters if any changed since the last snapshot (or there is none).

        :param policy: the policy
        :return: whether the compiled path can run this policy (CPU float32 parameters of the supported layers)
        """
        key = self._parameters_key(policy)
        if key != self._key:
            self._supported = all(p.device.type == "cpu" and p.dtype == th.float32 for p in self._params)
            self._weights = self._meta = None
            if self._supported:
                try:
                    with th.no_grad():
                        self._weights, self._meta = _pack(policy)
                except ValueError:  # a layer the C code does not implement (e.g. a replaced activation)
                    self._supported = False
            if self._supported:
                assert self._weights is not None and self._meta is not None
                self._pointers = (self._weights.ctypes.data, self._meta.ctypes.data)
                self._tables = {
                    "tok_env_index": policy.tok_env_index.cpu().numpy(),
                    "digits": policy.digits.cpu().numpy(),
                }
            self._key = key
        return self._supported

    def __call__(
        self,
        policy: TeamTransformerPolicy,
        obs: th.Tensor,
        deterministic: bool,
        action_masks: th.Tensor | None,
        redecode: bool = False,
        team_block: int | None = None,
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        """:meth:`decide`, raising ``RuntimeError`` where the compiled path cannot run."""
        out = self.decide(policy, obs, deterministic, action_masks, redecode, team_block)
        if out is None:
            raise RuntimeError("the compiled decision path is not available for this policy")
        return out

    def decide(
        self,
        policy: TeamTransformerPolicy,
        obs: th.Tensor,
        deterministic: bool,
        action_masks: th.Tensor | None,
        redecode: bool = False,
        team_block: int | None = None,
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor] | None:
        """One joint decision per observation, like ``policy.sample(obs, deterministic, action_masks)``.

        :param policy: the policy (its parameters are repacked first if they changed)
        :param obs: ``(B, n, obs_dim)`` on the CPU
        :param deterministic: each token's most likely option instead of sampling
        :param action_masks: ``(B, n * sum(nvec_agent))`` or None
        :param redecode: re-run the decoder over the whole prefix for every token instead of using the key/value
            cache (the same results, slower: for benchmarks)
        :param team_block: how many teams advance together through the decision (default ``_TEAM_BLOCK``; 1: one
            team at a time, with matrix-vector products; the results are the same, bit for bit)
        :return: flat env actions ``(B, n * d)`` (int64), values ``(B, n)``, per-token log_prob ``(B, L)``; None
            where the compiled path cannot run (no C compiler, parameters not CPU float32, an unsupported layer, MAT's
            ``norm="post"`` or ``cross_attention="mat"``: the caller falls back to torch)
        """
        lib = load_library()
        if lib is None or obs.device.type != "cpu" or not self.refresh(policy):
            return None
        batch, n_tokens = obs.shape[0], policy.n_tokens
        obs_np = np.ascontiguousarray(obs.detach().numpy(), dtype=np.float32)
        valid_ptr = uniform_ptr = None
        if action_masks is not None:
            valid = np.ascontiguousarray(policy.token_masks(action_masks, batch).numpy()).view(np.uint8)
            valid_ptr = valid.ctypes.data
        if not deterministic:
            uniform = th.rand(batch, n_tokens, dtype=th.float64).numpy()  # the decision's noise: one uniform per token
            uniform_ptr = uniform.ctypes.data
        values = np.empty((batch, policy.n_agents), dtype=np.float32)
        choices = np.empty((batch, n_tokens), dtype=np.int64)
        log_prob = np.empty((batch, n_tokens), dtype=np.float32)
        status = lib.ma2dbt_decide(
            *self._pointers,
            batch,
            obs_np.ctypes.data,
            valid_ptr,
            uniform_ptr,
            values.ctypes.data,
            choices.ctypes.data,
            log_prob.ctypes.data,
            int(redecode),
            _TEAM_BLOCK if team_block is None else int(team_block),
        )
        if status != 0:
            raise MemoryError("the compiled decision path ran out of memory")
        if policy.split_actions:
            actions = np.empty_like(choices)
            actions[:, self._tables["tok_env_index"]] = choices
        else:
            actions = self._tables["digits"][choices].reshape(batch, -1)
        return th.from_numpy(actions), th.from_numpy(values), th.from_numpy(log_prob)


def _rectangles(weight: th.Tensor, limit: int = 64) -> list[int]:
    """The blocks of a folded matrix that are not all zero, as rectangles ``r0, r1, c0, c1`` (flat).

    DExTra's group linear layers fold into block-diagonal matrices (rows permuted by the feature shuffle): about half
    of their products are exact zeros, which the C code skips. Runs of columns with the same zero pattern, then runs
    of nonzero rows in each, in increasing order (the order the products of a column are added in). Beyond ``limit``
    rectangles (scattered zeros) the whole matrix is one rectangle.

    :param weight: ``(n_in, n_out)``
    :param limit: most rectangles
    :return: ``4 * k`` ints
    """
    nonzero = (weight != 0).cpu().numpy()
    n_in, n_out = nonzero.shape
    starts = np.flatnonzero(np.r_[True, (nonzero[:, 1:] != nonzero[:, :-1]).any(axis=0)])
    rects: list[int] = []
    for c0, c1 in zip(starts, [*starts[1:], n_out]):
        edges = np.diff(np.r_[0, nonzero[:, c0].astype(np.int8), 0])
        for r0, r1 in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)):
            rects += [int(r0), int(r1), int(c0), int(c1)]
    return rects if len(rects) <= 4 * limit else [0, n_in, 0, n_out]


def _block_descriptor(block: Block, packer: _Packer, layers: list[list[int]], rects: list[int], d: int) -> list[int]:
    """Fold and pack one block; DExTra layer descriptors are appended to ``layers``, their rectangles to ``rects``."""
    attn = block.attn
    nh, hs = attn.n_head, attn.d_attn // attn.n_head
    desc = dict.fromkeys(_BLOCK, 0)
    desc.update(TYPE=0 if block.dextra is None else 1, NH=nh, HS=hs, HID=block.mlp.c_fc.out_features)
    if block.mlp.act is F.silu:
        desc["ACT"] = 0
    elif getattr(block.mlp.act, "__name__", "") == "gelu_tanh":
        desc["ACT"] = 1
    else:
        raise ValueError(f"the compiled path has no FFN activation {block.mlp.act!r}")
    desc.update(LN1=packer.norm(block.ln_1), LN3=packer.norm(block.ln_3))
    desc.update(FC_W=packer.add(block.mlp.c_fc.weight.t()), FC_B=packer.add(block.mlp.c_fc.bias))
    desc.update(PR_W=packer.add(block.mlp.c_proj.weight.t()), PR_B=packer.add(block.mlp.c_proj.bias))
    if block.cross_attn is not None:
        cross, scale = block.cross_attn, hs**-0.5
        desc["LN2"] = packer.norm(block.ln_2)
        desc.update(CQ_W=packer.add(cross.q_proj.weight.t() * scale), CQ_B=packer.add(cross.q_proj.bias * scale))
        desc.update(CKV_W=packer.add(cross.kv_proj.weight.t()), CKV_B=packer.add(cross.kv_proj.bias))
        desc.update(CO_W=packer.add(cross.c_proj.weight.t()), CO_B=packer.add(cross.c_proj.bias))
    weight, bias = attn.step_projection()  # (F, d_in): per head [q / sqrt(hs), k, v W_o^T + b_o / nh]
    if block.dextra is None:
        desc.update(QKV_W=packer.add(weight.t()), QKV_B=packer.add(bias))
        return [desc[name] for name in _BLOCK]
    dextra = block.dextra
    sw = dextra.step_weights(weight, bias)
    layout = dextra.layout
    desc.update(DH=layout.d_hidden, DO=layout.d_out, S=int(sw.z_weight.shape[1]), DEPTH=layout.depth, LAYERS=len(layers))
    desc.update(IN_W=packer.add(sw.in_weight), IN_B=packer.add(dextra.in_proj.bias), IN_NORM=packer.norm(dextra.in_norm))
    desc.update(Z_W=packer.add(sw.z_weight), Z_B=packer.add(sw.z_bias), OUT_W=packer.add(sw.out_weight))
    z_rects = _rectangles(sw.z_weight)
    desc.update(Z_NRECT=len(z_rects) // 4, Z_RECTS=len(rects))
    rects += z_rects
    part = 0
    for i, (norm, width) in enumerate(zip(dextra.norms, layout.widths)):
        layer = dict.fromkeys(_LAYER, 0)
        layer.update(WIDTH=width, GROUPS=norm.num_groups, NORM=packer.norm(norm), PART=part)
        if i > 0:
            layer["W"] = packer.add(sw.layer_weights[i - 1])
            layer_rects = _rectangles(sw.layer_weights[i - 1])
            layer.update(NRECT=len(layer_rects) // 4, RECTS=len(rects))
            rects += layer_rects
        layers.append([layer[name] for name in _LAYER])
        part += width
    return [desc[name] for name in _BLOCK]


def _pack(policy: TeamTransformerPolicy) -> tuple[np.ndarray, np.ndarray]:
    """Fold and pack a policy's parameters into the float buffer and int table the C code reads."""
    cfg = policy.decoder.config
    if cfg.norm != "pre" or cfg.cross_attention != "standard" or policy.encoder.config.norm != "pre":
        # the C code implements pre-norm blocks with standard cross-attention only: MAT's options use torch
        raise ValueError(f"the compiled path has no norm={cfg.norm!r} / cross_attention={cfg.cross_attention!r}")
    ln, lin, act = policy.obs_embed
    v1, v_act, v2 = policy.value_head
    if not (isinstance(ln, nn.LayerNorm) and isinstance(lin, nn.Linear) and _is_gelu(act, "none") and _is_gelu(v_act, "none")):
        raise ValueError("the compiled path expects obs_embed = LayerNorm, Linear, GELU and value_head = Linear, GELU, Linear")
    p = _Packer()
    d, n, n_tokens = policy.d_model, policy.n_agents, policy.n_tokens
    head = dict.fromkeys(_HEADER, 0)
    head.update(D=d, N=n, OBS=policy.obs_dim, L=n_tokens, MMAX=policy.m_max, START=policy.start_index)
    head.update(NENC=len(policy.encoder.blocks), NDEC=len(policy.decoder.blocks), NOPT=policy.n_options)
    head["LOCAL"] = int(not policy.team_attention)  # attention within each agent's tokens
    head.update(OBS_LN=p.norm(ln), OBS_W=p.add(lin.weight.t()), OBS_B=p.add(lin.bias), AGENT=p.add(policy.agent_embed))
    head.update(ENC_LNF=p.norm(policy.encoder.ln_f), DEC_LNF=p.norm(policy.decoder.ln_f))
    head.update(VAL_W1=p.add(v1.weight.t()), VAL_B1=p.add(v1.bias), VAL_W2=p.add(v2.weight.t()), VAL_B2=p.add(v2.bias))
    option_embed = policy.option_embed.weight
    if not policy.autoregressive:  # every row the start token's: no input depends on a choice
        option_embed = option_embed[policy.start_index].expand_as(option_embed)
    head.update(OPT_EMB=p.add(option_embed), TOK_POS=p.add(policy.token_pos_embed))
    head.update(REP_W=p.add(policy.rep_proj.weight.t()), REP_B=p.add(policy.rep_proj.bias))
    head.update(HEAD_W=p.add(policy.action_head.weight.t()), HEAD_B=p.add(policy.action_head.bias))
    layers: list[list[int]] = []
    rects: list[int] = []
    blocks = [_block_descriptor(b, p, layers, rects, d) for b in (*policy.encoder.blocks, *policy.decoder.blocks)]
    widths = [d, policy.obs_dim, n, n_tokens]
    for desc in blocks:
        f = dict(zip(_BLOCK, desc))
        widths += [f["NH"] * (2 * f["HS"] + d), 2 * f["NH"] * f["HS"], f["HID"], f["S"], f["DH"]]
    widths += [layer[0] for layer in layers]
    head["MAXW"] = max(widths)
    tok_lo = policy.tok_type_offset.cpu().numpy()
    tok_m = policy.type_sizes[policy.tok_type.cpu().numpy()]
    tok_table = np.stack([policy.tok_agent.cpu().numpy(), tok_lo, tok_m], axis=1).reshape(-1)
    head["TOK_TABLE"] = len(_HEADER)
    head["BLOCK_TABLE"] = len(_HEADER) + tok_table.size
    block_start = head["BLOCK_TABLE"] + len(blocks)
    layer_start = block_start + len(blocks) * len(_BLOCK)
    rect_start = layer_start + len(layers) * len(_LAYER)
    i_layers, i_rects, i_layer_rects = _BLOCK.index("LAYERS"), _BLOCK.index("Z_RECTS"), _LAYER.index("RECTS")
    for desc in blocks:
        if desc[0] == 1:
            desc[i_layers] = layer_start + desc[i_layers] * len(_LAYER)
            desc[i_rects] += rect_start
    for layer in layers:
        layer[i_layer_rects] += rect_start
    meta = np.concatenate(
        [
            np.array([head[name] for name in _HEADER], dtype=np.int64),
            tok_table.astype(np.int64),
            block_start + len(_BLOCK) * np.arange(len(blocks), dtype=np.int64),
            np.array(blocks, dtype=np.int64).reshape(-1),
            np.array(layers, dtype=np.int64).reshape(-1),
            np.array(rects, dtype=np.int64),
        ]
    )
    weights = p.buffer()
    if weights.size >= 2**31 or np.abs(meta).max() >= 2**31:
        raise ValueError("the network is too large for the compiled path's int32 offsets")
    return weights, meta.astype(np.int32)
