"""The experiment grids (``python -m sb3_ma2dbt.experiments``): specs refused before anything runs, a tiny grid
on the local backend and on Ray (the same results: a run is a function of its spec and seed), a grid killed
with SIGKILL and resumed, the plots, and the paper's specs in ``experiments/``."""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
import yaml

from sb3_ma2dbt.experiments import EVAL_SEED_OFFSET, SpecError, load_spec
from sb3_ma2dbt.experiments.__main__ import main
from sb3_ma2dbt.experiments.backends import grid_lock, run_grid
from sb3_ma2dbt.experiments.runner import RESULT, clean_stale, make_tasks

ROOT = Path(__file__).resolve().parent.parent
TINY_PPO = {"n_envs": 1, "n_steps": 16, "batch_size": 16, "n_epochs": 1}
SMALL_TRANSFORMER = {"d_model": 16, "transformer_kwargs": {"delight_n_min": 2, "delight_n_max": 4}}


def _tiny(**changes: Any) -> dict[str, Any]:
    """A grid of 2 algorithms × 2 seeds on the coordination game (8-step episodes), seconds per run."""
    spec = {
        "name": "tiny",
        "algos": ["mappo", {"algo": "ma2dbt", "label": "ma2dbt_small", "hyperparams": {"policy_kwargs": SMALL_TRANSFORMER}}],
        "envs": [{"id": "CoordinationGame-v0"}],
        "seeds": [0, 1],
        "budget": 32,
        "eval_every": 16,
        "eval_episodes": 2,
        "curve_episodes": 1,
        "hyperparams": {"mappo": TINY_PPO, "ma2dbt": {**TINY_PPO, "baseline": "gae"}},
    }
    spec.update(changes)
    return spec


def _write(tmp_path: Path, spec: dict[str, Any], name: str = "spec.yml") -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(spec, sort_keys=False))
    return path


def _results(root: Path) -> dict[str, dict[str, Any]]:
    return {str(p.parent.relative_to(root)): json.loads(p.read_text()) for p in sorted(root.glob(f"*/*/seed_*/{RESULT}"))}


@pytest.fixture(scope="module")
def local_grid(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The tiny grid run once on the local backend (2 spawned worker processes)."""
    tmp = tmp_path_factory.mktemp("local")
    report = run_grid(load_spec(_write(tmp, _tiny())), tmp / "out", workers=2, progress=False)
    assert report.total == 4 and len(report.finished) == 4 and not report.failed
    return tmp / "out" / "tiny"


# ---------------------------------------------------------------------------------------------- refusals
@pytest.mark.parametrize(
    ("changes", "needles"),
    [
        ({"algos": ["ma2dbtt"]}, ["unknown algorithm 'ma2dbtt'", "did you mean 'ma2dbt'"]),
        ({"envs": [{"id": "GoTogther-v0"}]}, ["unknown env 'GoTogther-v0'", "'GoTogether-v0'"]),
        ({"seedz": [0]}, ["unknown key 'seedz'", "did you mean 'seeds'"]),
        ({"budget": -5}, ["budget must be ≥ 1", "-5"]),
        ({"budget": 0}, ["budget must be ≥ 1"]),
        ({"budget": "lots"}, ["budget must be a whole number"]),
        ({"seeds": [0, -1]}, ["seeds must be integers in [0, 1_000_000)"]),
        ({"seeds": [1, 1]}, ["seeds must be distinct"]),
        ({"seeds": [EVAL_SEED_OFFSET]}, ["below the evaluation seeds"]),
        ({"eval_episodes": 0}, ["eval_episodes must be ≥ 1"]),
        ({"hyperparams": {"mappo": {"n_stpes": 8}}}, ["unknown key 'n_stpes'", "did you mean 'n_steps'"]),
        ({"hyperparams": {"mappo": {"n_timesteps": 8}}}, ["may not set 'n_timesteps'", "budget"]),
        ({"hyperparams": {"mat": {"n_steps": 8}}}, ["hyperparams names 'mat'", "not among the spec's algos"]),
        (
            {"algos": [{"algo": "ma2dbt", "hyperparams": {"policy_kwargs": {"d_modle": 8}}}], "hyperparams": {}},
            ["unknown policy_kwargs key 'd_modle'", "did you mean 'd_model'"],
        ),
        ({"envs": [{"id": "CoordinationGame-v0", "kwargs": {"no_such_kwarg": 1}}]}, ["does not build", "no_such_kwarg"]),
        ({"envs": [{"id": "CoordinationGame-v0", "kwarg": {}}]}, ["unknown key 'kwarg'", "did you mean 'kwargs'"]),
        ({"algos": ["ppo"], "envs": [{"id": "CartPole-v1"}], "hyperparams": {}}, ["ppo cannot run on CartPole-v1"]),
        ({"exclude": [{"algo": "mat", "env": "CoordinationGame-v0"}]}, ["exclude[0]", "no algorithm labelled 'mat'"]),
        ({"name": "../up"}, ["name must be a name"]),
    ],
)
def test_a_bad_spec_is_one_line_and_exit_2_before_anything_runs(
    tmp_path: Path, capsys: pytest.CaptureFixture, changes: dict, needles: list[str]
) -> None:
    path = _write(tmp_path, _tiny(**changes))
    with pytest.raises(SystemExit) as exit_info:
        main(["run", str(path), "--out", str(tmp_path / "out")])
    assert exit_info.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("sb3-ma2dbt-experiments: error: "), lines
    for needle in needles:
        assert needle in lines[0]
    assert not (tmp_path / "out").exists()


def test_an_unreadable_spec_and_a_missing_key_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    (tmp_path / "broken.yml").write_text("name: [unclosed\n")
    spec = _tiny()
    del spec["budget"]
    for path, needle in [
        (tmp_path / "nowhere.yml", "cannot read the spec"),
        (tmp_path / "broken.yml", "not valid YAML"),
        (_write(tmp_path, spec), "missing key 'budget'"),
    ]:
        with pytest.raises(SystemExit) as exit_info:
            main(["run", str(path), "--out", str(tmp_path / "out")])
        assert exit_info.value.code == 2
        assert needle in capsys.readouterr().err


def test_the_ray_backend_without_ray_names_the_extra(
    tmp_path: Path, capsys: pytest.CaptureFixture, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # as if ray were not installed
    with pytest.raises(SystemExit) as exit_info:
        main(["run", str(_write(tmp_path, _tiny())), "--out", str(tmp_path / "out"), "--backend", "ray"])
    assert exit_info.value.code == 1
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and 'pip install "sb3_ma2dbt[ray]"' in lines[0], lines
    assert not list((tmp_path / "out").glob("*/*/seed_*"))


def test_tasks_scale_budgets_and_curves_and_count_ippo_in_agent_steps(tmp_path: Path) -> None:
    spec = load_spec(_write(tmp_path, _tiny(algos=["ippo", "mappo"], hyperparams={}, budget=1000, eval_every=100)))
    tasks = make_tasks(spec, scale=0.5)
    assert [(t.algo, t.seed) for t in tasks] == [("ippo", 0), ("ippo", 1), ("mappo", 0), ("mappo", 1)]
    assert {(t.team_steps, t.eval_every) for t in tasks} == {(500, 50)}
    assert {t.unit for t in tasks if t.algo == "ippo"} == {2} and {t.unit for t in tasks if t.algo == "mappo"} == {1}
    assert tasks[0].eval_seeds == tuple(range(EVAL_SEED_OFFSET, EVAL_SEED_OFFSET + 2))
    assert all(not set(t.training_env_seeds) & set(t.eval_seeds) for t in tasks)


def test_a_second_runner_of_the_same_grid_is_refused(tmp_path: Path) -> None:
    spec = load_spec(_write(tmp_path, _tiny()))
    with grid_lock(tmp_path / "out" / "tiny"), pytest.raises(SpecError, match="another runner works in"):
        run_grid(spec, tmp_path / "out", progress=False)


def test_clean_stale_removes_what_killed_runs_left(tmp_path: Path) -> None:
    root = tmp_path / "grid"
    done = root / "a" / "e" / "seed_0"
    done.mkdir(parents=True)
    (done / RESULT).write_text("{}")
    leftovers = [root / "a" / "e" / ".seed_1.tmp-12-ab", root / "a" / "e" / "seed_2", root / ".summary.csv.tmp-12-cd"]
    for path in leftovers[:2]:
        path.mkdir()
    leftovers[2].write_text("half")
    assert sorted(clean_stale(root)) == sorted(leftovers)
    assert (done / RESULT).is_file() and not any(p.exists() for p in leftovers)


# ---------------------------------------------------------------------------------------------- running
def test_a_tiny_grid_on_the_local_backend(local_grid: Path) -> None:
    results = _results(local_grid)
    assert sorted(results) == [f"{a}/CoordinationGame-v0/seed_{s}" for a in ("ma2dbt_small", "mappo") for s in (0, 1)]
    for run, result in results.items():
        folder = local_grid / run
        assert {p.name for p in folder.iterdir()} == {"model.zip", "curve.json", "curve.csv", RESULT}
        assert result["evaluation_seeds"] == [EVAL_SEED_OFFSET, EVAL_SEED_OFFSET + 1]
        assert not set(result["training_env_seeds"]) & set(result["evaluation_seeds"])
        assert {"return", "length", "decision_time"} <= set(result["summary"]) and len(result["per_episode"]) == 2
        assert result["budget"]["team_steps"] == 32 and result["budget"]["trained_team_steps"] == 32
        points = json.loads((folder / "curve.json").read_text())["points"]
        assert [p["team_steps"] for p in points] == [0, 16, 32]
    summary = (local_grid / "summary.csv").read_text().splitlines()
    assert len(summary) == 1 + 4 and summary[0].startswith("algo,algorithm,env,env_id,seed")
    assert not list(local_grid.glob("*/*/.*"))  # no staging folder left
    # The same command again runs nothing.
    report = run_grid(load_spec(local_grid / "spec.yml"), local_grid.parent, progress=False)
    assert report.skipped == 4 and not report.finished
    # Another --scale would mix budgets in one grid: refused, nothing runs.
    with pytest.raises(SpecError, match=r"finished with other settings \(.*team_steps 32 → 64"):
        run_grid(load_spec(local_grid / "spec.yml"), local_grid.parent, scale=2.0, progress=False)


def test_algos_runs_one_algorithm_first_and_the_full_command_finishes_the_rest(tmp_path: Path, capsys) -> None:
    spec_path = _write(tmp_path, _tiny(seeds=[0]))
    with pytest.raises(SpecError, match=r"--algos names 'mat', not among the spec's algorithms: mappo, ma2dbt_small"):
        run_grid(load_spec(spec_path), tmp_path / "out", algos=["mat"], progress=False)
    assert not (tmp_path / "out").exists()  # refused before anything ran
    report = run_grid(load_spec(spec_path), tmp_path / "out", algos=["mappo"], progress=False)
    assert report.total == 1 and report.finished == ["mappo/CoordinationGame-v0/seed_0"]
    first = (tmp_path / "out" / "tiny" / "mappo/CoordinationGame-v0/seed_0" / RESULT).read_bytes()
    with pytest.raises(SystemExit) as exit_:
        main(["run", str(spec_path), "--out", str(tmp_path / "out"), "--dry-run"])
    assert exit_.value.code == 0
    assert capsys.readouterr().out.splitlines()[:2] == [
        "done mappo/CoordinationGame-v0/seed_0 team_steps=32 eval_every=16",
        "todo ma2dbt_small/CoordinationGame-v0/seed_0 team_steps=32 eval_every=16",
    ]
    report = run_grid(load_spec(spec_path), tmp_path / "out", progress=False)
    assert report.skipped == 1 and report.finished == ["ma2dbt_small/CoordinationGame-v0/seed_0"]
    assert (tmp_path / "out" / "tiny" / "mappo/CoordinationGame-v0/seed_0" / RESULT).read_bytes() == first  # not redone
    assert len((tmp_path / "out" / "tiny" / "summary.csv").read_text().splitlines()) == 1 + 2


def test_the_same_grid_on_ray_gives_the_same_results(local_grid: Path, tmp_path: Path) -> None:
    pytest.importorskip("ray", reason="the Ray backend needs the ray extra: pip install 'sb3_ma2dbt[ray]'")
    report = run_grid(load_spec(local_grid / "spec.yml"), tmp_path / "out", backend="ray", workers=2, progress=False)
    assert len(report.finished) == 4 and not report.failed
    ray_results, local_results = _results(tmp_path / "out" / "tiny"), _results(local_grid)
    assert sorted(ray_results) == sorted(local_results)
    for run, result in ray_results.items():  # deterministic on CPU: the same spec and seed, the same episodes
        assert [e["return"] for e in result["per_episode"]] == [e["return"] for e in local_results[run]["per_episode"]]
        assert (tmp_path / "out" / "tiny" / run / "model.zip").is_file()


def test_a_grid_killed_with_sigkill_resumes_without_redoing_finished_runs(tmp_path: Path) -> None:
    tiny = _tiny()
    spec = _tiny(name="killed", algos=tiny["algos"][1:], hyperparams={"ma2dbt": tiny["hyperparams"]["ma2dbt"]})
    spec.update(seeds=[0, 1, 2, 3, 4, 5], budget=64)
    path = _write(tmp_path, spec)
    out, root = tmp_path / "out", tmp_path / "out" / "killed"
    command = [sys.executable, "-m", "sb3_ma2dbt.experiments", "run", str(path), "--out", str(out), "--no-progress"]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    with open(tmp_path / "stderr.txt", "w") as stderr:
        process = subprocess.Popen(
            command, cwd=ROOT, env=env, start_new_session=True, stdout=subprocess.DEVNULL, stderr=stderr
        )
    deadline = time.monotonic() + 120
    while not list(root.glob(f"*/*/seed_*/{RESULT}")) and time.monotonic() < deadline and process.poll() is None:
        time.sleep(0.05)
    assert process.poll() is None, (tmp_path / "stderr.txt").read_text()
    os.killpg(process.pid, signal.SIGKILL)  # the runner and its worker processes
    process.wait()
    finished = {p: p.stat().st_mtime_ns for p in root.glob(f"*/*/seed_*/{RESULT}")}
    assert 1 <= len(finished) < 6, "the grid must be killed midway"
    for folder in root.glob("*/*/seed_*"):  # nothing half-written under a run's name
        assert json.loads((folder / RESULT).read_text())["seed"] == int(folder.name.split("_")[1])
    report = run_grid(load_spec(path), out, progress=False)
    assert report.skipped == len(finished) and len(report.finished) == 6 - len(finished) and not report.failed
    assert {p: p.stat().st_mtime_ns for p in finished} == finished  # the finished runs were not redone
    assert len(_results(root)) == 6 and not list(root.glob("*/*/.*"))
    assert len((root / "summary.csv").read_text().splitlines()) == 1 + 6


# ---------------------------------------------------------------------------------------------- plots
def test_plots_and_rliable_aggregates(local_grid: Path, tmp_path: Path) -> None:
    from sb3_ma2dbt.experiments.plot import plot_grid

    root = tmp_path / "tiny"
    shutil.copytree(local_grid, root)
    files = {p.name for p in plot_grid(root, reps=200)}
    assert {"curves.png", "curves_CoordinationGame-v0.png", "aggregate.png", "probability_of_improvement.png"} <= files
    document = json.loads((root / "plots" / "aggregate.json").read_text())
    assert set(document["aggregates"]) == {"mappo", "ma2dbt_small"}
    iqm = document["aggregates"]["mappo"]["IQM"]
    assert iqm["ci95"][0] <= iqm["point"] <= iqm["ci95"][1]
    (pair,) = document["probability_of_improvement"]
    assert 0 <= pair["ci95"][0] <= pair["p"] <= pair["ci95"][1] <= 1 and pair["verdict"]
    table = (root / "plots" / "aggregate.md").read_text()
    assert "| mappo | CoordinationGame-v0 |" in table
    plot_grid(root, reps=200)  # the bootstrap is seeded: the same intervals again
    assert (root / "plots" / "aggregate.md").read_text() == table
    # One algorithm with one seed: curves without an interval, aggregates, no pairs.
    shutil.rmtree(root / "mappo")
    shutil.rmtree(root / "ma2dbt_small" / "CoordinationGame-v0" / "seed_1")
    shutil.rmtree(root / "plots")
    files = {p.name for p in plot_grid(root, reps=200)}
    assert "aggregate.png" in files and "probability_of_improvement.png" not in files
    # One seed measures no spread: the std is nan (not 0) and there is no interval, in the JSON and the table.
    (final,) = json.loads((root / "plots" / "aggregate.json").read_text())["final"]
    assert final["seeds"] == [0] and final["mean"] == final["values"][0]
    assert math.isnan(final["std"]) and all(math.isnan(bound) for bound in final["ci95"])
    mean, steps = f"{final['mean']:.4g}", f"{final['team_steps']:,}"
    assert (
        f"| ma2dbt_small | CoordinationGame-v0 | {steps} | 1 | {mean} ± nan | – | {mean} |"
        in (root / "plots" / "aggregate.md").read_text()
    )


def test_plotting_an_empty_folder_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(SystemExit) as exit_info:
        main(["plot", str(tmp_path)])
    assert exit_info.value.code == 2 and "no finished run" in capsys.readouterr().err


# ---------------------------------------------------------------------------------------------- the paper's specs
@pytest.mark.parametrize("path", sorted((ROOT / "experiments").glob("*.yml")), ids=lambda p: p.stem)
def test_the_papers_specs_check_and_state_the_papers_budget(path: Path) -> None:
    spec = load_spec(path)
    assert spec.name == path.stem
    assert len(spec.seeds) >= 3
    assert "paper" in spec.raw and "budget" in str(spec.raw["paper"]).lower()
    assert make_tasks(spec)


@pytest.mark.parametrize("path", sorted((ROOT / "experiments" / "diagnostics").glob("*.yml")), ids=lambda p: p.stem)
def test_the_diagnostic_specs_check_and_name_their_page(path: Path) -> None:
    """The diagnostics (not paper figures, fewer seeds allowed) load, expand to runs and say what they are for."""
    spec = load_spec(path)
    assert spec.name == path.stem
    assert make_tasks(spec)
    assert "docs/results/" in path.read_text() and "paper" in spec.raw


# ---------------------------------------------------------------------------------------------- policy entropy
def test_entropy_of_a_grid_s_policies_against_a_hand_calculation(local_grid: Path, tmp_path: Path, capsys) -> None:
    """The grid's MA2DBT runs get one value per seed (MAPPO's are skipped); a policy whose head gives every option
    the same logit has the entropy of the uniform distribution, ln(options) per token, averaged over the tokens;
    a head that puts a margin of 30 on one option per token has entropy ~0."""
    import gymnasium as gym
    import numpy as np
    import torch as th

    from sb3_ma2dbt.experiments.entropy import entropy_table, policy_entropy, run_entropies
    from sb3_ma2dbt.ma2dbt import MA2DBT

    rows = run_entropies(local_grid, steps=4)
    assert [(r["algo"], r["seed"]) for r in rows] == [("ma2dbt_small", 0), ("ma2dbt_small", 1)]
    env = gym.make("CoordinationGame-v0")
    nvec = np.asarray(env.action_space.nvec).reshape(-1)
    uniform = float(np.mean(np.log(nvec)))
    assert all(0 < r["entropy"] <= uniform + 1e-6 for r in rows)
    assert "| ma2dbt_small | " in entropy_table(rows, 4)

    model = MA2DBT.load(local_grid / "ma2dbt_small" / "CoordinationGame-v0" / "seed_0" / "model.zip", device="cpu")
    with th.no_grad():
        model.policy.action_head.weight.zero_()
        model.policy.action_head.bias.zero_()
    model.policy.invalidate_fast_decode()
    assert policy_entropy(model, env, steps=6, seed=0) == pytest.approx(uniform, abs=1e-5)
    assert set(nvec.tolist()) == {3} and model.policy.n_options % 3 == 0  # every head row block: 3 options
    with th.no_grad():
        model.policy.action_head.bias[::3] = 30.0  # the first option of every sub-action type
    model.policy.invalidate_fast_decode()
    p_other = np.exp(-30.0) / (1 + 2 * np.exp(-30.0))  # the two other options
    peaked = -((1 - 2 * p_other) * np.log(1 - 2 * p_other) + 2 * p_other * np.log(p_other))
    assert policy_entropy(model, env, steps=6, seed=0) == pytest.approx(peaked, rel=1e-3, abs=1e-12)

    with pytest.raises(SystemExit) as exit_info:
        main(["entropy", str(local_grid), "--steps", "2", "-o", str(tmp_path / "entropy.md")])
    assert exit_info.value.code == 0
    assert (tmp_path / "entropy.md").read_text().startswith("Mean per-token entropy")
