"""``python -m sb3_ma2dbt.evaluate``'s rows: mean ± the sample standard deviation over episodes (``ddof = 1``, as on
every benchmark page), and ``nan`` for a single episode, checked on made-up episodes against values computed by hand.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import pytest

from sb3_ma2dbt.evaluate import EpisodeResult, PolicyResult, markdown_table, write_tables

# Returns 1, 2, 4: mean 7/3, squared deviations 16/9 + 1/9 + 25/9 = 42/9, sample variance (42/9) / 2 = 7/3,
# sample std sqrt(7/3) = 1.5275 (the population std, ddof = 0, would be sqrt(14/9) = 1.2472).
RETURNS = (1.0, 2.0, 4.0)
SAMPLE_STD = math.sqrt(((1 - 7 / 3) ** 2 + (2 - 7 / 3) ** 2 + (4 - 7 / 3) ** 2) / 2)


def _episodes(returns: tuple[float, ...]) -> list[EpisodeResult]:
    """Episodes whose decision time (s), scout efficiency (a fraction) and return are the same numbers / 1000, / 10, × 1."""
    return [
        EpisodeResult(
            seed=i,
            values={"decision_time": r / 1000, "scout_efficiency": r / 10, "return": r, "length": 8.0},
        )
        for i, r in enumerate(returns)
    ]


def test_the_summary_is_the_mean_and_the_sample_std() -> None:
    assert SAMPLE_STD == pytest.approx(1.527525, abs=1e-6)
    summary = PolicyResult("p", "ma2dbt", None, {}, _episodes(RETURNS)).summary()
    assert summary["return"]["mean"] == pytest.approx(7 / 3)
    assert summary["return"]["std"] == pytest.approx(SAMPLE_STD, rel=1e-12)
    assert summary["scout_efficiency"]["std"] == pytest.approx(SAMPLE_STD / 10, rel=1e-12)
    assert summary["length"] == {"mean": 8.0, "std": 0.0}


def test_the_tables_show_the_sample_std(tmp_path: Path) -> None:
    rows = [PolicyResult("p", "ma2dbt", None, {}, _episodes(RETURNS))]
    table = markdown_table("X-v0", rows, [0, 1, 2], deterministic=True, threads=1)
    assert "mean ± sample std (ddof = 1; nan for one episode) over episodes" in table
    # decision time in ms (2.33 ± 1.5), scout efficiency in % (23.3% ± 15.3%), return, decisions
    assert "| p | 2.33 ± 1.5 | 23.3% ± 15.3% | 2.333 ± 1.53 | 8 ± 0 |" in table
    md, csv_path, json_path = write_tables(tmp_path / "t", "X-v0", rows, [0, 1, 2], deterministic=True, threads=1)
    assert md.read_text() == table
    with open(csv_path) as f:
        (row,) = list(csv.DictReader(f))
    assert float(row["return_std"]) == pytest.approx(SAMPLE_STD, rel=1e-12)
    document = json.loads(json_path.read_text())
    assert document["rows"][0]["summary"]["return"]["std"] == pytest.approx(SAMPLE_STD, rel=1e-12)


def test_one_episode_has_no_spread(tmp_path: Path) -> None:
    """One value measures no spread: std is nan (not 0), written ``nan`` as on the benchmark pages."""
    rows = [PolicyResult("p", "ma2dbt", None, {}, _episodes((5.0,)))]
    summary = rows[0].summary()
    assert summary["return"]["mean"] == 5.0 and math.isnan(summary["return"]["std"])
    table = markdown_table("X-v0", rows, [0], deterministic=True, threads=1)
    assert "| p | 5 ± nan | 50.0% ± nan | 5 ± nan | 8 ± nan |" in table
    _, csv_path, json_path = write_tables(tmp_path / "one", "X-v0", rows, [0], deterministic=True, threads=1)
    with open(csv_path) as f:
        (row,) = list(csv.DictReader(f))
    assert row["return_mean"] == "5.0" and row["return_std"] == "nan"
    assert math.isnan(json.loads(json_path.read_text())["rows"][0]["summary"]["return"]["std"])
