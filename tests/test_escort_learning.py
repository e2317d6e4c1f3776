"""The escort learning-curve benchmark: a tiny run end to end, resuming, the page, the hyperparameter parser."""

import json
import shlex
import warnings

import numpy as np
import pytest
import torch as th
from scipy import stats

from sb3_ma2dbt.benchmarks import escort_learning as bench

TINY = ["--budget", "256", "--eval-every", "128", "--eval-episodes", "2", "--n-envs", "2", "--max-cycles", "40"]


def test_a_tiny_benchmark_runs_resumes_and_renders(tmp_path):
    runs, out = tmp_path / "runs", tmp_path / "page.md"
    argv = [*TINY, "--seeds", "0", "1", "--workers", "1", "--runs", str(runs), "--out", str(out), "--hyperparams"]
    argv += ["n_steps:64", "batch_size:64", "policy_kwargs:dict(value_norm=True, d_model=16)"]
    bench.main(argv)
    record = json.loads((runs / "recon" / "seed_0.json").read_text())
    assert [row["team_steps"] for row in record["curve"]] == [0, 128, 256]
    assert record["hyperparams"]["policy_kwargs"] == {"value_norm": True, "d_model": 16}
    assert (runs / "recon" / "seed_0.zip").is_file() and not list(runs.rglob(".*partial*"))
    page = out.read_text()
    assert "## Level `recon`" in page and "page_recon.png" in page and "Goal: success ≥ 0.80" in page
    assert (tmp_path / "page_recon.png").stat().st_size > 1000
    command = page.split("(this page: `", 1)[1].split("`).", 1)[0]  # pasted into a shell, it reruns this page
    assert shlex.split(command) == ["python", "-m", "sb3_ma2dbt.benchmarks.escort_learning", *argv]
    data = json.loads(out.with_suffix(".json").read_text())
    assert {r["seed"] for r in data["runs"]} == {0, 1} and set(data["references"]["recon"]) == {"random", "scripted"}
    stamp = (runs / "recon" / "seed_0.json").stat().st_mtime_ns
    bench.main(argv)  # everything finished: nothing trains again
    assert (runs / "recon" / "seed_0.json").stat().st_mtime_ns == stamp


def test_the_page_names_run_files_as_its_command_names_the_runs_folder(tmp_path, monkeypatch):
    runs = tmp_path / "trained" / "runs"  # trained under an absolute path ...
    argv = [*TINY, "--budget", "128", "--seeds", "0", "--workers", "1", "--out", str(tmp_path / "first.md")]
    argv += ["--validation-episodes", "1", "--hyperparams", "n_steps:64", "batch_size:64", "policy_kwargs:dict(d_model=16)"]
    bench.main([*argv, "--runs", str(runs)])
    assert json.loads((runs / "recon" / "seed_0.json").read_text())["path"] == str(runs / "recon" / "seed_0.json")
    (tmp_path / "trained").rename(tmp_path / "moved")  # ... then moved, and rendered from the repository's root
    monkeypatch.chdir(tmp_path)
    bench.main([*argv, "--runs", "moved/runs", "--out", "page.md", "--render-only"])
    (run,) = json.loads((tmp_path / "page.json").read_text())["runs"]
    assert run["path"] == "moved/runs/recon/seed_0.json"
    assert run["train_log"] == "moved/runs/recon/seed_0_train/progress.csv"
    assert run["best"]["zip"] == "moved/runs/recon/seed_0_best.zip"
    for name in (run["path"], run["train_log"], run["best"]["zip"]):
        assert (tmp_path / name).is_file(), name


def test_evaluation_seeds_are_held_out_and_repeatable():
    first = bench.evaluate("random", "recon", 3, {"max_cycles": 30})
    again = bench.evaluate("random", "recon", 3, {"max_cycles": 30})
    assert first == again
    assert bench.EVAL_SEED >= 999 * 1000 + 1000  # training seeds: seed * 1000 + i, seed < 1000, i < 1000


def test_t_interval_matches_scipy():
    values = [0.2, 0.5, 0.9, 0.4]
    mean, half = bench.t_interval(values)
    low, high = stats.t.interval(0.95, len(values) - 1, loc=np.mean(values), scale=stats.sem(values))
    assert mean == pytest.approx(np.mean(values)) and half == pytest.approx((high - low) / 2)
    mean, half = bench.t_interval([0.3])
    assert mean == 0.3 and np.isnan(half)


def test_hyperparameter_parser():
    parsed = bench.parse_hyperparams(["learning_rate:1e-3", "gamma:0.995", "policy_kwargs:dict(value_norm=True)"])
    assert parsed == {"learning_rate": 1e-3, "gamma": 0.995, "policy_kwargs": {"value_norm": True}}
    assert bench.parse_hyperparams(["learning_rate:lin_1e-3"]) == {"learning_rate": "lin_1e-3"}
    with pytest.raises(ValueError, match="key:value"):
        bench.parse_hyperparams(["gamma"])
    with pytest.raises(ValueError, match="not a Python literal"):
        bench.parse_hyperparams(["policy_kwargs:__import__('os')"])


def test_linear_schedules_like_the_zoo():
    settings = bench.with_schedules({"learning_rate": "lin_1e-3", "gamma": 0.99})
    assert settings["gamma"] == 0.99
    schedule = settings["learning_rate"]
    assert schedule(1.0) == pytest.approx(1e-3) and schedule(0.25) == pytest.approx(2.5e-4) and schedule(0.0) == 0.0
    with pytest.raises(ValueError, match="lin_"):
        bench.with_schedules({"learning_rate": "1e-3"})


def _stop_at_evaluation(monkeypatch, call: int):
    """Make the benchmark's ``call``-th evaluation raise KeyboardInterrupt (a run stopped there); return the real
    ``evaluate`` to put back."""
    evaluate, calls = bench.evaluate, []

    def interrupted(*args, **kwargs):
        calls.append(1)
        if len(calls) == call:
            raise KeyboardInterrupt
        return evaluate(*args, **kwargs)

    monkeypatch.setattr(bench, "evaluate", interrupted)
    return evaluate


def test_an_interrupted_run_resumes_from_its_last_evaluation_point(tmp_path, monkeypatch):
    path = tmp_path / "recon" / "seed_0.json"
    task = {
        "level": "recon",
        "seed": 0,
        "budget": 384,
        "eval_every": 128,
        "eval_episodes": 1,
        "n_envs": 2,
        "hyperparams": {"n_steps": 64, "batch_size": 64, "learning_rate": "lin_1e-3", "policy_kwargs": {"d_model": 16}},
        "env_kwargs": {"max_cycles": 40},
        "path": str(path),
    }
    evaluate = _stop_at_evaluation(monkeypatch, 5)  # the point at 256 team-steps: the last checkpoint is at 128
    with pytest.raises(KeyboardInterrupt):
        bench.train_run(task)
    checkpoint, progress = bench._checkpoint_paths(path)
    assert checkpoint.is_file() and not path.exists()
    before = json.loads(progress.read_text())["curve"]
    assert [row["team_steps"] for row in before] == [0, 128]

    monkeypatch.setattr(bench, "evaluate", evaluate)
    bench._run_and_store(task)
    record = json.loads(path.read_text())
    assert [row["team_steps"] for row in record["curve"]] == [0, 128, 256, 384]
    assert record["curve"][:2] == before and record["resumed_at"] == [128]
    assert not checkpoint.exists() and not progress.exists()
    # The linear schedule goes on over the whole budget: after the first rollout of the resumed part
    # (256 team-steps done of 384) the learning rate is 1e-3 · (1 − 256/384), not restarted.
    log = (path.parent / "seed_0_train" / "resumed_at_128" / "progress.csv").read_text().splitlines()
    header, first = log[0].split(","), log[1].split(",")
    rates = [
        float(row.split(",")[header.index("train/learning_rate")])
        for row in log[1:]
        if row.split(",")[header.index("train/learning_rate")]
    ]
    assert rates[0] == pytest.approx(1e-3 * (1 - 256 / 384))
    assert int(float(first[header.index("time/total_timesteps")])) >= 256


def test_a_warm_started_run_clones_the_scripted_policy_first(tmp_path):
    runs, out = tmp_path / "runs", tmp_path / "page.md"
    argv = ["--budget", "128", "--eval-every", "128", "--eval-episodes", "1", "--n-envs", "2", "--max-cycles", "40"]
    argv += ["--seeds", "0", "--runs", str(runs), "--out", str(out), "--warm-start", "2", "--warm-start-epochs", "3"]
    argv += ["--hyperparams", "n_steps:64", "batch_size:64", "policy_kwargs:dict(d_model=16)"]
    task = {
        "level": "recon",
        "seed": 0,
        "budget": 128,
        "eval_every": 128,
        "eval_episodes": 1,
        "n_envs": 2,
        "hyperparams": {"n_steps": 64, "batch_size": 64, "policy_kwargs": {"d_model": 16}},
        "env_kwargs": {"max_cycles": 40},
        "path": str(runs / "recon" / "seed_0.json"),
        "warm_start": {"episodes": 2, "epochs": 3},
    }
    bench._run_and_store(task)
    record = json.loads((runs / "recon" / "seed_0.json").read_text())
    result = record["warm_start_result"]
    # two scripted episodes of at most 40 steps on seeds 2 and 3 (beside the env seeds 0 and 1)
    assert result["episodes"] == 2 and 2 <= result["team_steps"] <= 80 and 0.0 <= result["accuracy"] <= 1.0
    assert bench.same_settings(record, task) and not bench.same_settings(record, {**task, "warm_start": None})
    bench.main([*argv, "--render-only"])
    page = out.read_text()
    assert "warm start (beyond the paper)" in page and "this verdict does not decide it" in page


def test_a_dagger_warm_start_adds_rounds_on_further_training_seeds(tmp_path):
    runs, out = tmp_path / "runs", tmp_path / "page.md"
    argv = ["--budget", "64", "--eval-every", "64", "--eval-episodes", "1", "--n-envs", "2", "--max-cycles", "30"]
    argv += ["--seeds", "0", "--workers", "1", "--runs", str(runs), "--out", str(out)]
    argv += ["--warm-start", "2", "--warm-start-epochs", "2", "--dagger-rounds", "2", "--dagger-episodes", "1"]
    argv += ["--hyperparams", "n_steps:32", "batch_size:32", "policy_kwargs:dict(d_model=16)"]
    bench.main(argv)
    record = json.loads((runs / "recon" / "seed_0.json").read_text())
    assert record["warm_start"] == {"episodes": 2, "epochs": 2, "dagger_rounds": 2, "dagger_episodes": 1}
    result = record["warm_start_result"]
    rounds = result["dagger"]
    assert [r["round"] for r in rounds] == [1, 2] and all(r["episodes"] == 1 for r in rounds)
    # each round's clone episode is a full 30-step recon episode (recon ends early only on success), appended
    assert rounds[0]["aggregate"] == result["team_steps"] + rounds[0]["team_steps"]
    assert rounds[1]["aggregate"] == rounds[0]["aggregate"] + rounds[1]["team_steps"]
    assert result["accuracy"] == rounds[-1]["accuracy"] and "accuracy_before_dagger" in result
    page = out.read_text()
    assert "2 DAgger rounds of 1 episodes" in page and "this verdict does not decide it" in page


def _pickle_the_schedule_as_a_benchmark_worker_did(path):
    """Save the zip again with its learning-rate schedule pickled as ``__mp_main__.LinearSchedule``: what runs made
    in the benchmark's worker processes stored before the class moved to ``sb3_ma2dbt.common.schedules``."""
    import sys
    import types

    from stable_baselines3.common.utils import FloatSchedule

    from sb3_ma2dbt import MA2DBT

    model = MA2DBT.load(path, device="cpu")
    fake = types.ModuleType("__mp_main__")
    stale = type("LinearSchedule", (), {"__init__": lambda self, x: setattr(self, "initial", x)})
    stale.__call__ = lambda self, progress: self.initial * progress
    stale.__module__ = fake.__name__
    fake.LinearSchedule = stale
    before = sys.modules.get("__mp_main__")
    sys.modules["__mp_main__"] = fake
    try:
        model.learning_rate = stale(1e-3)
        model.lr_schedule = FloatSchedule(model.learning_rate)
        model.save(path)
    finally:
        if before is None:
            del sys.modules["__mp_main__"]
        else:
            sys.modules["__mp_main__"] = before
    with pytest.warns(UserWarning, match="Could not deserialize object learning_rate"):
        MA2DBT.load(path, device="cpu")


def test_a_finished_run_exports_to_the_zoo_layout_that_evaluate_reads(tmp_path):
    """``--export``: the run's zip and a config in ``<folder>/ma2dbt/EscortEnv-v0_<n>/``; its command trains nothing
    new (the same settings); ``python -m sb3_ma2dbt.evaluate --algo ma2dbt -f <folder>`` plays it on its env."""

    import yaml

    from sb3_ma2dbt import evaluate

    runs, agents = tmp_path / "runs", tmp_path / "agents"
    record_path = runs / "recon" / "seed_0.json"
    hyperparams = {
        "n_steps": 32,
        "batch_size": 32,
        "learning_rate": "lin_1e-3",
        "policy_kwargs": {"d_model": 16, "value_norm": True},
        "gamma": 0.995,
    }
    task = {
        "level": "recon",
        "seed": 0,
        "budget": 64,
        "eval_every": 64,
        "eval_episodes": 1,
        "n_envs": 2,
        "hyperparams": hyperparams,
        "env_kwargs": {"max_cycles": 30},
        "path": str(record_path),
        "warm_start": {"episodes": 1, "epochs": 1},
    }
    bench._run_and_store(task)
    _pickle_the_schedule_as_a_benchmark_worker_did(record_path.with_suffix(".zip"))
    stamp = record_path.stat().st_mtime_ns
    with pytest.raises(SystemExit):  # a run that does not exist is one error line
        bench.main(["--runs", str(runs), "--seeds", "7", "--export", str(agents)])
    bench.main(["--runs", str(runs), "--seeds", "0", "--export", str(agents)])
    bench.main(["--runs", str(runs), "--seeds", "0", "--export", str(agents)])
    run = agents / "ma2dbt" / "EscortEnv-v0_2"  # the second export is the next run, as the zoo numbers them
    from sb3_ma2dbt import MA2DBT

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # every saved object loads, the schedules included
        exported = MA2DBT.load(run / "EscortEnv-v0.zip", device="cpu")
    with pytest.warns(UserWarning, match="Could not deserialize"):  # the stale schedule: weights load all the same
        source = MA2DBT.load(record_path.with_suffix(".zip"), device="cpu")
    assert exported.learning_rate(0.5) == pytest.approx(5e-4) and exported.lr_schedule(0.25) == pytest.approx(2.5e-4)
    assert type(exported.learning_rate).__module__ == "sb3_ma2dbt.common.schedules"
    for name, value in source.policy.state_dict().items():
        assert th.equal(exported.policy.state_dict()[name], value), name
    with open(run / "EscortEnv-v0" / "config.yml") as f:
        config = dict(yaml.load(f, Loader=yaml.UnsafeLoader))
    assert config["env_kwargs"] == {"max_cycles": 30, "level": "recon"} and config["n_timesteps"] == 64
    assert config["learning_rate"] == "lin_1e-3" and config["policy_kwargs"] == "dict(d_model=16, value_norm=True)"
    train, export = (run / "EscortEnv-v0" / "command.txt").read_text().splitlines()
    assert shlex.split(export)[3:] == ["--runs", str(runs), "--levels", "recon", "--seeds", "0", "--export", str(agents)]
    again = shlex.split(train)[3:]
    assert bench.parse_hyperparams(again[again.index("--hyperparams") + 1 : again.index("--warm-start")]) == hyperparams
    bench.main([*again, "--out", str(tmp_path / "again.md")])  # the same settings: the finished run is kept
    assert record_path.stat().st_mtime_ns == stamp
    evaluate.main(["--env", "EscortEnv-v0", "--algo", "ma2dbt", "-f", str(agents), "-n", "1", "-o", str(tmp_path / "ev")])
    table = json.loads((tmp_path / "ev.json").read_text())
    (row,) = table["rows"]
    assert row["env_kwargs"] == {"max_cycles": 30, "level": "recon"}


def test_env_kwargs_reach_training_evaluation_the_record_and_the_command(tmp_path):
    runs, out = tmp_path / "runs", tmp_path / "page.md"
    argv = [*TINY, "--seeds", "0", "--workers", "1", "--runs", str(runs), "--out", str(out)]
    argv += ["--env-kwargs", "reward_loss:0.5"]
    argv += ["--hyperparams", "n_steps:64", "batch_size:64", "policy_kwargs:dict(d_model=16)"]
    bench.main(argv)
    record = json.loads((runs / "recon" / "seed_0.json").read_text())
    assert record["env_kwargs"] == {"max_cycles": 40, "reward_loss": 0.5}
    assert "--env-kwargs reward_loss:0.5" in bench.run_command(record, runs)
    assert "'reward_loss': 0.5" in out.read_text()
    stamp = (runs / "recon" / "seed_0.json").stat().st_mtime_ns
    bench.main([*shlex.split(bench.run_command(record, runs))[3:], "--out", str(out)])  # same settings: kept
    assert (runs / "recon" / "seed_0.json").stat().st_mtime_ns == stamp
    # the references play the given env: the same scripted episodes, the recon reward weighted 0 instead of 1
    plain = bench.evaluate_scripted("recon", 2, {"max_cycles": 300})
    unrewarded = bench.evaluate_scripted("recon", 2, {"max_cycles": 300, "reward_recon": 0.0})
    assert plain["located_radars"] == unrewarded["located_radars"] and sum(plain["located_radars"]) > 0
    assert np.allclose(np.subtract(plain["return"], unrewarded["return"]), plain["located_radars"], atol=1e-3)


@pytest.mark.parametrize(
    ("items", "message"),
    [
        (["reward_lss:1"], "reward_lss"),
        (["level:'jam3'"], "--levels"),
        (["max_cycles:10"], "--max-cycles"),
        (["reward_loss"], "key:value"),
    ],
)
def test_bad_env_kwargs_are_one_error_before_anything_trains(tmp_path, capsys, items, message):
    with pytest.raises(SystemExit):
        bench.main([*TINY, "--runs", str(tmp_path / "runs"), "--env-kwargs", *items])
    assert message in capsys.readouterr().err and not (tmp_path / "runs").exists()


VALIDATED_TASK = {
    "level": "recon",
    "seed": 0,
    "budget": 384,
    "eval_every": 128,
    "eval_episodes": 2,
    "n_envs": 2,
    "hyperparams": {"n_steps": 64, "batch_size": 64, "learning_rate": 3e-3, "policy_kwargs": {"d_model": 16}},
    "env_kwargs": {"max_cycles": 40},
}


def test_best_point_is_the_first_best_validation_score():
    curve = [{"validation": {"success": v, "completion": 1 - v}} for v in (0.1, 0.5, 0.3, 0.5, 0.2)]
    assert bench.best_point(curve, "recon") == 1  # two 0.5s: the earlier one, as the zoo's best_model
    assert bench.best_point(curve, "full") == 0  # full's goal metric is completion
    assert bench.VALIDATION_SEED >= bench.EVAL_SEED + 1_000_000  # beyond every evaluation seed


def test_validation_keeps_the_best_point_without_changing_training(tmp_path, monkeypatch):
    """The validation episodes choose a checkpoint and leave the run's trajectory as it was; the kept zip is the
    chosen point's policy (its held-out evaluation repeats that point's curve row)."""
    from sb3_ma2dbt import MA2DBT

    # at 40 cycles no recon episode succeeds, so choose on the return, which varies from point to point
    monkeypatch.setitem(bench.GOALS, "recon", ("return", 0.8, 300_000))
    plain_path = tmp_path / "plain" / "recon" / "seed_0.json"
    bench._run_and_store({**VALIDATED_TASK, "path": str(plain_path)})
    plain = json.loads(plain_path.read_text())
    path = tmp_path / "validated" / "recon" / "seed_0.json"
    bench._run_and_store({**VALIDATED_TASK, "validation_episodes": 3, "path": str(path)})
    record = json.loads(path.read_text())
    for ours, theirs in zip(record["curve"], plain["curve"], strict=True):
        assert ours["sampled"] == theirs["sampled"] and ours["deterministic"] == theirs["deterministic"]
    scores = [row["validation"]["return"] for row in record["curve"]]
    assert len(set(scores)) > 1, "the validation scores should differ between points for this test to choose"
    chosen = record["best"]["point"]
    assert scores[chosen] == max(scores) and scores.index(max(scores)) == chosen
    best = MA2DBT.load(record["best"]["zip"], device="cpu")
    assert best.num_timesteps == record["curve"][chosen]["team_steps"] == record["best"]["team_steps"]
    th.manual_seed(bench.EVAL_SEED)
    again = bench.evaluate(best, "recon", 2, {"max_cycles": 40})
    assert {key: float(np.mean(v)) for key, v in again.items()} == record["curve"][chosen]["sampled"]
    assert "--validation-episodes 3" in bench.run_command(record, tmp_path / "validated")
    # --export-best puts the chosen point, not the final policy, into the zoo layout
    agents = tmp_path / "agents"
    bench.main(["--runs", str(tmp_path / "validated"), "--seeds", "0", "--export", str(agents), "--export-best"])
    exported = MA2DBT.load(agents / "ma2dbt" / "EscortEnv-v0_1" / "EscortEnv-v0.zip", device="cpu")
    assert exported.num_timesteps == record["best"]["team_steps"]
    for name, value in best.policy.state_dict().items():
        assert th.equal(exported.policy.state_dict()[name], value), name
    command = (agents / "ma2dbt" / "EscortEnv-v0_1" / "EscortEnv-v0" / "command.txt").read_text()
    assert command.rstrip().endswith("--export-best")
    with pytest.raises(SystemExit):  # a run without validation has no best point to export
        bench.main(["--runs", str(tmp_path / "plain"), "--seeds", "0", "--export", str(agents), "--export-best"])


def test_a_run_stopped_before_its_best_copy_makes_it_on_resume(tmp_path, monkeypatch):
    """Stopped between the record that names a point best and that point's copy: the resumed run copies it."""
    from sb3_ma2dbt import MA2DBT

    monkeypatch.setitem(bench.GOALS, "recon", ("return", 0.8, 300_000))
    monkeypatch.setattr(bench, "best_point", lambda curve, level: len(curve) - 1 if len(curve) <= 2 else 1)
    path = tmp_path / "recon" / "seed_0.json"
    task = {**VALIDATED_TASK, "validation_episodes": 2, "path": str(path)}
    copy, copies = bench._copy_whole, []

    def stopped(source, dest):
        copies.append(1)
        if len(copies) == 2:  # the point at 128 is best, its record is written, its copy is not
            raise KeyboardInterrupt
        copy(source, dest)

    monkeypatch.setattr(bench, "_copy_whole", stopped)
    with pytest.raises(KeyboardInterrupt):
        bench.train_run(task)
    best_zip = path.with_name("seed_0_best.zip")
    assert MA2DBT.load(best_zip, device="cpu").num_timesteps == 0  # still the copy of the point before
    monkeypatch.setattr(bench, "_copy_whole", copy)
    bench._run_and_store(task)
    record = json.loads(path.read_text())
    assert record["resumed_at"] == [128] and record["best"]["team_steps"] == 128
    assert MA2DBT.load(best_zip, device="cpu").num_timesteps == 128
    assert not list(tmp_path.rglob(".*partial*"))


def test_the_page_reports_the_validated_choice_beside_the_final_policy(tmp_path):
    runs, out = tmp_path / "runs", tmp_path / "page.md"
    argv = [*TINY, "--seeds", "0", "1", "--workers", "1", "--runs", str(runs), "--out", str(out)]
    argv += ["--validation-episodes", "2", "--hyperparams", "n_steps:64", "batch_size:64", "policy_kwargs:dict(d_model=16)"]
    bench.main(argv)
    page = out.read_text()
    table = [line for line in page.splitlines() if line.startswith("|")]
    assert any(line.startswith("| MA2DBT, sampled, best on validation | 0k/0k |") for line in table)
    assert "Best checkpoint per seed, chosen on 2 validation episodes (seeds 3,000,000 + j" in page
    assert "Measured (the best checkpoint on validation seeds, held-out evaluation)" in page
    assert (runs / "recon" / "seed_1_best.zip").is_file()


def test_curriculum_stages_parse_and_bad_ones_are_refused():
    assert bench.parse_stage("recon:max_steps=200000,threshold=0.8,window=16") == {
        "level": "recon", "max_steps": 200_000, "threshold": 0.8, "window": 16,
    }  # fmt: skip
    assert bench.parse_stage("full") == {"level": "full"}
    assert bench.parse_stage("jam3:threshold=0.5,metric=completion")["metric"] == "completion"
    assert bench._stage_text(bench.parse_stage("recon:max_steps=5,window=3")) == "recon:max_steps=5,window=3"
    for text, message in (
        ("jam4", "unknown level"),
        ("recon:steps=5", "unknown key 'steps'"),
        ("recon:max_steps", "is not key=value"),
        ("recon:window=0", "window must be >= 1"),
    ):
        with pytest.raises(ValueError, match=message):
            bench.parse_stage(text)


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--levels", "recon", "--curriculum", "recon:max_steps=64", "full"], "pass --levels full"),
        (["--levels", "full", "--curriculum", "recon:max_steps=64", "full", "--warm-start", "2"], "do not go together"),
        (["--levels", "full", "--curriculum", "recon:max_step=64", "full"], "unknown key 'max_step'"),
    ],
)
def test_bad_curriculum_commands_are_one_error_before_anything_trains(tmp_path, capsys, extra, message):
    with pytest.raises(SystemExit):
        bench.main([*TINY, "--runs", str(tmp_path / "runs"), "--out", str(tmp_path / "p.md"), *extra])
    assert message in capsys.readouterr().err
    assert not (tmp_path / "runs").exists()


def _curriculum_task(path):
    return {
        "level": "full",
        "seed": 0,
        "budget": 256,
        "eval_every": 64,
        "eval_episodes": 1,
        "n_envs": 2,
        "hyperparams": {"n_steps": 32, "batch_size": 64, "policy_kwargs": {"d_model": 16}},
        "env_kwargs": {"max_cycles": 30},
        "path": str(path),
        "curriculum": [{"level": "recon", "max_steps": 64}, {"level": "jam3", "max_steps": 64}, {"level": "full"}],
    }


def test_a_curriculum_run_trains_through_the_levels_evaluated_on_the_last(tmp_path):
    from sb3_ma2dbt import MA2DBT

    task = _curriculum_task(tmp_path / "full" / "seed_0.json")
    bench._run_and_store(task)
    record = json.loads((tmp_path / "full" / "seed_0.json").read_text())
    # rollouts of 2 × 32 = 64 team-steps: each stage of 64 ends at the rollout end that reaches it
    assert record["curriculum_history"] == [[0, "recon"], [64, "jam3"], [128, "full"]]
    # the point at 64 is taken inside the last recon rollout; the one at 128 inside the jam3 one
    assert [(row["team_steps"], row["stage"]) for row in record["curve"]] == [
        (0, "recon"), (64, "recon"), (128, "jam3"), (192, "full"), (256, "full"),
    ]  # fmt: skip
    model = MA2DBT.load(tmp_path / "full" / "seed_0.zip", device="cpu")
    assert model.action_space.nvec.tolist() == [5, 3, 3, 7, 4, 3] * model.observation_space.shape[0]
    assert "--curriculum recon:max_steps=64 jam3:max_steps=64 full" in bench.run_command(record, tmp_path)
    page = bench.render([record], {"full": {"random": _refs(), "scripted": _refs()}}, ["--levels", "full"], tmp_path / "p.md")
    assert "**curriculum** `recon:max_steps=64 jam3:max_steps=64 full`" in page
    assert "seed 0: recon from 0, jam3 from 64, full from 128" in page


def _refs():
    return {key: [0.0] for key in bench.METRICS}


def test_an_interrupted_curriculum_run_resumes_in_its_stage(tmp_path, monkeypatch):
    """Stopped at the point of 128 team-steps (the last checkpoint is at 64, inside recon's last rollout), the
    resumed run switches to jam3 at once, and its stages start where an uninterrupted run's do."""
    path = tmp_path / "full" / "seed_0.json"
    task = _curriculum_task(path)
    evaluate = _stop_at_evaluation(monkeypatch, 5)
    with pytest.raises(KeyboardInterrupt):
        bench.train_run(task)
    _, progress = bench._checkpoint_paths(path)
    assert json.loads(progress.read_text())["curriculum_state"] == {"stage": 0, "stage_start": 0, "history": [[0, "recon"]]}
    monkeypatch.setattr(bench, "evaluate", evaluate)
    bench._run_and_store(task)
    record = json.loads(path.read_text())
    assert record["resumed_at"] == [64]
    assert record["curriculum_history"] == [[0, "recon"], [64, "jam3"], [128, "full"]]
    assert [row["stage"] for row in record["curve"]] == ["recon", "recon", "jam3", "full", "full"]


def test_the_goal_sentence_tells_a_shorter_run_from_a_miss():
    refs = {"scripted": {"completion": [1.0, 1.0]}, "random": {"completion": [0.0, 0.0]}}
    low = {"completion": [0.05, 0.07, 0.06]}  # mean 0.06, t half-width 0.025: the interval is far below 0.80
    short = bench._goal_line("jam6", low, refs, 300_000)
    assert "**not reached** at 15% of the goal's budget, 0.74 below it" in short and "missed" not in short
    assert "**missed** by 0.74" in bench._goal_line("jam6", low, refs, 2_000_000)
    high = {"completion": [0.95, 0.97, 0.96]}
    assert "**met**" in bench._goal_line("jam6", high, refs, 300_000)  # reached within a shorter budget: met
    wide = {"completion": [0.2, 0.9, 0.5]}
    assert "not decided: the interval" in bench._goal_line("jam6", wide, refs, 300_000)


def test_runs_trained_elsewhere_join_a_page_through_its_json(tmp_path, capsys):
    """Seeds trained on two machines (two runs folders) render as one page; mismatched settings are refused."""
    settings = [*TINY, "--budget", "128", "--workers", "1", "--hyperparams", "n_steps:64", "batch_size:64"]
    settings += ["policy_kwargs:dict(d_model=16)"]
    bench.main([*settings, "--seeds", "0", "--runs", str(tmp_path / "a"), "--out", str(tmp_path / "a.md")])
    first = json.loads((tmp_path / "a.json").read_text())["runs"][0]
    assert first["trained_on"].endswith(f"cores, {bench.datetime.date.today()}")
    argv = [*settings, "--seeds", "0", "1", "--runs", str(tmp_path / "b"), "--out", str(tmp_path / "b.md")]
    bench.main([*argv, "--records-from", str(tmp_path / "a.json")])
    assert not (tmp_path / "b" / "recon" / "seed_0.zip").exists()  # imported, not trained again
    assert (tmp_path / "b" / "recon" / "seed_1.zip").is_file()
    runs = {r["seed"]: r for r in json.loads((tmp_path / "b.json").read_text())["runs"]}
    assert runs[0]["curve"] == first["curve"] and runs[0]["imported_from"] == str(tmp_path / "a.json")
    assert runs[0]["path"] == str(tmp_path / "b" / "recon" / "seed_0.json") and "imported_from" not in runs[1]
    page = (tmp_path / "b.md").read_text()
    assert "Training seeds [0, 1]" in page and f"seed 0 from {tmp_path / 'a.json'} (trained on " in page
    command = page.split("(this page: `", 1)[1].split("`).", 1)[0]
    assert shlex.split(command) == ["python", "-m", "sb3_ma2dbt.benchmarks.escort_learning", *argv]
    # the folder's own record wins over a page's; another budget is one error naming it
    bench.main([*argv, "--render-only", "--records-from", str(tmp_path / "b.json")])
    with pytest.raises(SystemExit):
        bench.main([*argv, "--budget", "256", "--runs", str(tmp_path / "c"), "--records-from", str(tmp_path / "a.json")])
    assert "run (recon, seed 0) has other settings (budget: 128 there, 256 here)" in capsys.readouterr().err
    assert not (tmp_path / "c").exists()
