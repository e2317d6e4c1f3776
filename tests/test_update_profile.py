"""``sb3_ma2dbt.benchmarks.update_profile``: the operator table adds up, and the page is written."""

from __future__ import annotations

import pytest

from sb3_ma2dbt.benchmarks import update_profile


def test_aggregate_splits_copies_by_caller_and_adds_up() -> None:
    events = [
        ("aten::cat", "aten::stack", 300.0),  # the feature shuffle, twice
        ("aten::cat", "aten::stack", 100.0),
        ("aten::cat", "SplitBackward0", 200.0),  # a split's backward
        ("aten::mm", "AddmmBackward0", 1000.0),  # not split by caller
        ("aten::mm", None, 600.0),
        ("aten::silu", "aten::silu", 0.0),
        ("aten::copy_", None, 800.0),  # top level: its own name
    ]
    rows = update_profile.aggregate(events, passes=2)
    by_label = {r.label: r for r in rows}
    assert set(by_label) == {
        "aten::cat in aten::stack",
        "aten::cat in SplitBackward0",
        "aten::mm",
        "aten::silu",
        "aten::copy_",
    }
    assert by_label["aten::cat in aten::stack"].ms_per_pass == pytest.approx(0.2)  # 400 µs over 2 passes
    assert by_label["aten::cat in aten::stack"].calls_per_pass == 1.0
    assert by_label["aten::mm"].ms_per_pass == pytest.approx(0.8)
    assert by_label["aten::mm"].share == pytest.approx(1600 / 3000)
    assert sum(r.share for r in rows) == pytest.approx(1.0)
    assert [r.label for r in rows][:2] == ["aten::mm", "aten::copy_"]  # largest first
    assert update_profile.matmul_share(rows) == pytest.approx(1600 / 3000)


def test_aggregate_refuses_no_passes() -> None:
    with pytest.raises(ValueError, match="passes must be positive"):
        update_profile.aggregate([("aten::mm", None, 1.0)], passes=0)


def test_main_writes_the_page(tmp_path) -> None:
    out = tmp_path / "update_profile.md"
    update_profile.main(
        ["--n-steps", "16", "--threads", "1", "--repeats", "1", "--passes", "1", "--top", "3", "--out", str(out)]
    )
    page = out.read_text()
    assert "python -m sb3_ma2dbt.benchmarks.update_profile --n-steps 16" in page
    assert "576 decision tokens" in page  # 16 team-steps x 36 tokens
    assert "other operators" in page  # more than 3 operators ran
    assert "| 1 | " in page.split("## bf16 autocast")[1]  # the precision row of one thread


@pytest.mark.slow  # inductor compiles a forward and a backward graph: ~30 s alone, minutes on a busy machine
def test_compile_section_times_the_compiled_pass_against_eager(tmp_path) -> None:
    out = tmp_path / "update_profile.md"
    update_profile.main(
        ["--n-steps", "4", "--threads", "1", "--repeats", "1", "--passes", "1", "--top", "3", "--compile", "--out", str(out)]
    )
    section = out.read_text().split("## torch.compile")[1].split("## The operators")[0]
    row = next(line for line in section.splitlines() if line.startswith("| 1 | "))
    cells = [c.strip() for c in row.strip("|").split("|")]
    eager_ms, compiled_ms, ratio, dlogp = float(cells[1]), float(cells[2]), cells[3], float(cells[5])
    assert ratio == f"{eager_ms / compiled_ms:.2f}x"
    assert dlogp < 1e-4  # the compiled pass computes the same log-probabilities
