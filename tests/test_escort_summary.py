"""``benchmarks.escort_summary``: the table over escort-learning pages, checked on hand-made pages."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from sb3_ma2dbt.benchmarks import escort_summary


def _row(steps: int, held: float, validation: float | None) -> dict:
    row = {"team_steps": steps, "sampled": {"success": held}, "deterministic": {"success": 0.0}}
    if validation is not None:
        row["validation"] = {"success": validation}
    return row


def _run(seed: int, curve: list[tuple[float, float | None]], hyperparams: dict, level: str = "recon") -> dict:
    rows = [_row(20_000 * (i + 1), held, val) for i, (held, val) in enumerate(curve)]
    return {"level": level, "seed": seed, "n_envs": 8, "hyperparams": hyperparams, "env_kwargs": {}, "curve": rows}


def _page(tmp_path, name: str, runs: list[dict]) -> None:
    refs = {"recon": {"random": {"success": [0.0, 0.0]}, "scripted": {"success": [1.0, 0.5]}}}
    (tmp_path / f"{name}.json").write_text(json.dumps({"runs": runs, "references": refs}))


def _cell(values: list[float]) -> str:
    # mean ± t_{0.975, n-1} s / sqrt(n), by hand (t quantiles for 2 and 1 degrees of freedom from tables)
    n = len(values)
    mean = sum(values) / n
    s = math.sqrt(sum((v - mean) ** 2 for v in values) / (n - 1))
    t = {2: 12.7062047, 3: 4.30265273}[n]
    return f"{mean:.2f} ± {t * s / math.sqrt(n):.2f}"


def test_rows_report_the_final_and_the_validation_choice_on_held_out_seeds(tmp_path, capsys):
    base = {"ent_coef": 0.003, "n_steps": 128}
    # The validation choice is point 1 for seeds 0 and 1 (held-out 0.6, 0.9), although the held-out peak is elsewhere.
    _page(
        tmp_path,
        "escort_learning_a",
        [
            _run(0, [(0.95, 0.1), (0.6, 0.8), (0.2, 0.8)], base),
            _run(1, [(0.1, 0.2), (0.9, 0.9), (0.99, 0.3)], base),
            _run(2, [(0.5, 0.7), (0.1, 0.1), (0.4, 0.0)], base),
        ],
    )
    # No validation seeds; one setting differs; a level the summary does not ask for is left out.
    other = {**base, "max_grad_norm": 0.5}
    runs_b = [_run(0, [(0.3, None), (0.7, None)], other), _run(1, [(0.2, None), (0.5, None)], other)]
    _page(tmp_path, "escort_learning_b", runs_b)
    _page(tmp_path, "escort_learning_c", [_run(0, [(0.3, None)], base, level="jam3")])
    out = tmp_path / "summary.md"
    escort_summary.main(["--pages", str(tmp_path / "escort_learning*.json"), "--out", str(out)])
    page = out.read_text()
    assert page == capsys.readouterr().out.rstrip("\n") + "\n"
    rows = [line for line in page.splitlines() if line.startswith("| [")]
    assert len(rows) == 2  # page c has no recon runs
    a, b = rows  # a first: it has a validation choice
    assert a.startswith("| [escort_learning_a.md](escort_learning_a.md) | – | no | 60,000 | 3 |")
    assert a.endswith(f"| {_cell([0.2, 0.99, 0.4])} | {_cell([0.6, 0.9, 0.5])} |")
    assert "`max_grad_norm=0.5`" in b and b.endswith(f"| {_cell([0.7, 0.5])} | – |")
    assert "`ent_coef=0.003`" in page.split("| page |")[0]  # shared by both pages, said once above the table
    assert "random 0.00, scripted 0.75" in page


def test_no_page_for_the_level_is_one_clear_error(tmp_path):
    _page(tmp_path, "escort_learning_c", [_run(0, [(0.3, None)], {}, level="jam3")])
    with pytest.raises(SystemExit, match="has runs on level 'recon'"):
        escort_summary.main(["--pages", str(tmp_path / "*.json"), "--out", str(tmp_path / "s.md")])


def test_compare_gives_curve_means_steadiness_and_welchs_interval(tmp_path, capsys):
    from scipy import stats

    # Held-out success per evaluation point; the first (untrained) point is left out of a curve's mean.
    curves_a = {0: [0.0, 0.5, 0.7], 1: [0.1, 0.2, 0.2], 2: [0.0, 0.9, 0.5]}
    curves_b = {0: [0.0, 0.1, 0.3], 1: [0.0, 0.4, 0.4]}
    for name, curves in (("a", curves_a), ("b", curves_b)):
        _page(tmp_path, name, [_run(seed, [(v, None) for v in values], {}) for seed, values in curves.items()])
    escort_summary.main(["--compare", str(tmp_path / "a.json"), str(tmp_path / "b.json")])
    out = capsys.readouterr().out
    assert "a.json: 3 seeds, mean success over the curve 0.500 (per seed 0: 0.600, 1: 0.200, 2: 0.700)" in out
    # mean |change|: seed 0 (0.5 + 0.2) / 2, seed 1 (0.1 + 0) / 2, seed 2 (0.9 + 0.4) / 2 -> 2.1 / 6
    assert "mean |change| between points 0.350" in out
    a, b = [0.6, 0.2, 0.7], [0.2, 0.4]
    va, vb = np.var(a, ddof=1) / 3, np.var(b, ddof=1) / 2  # Welch-Satterthwaite by hand
    df = (va + vb) ** 2 / (va**2 / 2 + vb**2 / 1)
    half = stats.t.ppf(0.975, df) * math.sqrt(va + vb)
    diff = np.mean(a) - np.mean(b)
    assert f"A - B: {diff:+.3f}, Welch 95% interval [{diff - half:.3f}, {diff + half:.3f}]" in out
    # The final policies: each seed's last point, a = [0.7, 0.2, 0.5], b = [0.3, 0.4].
    assert "final success 0.467 (per seed 0: 0.700, 1: 0.200, 2: 0.500)" in out
    fa, fb = [0.7, 0.2, 0.5], [0.3, 0.4]
    va, vb = np.var(fa, ddof=1) / 3, np.var(fb, ddof=1) / 2
    df = (va + vb) ** 2 / (va**2 / 2 + vb**2 / 1)
    half = stats.t.ppf(0.975, df) * math.sqrt(va + vb)
    diff = np.mean(fa) - np.mean(fb)
    assert f"final A - B: {diff:+.3f}, Welch 95% interval [{diff - half:.3f}, {diff + half:.3f}]" in out


def test_compare_gives_the_validation_choices_when_both_pages_have_them(tmp_path, capsys):
    from scipy import stats

    # (held-out, validation) per point; the choice is each seed's best validation point, the first of equal ones,
    # and reports its held-out value: a = [0.4 (seed 0, point 1), 0.9 (seed 1, point 2)], b = [0.2, 0.1, 0.3].
    pages = {
        "a": {0: [(0.0, 0.0), (0.4, 0.8), (0.6, 0.5)], 1: [(0.0, 0.1), (0.3, 0.2), (0.9, 0.6)]},
        "b": {
            0: [(0.0, 0.0), (0.2, 0.3), (0.5, 0.3)],
            1: [(0.1, 0.4), (0.1, 0.2), (0.0, 0.1)],
            2: [(0.0, 0.0), (0.3, 0.9), (0.2, 0.2)],
        },
    }
    for name, curves in pages.items():
        _page(tmp_path, name, [_run(seed, curve, {}) for seed, curve in curves.items()])
    _page(tmp_path, "none", [_run(seed, [(0.0, None), (v, None)], {}) for seed, v in ((0, 0.5), (1, 0.3))])
    escort_summary.main(["--compare", str(tmp_path / "a.json"), str(tmp_path / "b.json")])
    out = capsys.readouterr().out
    assert "best on validation 0.650 (per seed 0: 0.400, 1: 0.900)" in out
    assert "best on validation 0.200 (per seed 0: 0.200, 1: 0.100, 2: 0.300)" in out
    a, b = [0.4, 0.9], [0.2, 0.1, 0.3]
    va, vb = np.var(a, ddof=1) / 2, np.var(b, ddof=1) / 3  # Welch-Satterthwaite by hand
    df = (va + vb) ** 2 / (va**2 / 1 + vb**2 / 2)
    half = stats.t.ppf(0.975, df) * math.sqrt(va + vb)
    assert f"best on validation A - B: +0.450, Welch 95% interval [{0.45 - half:.3f}, {0.45 + half:.3f}]" in out
    escort_summary.main(["--compare", str(tmp_path / "a.json"), str(tmp_path / "none.json")])
    assert "best on validation A - B" not in capsys.readouterr().out  # one side has no validation: no difference


def test_a_curriculum_page_says_its_stages(tmp_path):
    base = {"n_steps": 128}
    plain = [_run(0, [(0.1, None), (0.2, None)], base, level="full")]
    stages = [{"level": "recon", "max_steps": 5}, {"level": "full"}]
    staged = [{**_run(0, [(0.0, None), (0.3, None)], base, level="full"), "curriculum": stages}]
    refs = {"full": {"random": {"completion": [0.0]}, "scripted": {"completion": [0.9]}}}
    for name, runs in (("escort_learning_p", plain), ("escort_learning_q", staged)):
        for r in runs:
            for row in r["curve"]:
                row["sampled"]["completion"] = row["sampled"].pop("success")
        (tmp_path / f"{name}.json").write_text(json.dumps({"runs": runs, "references": refs}))
    out = tmp_path / "summary.md"
    escort_summary.main(["--level", "full", "--pages", str(tmp_path / "escort_learning*.json"), "--out", str(out)])
    rows = {line.split("]")[0][3:]: line for line in out.read_text().splitlines() if line.startswith("| [")}
    assert "curriculum `recon:max_steps=5 full`" in rows["escort_learning_q.md"]
    assert "curriculum" not in rows["escort_learning_p.md"]


def test_the_mean_curve_and_the_agreement_of_held_out_and_validation(tmp_path, capsys):
    # three seeds, two points after the untrained one; validation = held-out + 0.1 at the second point (r = 1),
    # reversed across seeds at the third (r = -1)
    curves = {
        0: [(0.0, 0.0), (0.2, 0.3), (0.9, 0.1)],
        1: [(0.0, 0.0), (0.4, 0.5), (0.5, 0.5)],
        2: [(0.0, 0.0), (0.6, 0.7), (0.1, 0.9)],
    }
    _page(tmp_path, "a", [_run(seed, curve, {}) for seed, curve in curves.items()])
    escort_summary.main(["--curve", str(tmp_path / "a.json")])
    out = capsys.readouterr().out
    assert "a.json: 3 seeds" in out
    assert "| 20,000 | 0.000 | 0.000 | – |" in out  # no spread across seeds: no correlation
    assert "| 40,000 | 0.400 | 0.500 | 1.00 |" in out
    assert "| 60,000 | 0.500 | 0.500 | -1.00 |" in out
    assert "Mean curve: peak 0.500 at 60,000 team-steps, last 0.500." in out
    # changes from the second point to the third, per seed: held-out +0.7, +0.1, -0.5; validation -0.2, 0.0, +0.2
    d_held, d_val = np.array([0.7, 0.1, -0.5]), np.array([-0.2, 0.0, 0.2])  # r = -1 (exactly opposite, scaled)
    assert f"mean |change| {np.abs(d_held).mean():.3f} held-out, {np.abs(d_val).mean():.3f} validation" in out
    assert "Pearson's r of the held-out and validation changes -1.00." in out


def test_a_page_measured_before_a_fix_says_so(tmp_path):
    base = {"n_steps": 128, "clip_over": "team"}
    for name in ("escort_learning_recon_300k_clip_team", "escort_learning_recon_300k_clip_team_fixed"):
        _page(tmp_path, name, [_run(0, [(0.1, None), (0.4, None)], base)])
    out = tmp_path / "summary.md"
    escort_summary.main(["--pages", str(tmp_path / "escort_learning*.json"), "--out", str(out)])
    rows = {line.split("]")[0][3:]: line for line in out.read_text().splitlines() if line.startswith("| [")}
    assert "*before the grouped-surrogate fix (policy term 36x)*" in rows["escort_learning_recon_300k_clip_team.md"]
    assert "before the" not in rows["escort_learning_recon_300k_clip_team_fixed.md"]


def _grid_cell(folder, curves: dict[int, list[float]], finals: dict[int, float], **result_changes) -> None:
    """An experiments-grid cell by hand: per seed a curve.json (8-episode points) and a result.json (the final)."""
    for seed, values in curves.items():
        run = folder / f"seed_{seed}"
        run.mkdir(parents=True)
        points = [
            {"team_steps": 20_000 * i, "episodes": 8, "summary": {"success": {"mean": v, "std": 0.0}}}
            for i, v in enumerate(values)
        ]
        (run / "curve.json").write_text(json.dumps({"points": points}))
        result = {
            "seed": seed,
            "env_id": "EscortEnv-v0",
            "env_kwargs": {"level": "recon", "max_cycles": 1000},
            "deterministic": False,
            "summary": {"success": {"mean": finals[seed], "std": 0.1}},
            **result_changes,
        }
        (run / "result.json").write_text(json.dumps(result))


def test_compare_takes_a_grid_cell_its_curve_and_its_final_evaluation(tmp_path, capsys):
    # The grid's curve points (after the untrained one) give the curve mean; its result.json (32 episodes), not the
    # curve's last 8-episode point, gives the final value.
    _grid_cell(tmp_path / "mappo" / "recon", {0: [0.0, 0.5, 1.0], 1: [0.0, 0.25, 0.75]}, {0: 0.875, 1: 0.9375})
    page_curves = {0: [0.0, 0.2], 1: [0.0, 0.4]}
    _page(tmp_path, "a", [_run(seed, [(v, None) for v in values], {}) for seed, values in page_curves.items()])
    escort_summary.main(["--compare", str(tmp_path / "mappo" / "recon"), str(tmp_path / "a.json")])
    out = capsys.readouterr().out
    assert "recon: 2 seeds, mean success over the curve 0.625 (per seed 0: 0.750, 1: 0.500)" in out
    assert "mean |change| between points 0.438" in out  # seed 0 (0.5 + 0.5) / 2, seed 1 (0.25 + 0.5) / 2: 1.75 / 4
    assert "final success 0.906 (per seed 0: 0.875, 1: 0.938)" in out
    assert "final A - B: +0.606" in out  # 0.90625 - 0.3
    assert "note:" not in out  # the page does not record its episodes per point: nothing to compare


def test_compare_says_when_the_two_curves_are_on_different_layouts(tmp_path, capsys):
    # The grid cell's points are on the first 8 held-out layouts; a page evaluates its curve on eval_episodes.
    _grid_cell(tmp_path / "mappo" / "recon", {0: [0.0, 0.5], 1: [0.0, 0.25]}, {0: 0.875, 1: 0.9375})
    for name, episodes in (("on32", 32), ("on8", 8)):
        runs = [{**_run(seed, [(0.0, None), (0.3, None)], {}), "eval_episodes": episodes} for seed in (0, 1)]
        _page(tmp_path, name, runs)
    escort_summary.main(["--compare", str(tmp_path / "mappo" / "recon"), str(tmp_path / "on32.json")])
    out = capsys.readouterr().out
    assert "note: A's curve points are evaluated on the first 8 held-out layouts, B's on the first 32" in out
    escort_summary.main(["--compare", str(tmp_path / "mappo" / "recon"), str(tmp_path / "on8.json")])
    assert "note:" not in capsys.readouterr().out


def test_a_grid_cell_of_another_level_or_deterministic_evaluation_is_refused(tmp_path):
    _grid_cell(tmp_path / "jam", {0: [0.0, 0.5]}, {0: 0.5}, env_kwargs={"level": "jam3"})
    with pytest.raises(SystemExit, match="level 'jam3', not the escort's 'recon'"):
        escort_summary.final_values(tmp_path / "jam", "recon")
    _grid_cell(tmp_path / "det", {0: [0.0, 0.5]}, {0: 0.5}, deterministic=True)
    with pytest.raises(SystemExit, match="evaluated the deterministic policy"):
        escort_summary.curve_stats(tmp_path / "det", "recon")
    (tmp_path / "running" / "seed_0").mkdir(parents=True)  # a grid cell whose first run has not finished
    with pytest.raises(SystemExit, match="holds no finished grid run"):
        escort_summary.curve_stats(tmp_path / "running", "recon")
    with pytest.raises(SystemExit, match="no such page"):
        escort_summary.curve_stats(tmp_path / "nothing_here", "recon")
