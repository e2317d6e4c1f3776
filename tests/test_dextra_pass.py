"""The rewrites of DExTra's training pass in ``sb3_ma2dbt.benchmarks.dextra_pass`` compute DExTra.

They are benchmarked against ``DExTra.forward``; a rewrite that computed something else would make its timing
meaningless, so each is checked against the per-group reference of ``tests/test_transformer.py`` (written from
the definition: loops over groups, ``nn.GroupNorm``, an explicit shuffle), outputs and gradients.
"""

from __future__ import annotations

import pytest
import torch

from sb3_ma2dbt.benchmarks import dextra_pass
from sb3_ma2dbt.common.transformer import DExTra, dextra_layout
from tests.test_transformer import _dextra_reference

REWRITES = [dextra_pass.forward_no_shuffle_copy, dextra_pass.forward_block_diagonal]


@pytest.mark.parametrize("rewrite", REWRITES, ids=lambda f: f.__name__)
@pytest.mark.parametrize(("d_model", "depth", "width_mult"), [(64, 4, 2.0), (32, 4, 2.0), (128, 6, 2.0), (256, 5, 1.5)])
def test_rewrite_equals_the_reference(rewrite, d_model: int, depth: int, width_mult: float) -> None:
    torch.manual_seed(0)
    unit = DExTra(dextra_layout(d_model, depth, width_mult))
    for norm in unit.norms:  # a non-trivial affine, so a wrong group slice of it shows
        torch.nn.init.normal_(norm.weight, 1.0, 0.5)
        torch.nn.init.normal_(norm.bias, 0.0, 0.5)
    x = torch.randn(2, 7, d_model)
    got = rewrite(unit, x)
    want = _dextra_reference(unit, x.reshape(-1, d_model)).view(2, 7, -1)
    torch.testing.assert_close(got, want, atol=1e-5, rtol=1e-5)
    params = [x.requires_grad_(), *unit.parameters()]
    grads = torch.autograd.grad(rewrite(unit, x).square().sum(), params)
    want_grads = torch.autograd.grad(_dextra_reference(unit, x.reshape(-1, d_model)).square().sum(), params)
    for g, w in zip(grads, want_grads, strict=True):
        torch.testing.assert_close(g, w, atol=1e-4, rtol=1e-4)


def test_main_writes_the_table(tmp_path) -> None:
    out = tmp_path / "dextra_pass.md"
    dextra_pass.main(["--tokens", "64", "--threads", "1", "--repeats", "2", "--no-compile", "--out", str(out)])
    page = out.read_text()
    assert "python -m sb3_ma2dbt.benchmarks.dextra_pass --tokens 64" in page
    for row in ("| current | ", "| no shuffle copy | ", "| block-diagonal | "):
        assert row in page
    assert "1.00x" in page.split("| current | ")[1].splitlines()[0]  # the baseline row is its own unit
