"""The RL Zoo workflow: configs, registration, samplers, train / enjoy / evaluate / record_video / -optimize, bad input.

The commands run for real on tiny budgets: as subprocesses (``python -m sb3_ma2dbt.<command>``) where the exit
status and the output streams are the point, in-process through ``main(argv)`` elsewhere (one import, much
faster). Every run writes real files under ``tmp_path``.
"""

from __future__ import annotations

import csv
import json
import os
import re
import shutil
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch as th
import yaml

# The zoo extra is part of the README's test install (pip install -e ".[tests,zoo]"): a missing package fails here.
import optuna
from rl_zoo3 import hyperparams_opt
from rl_zoo3 import utils as zoo_utils

import envs
from sb3_ma2dbt import enjoy, evaluate, record_video, registry, train, zoo
from sb3_ma2dbt.zoo import ALGORITHMS, ZooInputError, build_model

th.set_num_threads(1)
REPO = Path(__file__).resolve().parent.parent
ENV = "CoordinationGame-v0"
REGISTERED = zoo.register()
#: ``-params`` of a tiny training run of each algorithm (IPPO: 1 copy x 2 agents = 2 slots).
TINY: dict[str, list[str]] = {name: entry.zoo_params() for name, entry in registry.ALGORITHMS.items()}
#: Every algorithm of the package (all must register: see test_every_algorithm_registers).
ALGO_PARAMS = list(ALGORITHMS)


def test_every_algorithm_registers():
    assert sorted(REGISTERED) == sorted(ALGORITHMS), zoo.UNAVAILABLE


def _cli(module: str, *args: str, cwd: Path, timeout: float = 300) -> subprocess.CompletedProcess:
    """Run ``python -m sb3_ma2dbt.<module> args`` in ``cwd``."""
    env = {**os.environ, "PYTHONPATH": str(REPO), "MPLBACKEND": "Agg"}
    env.pop("SB3_MA2DBT_TRACEBACK", None)
    return subprocess.run(
        [sys.executable, "-m", f"sb3_ma2dbt.{module}", *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def _one_line_error(main, argv: list[str], capsys: pytest.CaptureFixture, *needles: str) -> str:
    """Call ``main(argv)``: it must exit with status 1 and print exactly one ``error:`` line naming every needle."""
    capsys.readouterr()
    with pytest.raises(SystemExit) as excinfo:
        main(argv)
    assert excinfo.value.code == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert "error:" in err
    for needle in needles:
        assert needle in err, (needle, err)
    return err


def _train(algo: str, folder: Path, *extra: str, env: str = ENV) -> None:
    train.main(["--algo", algo, "--env", env, "-n", "32", "-f", str(folder), "--seed", "0", *extra, "-params", *TINY[algo]])


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One tiny run of every registered algorithm on the coordination game, with the evaluation callback on."""
    folder = tmp_path_factory.mktemp("zoo") / "logs"
    for algo in REGISTERED:
        _train(algo, folder, "--eval-freq", "16", "--eval-episodes", "1")
    return folder


# ---------------------------------------------------------------------------------------------- configs
@pytest.mark.parametrize("algo", ALGO_PARAMS)
def test_every_env_has_a_config_entry_that_builds(algo: str) -> None:
    """Each zoo_configs/<algo>.yml has one entry per env id, and each entry builds its model (a misspelt key fails)."""
    entries = yaml.safe_load(zoo.config_path(algo).read_text())
    assert set(entries) == set(envs.ENV_MODULES)
    for env_id, entry in entries.items():
        assert {"n_timesteps", "n_envs", "policy", "policy_kwargs", "env_kwargs"} <= set(entry), env_id
        assert entry["n_envs"] == 16 and entry["learning_rate"] == 1e-3  # the paper's settings
        assert entry["batch_size"] == 256
        model = build_model(algo, env_id, n_envs=1)
        assert isinstance(model, REGISTERED[algo])
        assert model.lr_schedule(1.0) == pytest.approx(1e-3)  # rl_zoo3 turns the float into a constant schedule
        model.env.close()
    assert entries["EscortEnv-v0"]["env_kwargs"] == {"max_cycles": 1000}
    if algo == "ma2dbt":
        assert entries["EscortEnv-v0"]["critic_learning_rate"] == 1e-4


def test_config_checks_name_the_bad_key(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """An unknown key, an unknown policy_kwargs key and a key the command line owns are errors naming them."""
    good = yaml.safe_load(zoo.config_path("ma2dbt").read_text())[ENV]
    cases = {
        "typo.yml": ({**good, "n_stpes": 8}, ["unknown key 'n_stpes'", "did you mean 'n_steps'"]),
        "policy.yml": ({**good, "policy_kwargs": "dict(d_modle=32)"}, ["unknown policy_kwargs key 'd_modle'", "'d_model'"]),
        "seed.yml": ({**good, "seed": 3}, ["'seed'", "--seed"]),
        "broken.yml": ({**good, "policy_kwargs": "dict(d_model=)"}, ["does not evaluate"]),
    }
    for name, (entry, needles) in cases.items():
        path = tmp_path / name
        path.write_text(yaml.safe_dump({ENV: entry}))
        with pytest.raises(ZooInputError) as excinfo:
            build_model("ma2dbt", ENV, config=path, n_envs=1)
        for needle in needles:
            assert needle in str(excinfo.value)
        assert str(path) in str(excinfo.value) and ENV in str(excinfo.value)
    # The same through the command line: one line, exit status 1, before any training.
    argv = ["--algo", "ma2dbt", "--env", ENV, "-conf", str(tmp_path / "typo.yml"), "-f", str(tmp_path / "logs")]
    _one_line_error(train.main, argv, capsys, "n_stpes")
    assert not (tmp_path / "logs").exists()


def test_ippo_config_rejects_env_arguments(tmp_path: Path) -> None:
    good = yaml.safe_load(zoo.config_path("ippo").read_text())[ENV]
    path = tmp_path / "ippo.yml"
    path.write_text(yaml.safe_dump({ENV: {**good, "n_copies": 4}}))
    with pytest.raises(ZooInputError, match=r"'n_copies'.*use n_envs"):
        build_model("ippo", ENV, config=path, n_envs=1)


# ---------------------------------------------------------------------------------------------- registration
def test_register_fills_rl_zoo_and_survives_a_broken_algorithm(monkeypatch: pytest.MonkeyPatch) -> None:
    for name in REGISTERED:
        assert zoo_utils.ALGOS[name] is REGISTERED[name]
        assert name in hyperparams_opt.HYPERPARAMS_SAMPLER and name in hyperparams_opt.HYPERPARAMS_CONVERTER
    monkeypatch.setitem(ALGORITHMS, "broken", "sb3_ma2dbt.no_such_module:Broken")
    registered = zoo.register()
    assert set(registered) == set(REGISTERED) and "broken" not in zoo_utils.ALGOS
    assert "No module named 'sb3_ma2dbt.no_such_module'" in zoo.UNAVAILABLE["broken"]
    with pytest.raises(ZooInputError, match=r"'broken' is not available here.*no_such_module"):
        zoo.check_algorithm("broken")
    zoo.UNAVAILABLE.pop("broken")


# ---------------------------------------------------------------------------------------------- samplers
@pytest.mark.parametrize("algo", ALGO_PARAMS)
def test_sampler_output_builds_and_converter_round_trips(algo: str) -> None:
    """Sampled hyperparameters build a model through the config checks; converting the trial's params gives them back."""
    sampler = hyperparams_opt.HYPERPARAMS_SAMPLER[algo]
    for seed in range(3):
        study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=seed))
        trial = study.ask()
        sampled = sampler(trial, 0, 2, {})
        converted = hyperparams_opt.HYPERPARAMS_CONVERTER[algo](trial.params)
        if algo != "ippo" and "n_steps" in sampled:  # ours cap a minibatch at one rollout; the trial keeps the raw draw
            assert sampled["batch_size"] <= sampled["n_steps"] * 2
            converted["batch_size"] = sampled["batch_size"]
        assert converted == sampled
        model = build_model(algo, ENV, n_envs=2, hyperparams=sampled)
        if algo.startswith("ma"):
            assert model.gamma == pytest.approx(sampled["gamma"])
        model.env.close()


def test_ma2dbt_sampler_covers_its_own_hyperparameters() -> None:
    from sb3_ma2dbt.ma2dbt.baselines import BASELINES

    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0))
    seen: dict[str, set] = {"baseline": set(), "block": set(), "decision_order": set()}
    for _ in range(40):
        sampled = hyperparams_opt.HYPERPARAMS_SAMPLER["ma2dbt"](study.ask(), 0, 16, {})
        assert {"critic_learning_rate", "clip_range", "learning_rate", "n_epochs", "ent_coef"} <= set(sampled)
        assert {"d_model", "n_blocks", "n_head", "block", "decision_order"} == set(sampled["policy_kwargs"])
        seen["baseline"].add(sampled["baseline"])
        seen["block"].add(sampled["policy_kwargs"]["block"])
        seen["decision_order"].add(sampled["policy_kwargs"]["decision_order"])
    assert seen == {"baseline": set(BASELINES), "block": {"delight", "vanilla"}, "decision_order": {"agent", "action"}}
    # A preset keeps what defines its row.
    mat = hyperparams_opt.HYPERPARAMS_SAMPLER["mat"](study.ask(), 0, 16, {})
    assert "baseline" not in mat and not {"block", "decision_order"} & set(mat["policy_kwargs"])


# ---------------------------------------------------------------------------------------------- end to end
def test_train_enjoy_evaluate_record_as_commands(tmp_path: Path) -> None:
    """The four commands as subprocesses: files on disk, exit status 0, the outputs they promise."""
    result = _cli(
        "train",
        "--algo",
        "ma2dbt",
        "--env",
        ENV,
        "-n",
        "32",
        "-f",
        "logs",
        "--seed",
        "1",
        "--eval-freq",
        "16",
        "--eval-episodes",
        "1",
        "-params",
        *TINY["ma2dbt"],
        cwd=tmp_path,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    run = tmp_path / "logs" / "ma2dbt" / f"{ENV}_1"
    assert (run / f"{ENV}.zip").is_file() and (run / "evaluations.npz").is_file()
    saved = yaml.load((run / ENV / "config.yml").read_text(), Loader=yaml.UnsafeLoader)
    assert saved["n_envs"] == 2 and saved["n_steps"] == 8 and "delight" in saved["policy_kwargs"]

    result = _cli("enjoy", "--algo", "ma2dbt", "--env", ENV, "--no-render", "-n", "17", cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-2000:]
    assert "2 Episodes" in result.stdout and "Mean reward" in result.stdout

    result = _cli("evaluate", "--algo", "ma2dbt", "--env", ENV, "-n", "3", cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-2000:]
    table = (tmp_path / "logs" / f"evaluation_{ENV}.md").read_text()
    assert f"| ma2dbt {ENV}_1 |" in table and "decision time (ms)" in table and table in result.stdout + "\n"
    document = json.loads((tmp_path / "logs" / f"evaluation_{ENV}.json").read_text())
    assert [e["seed"] for e in document["rows"][0]["per_episode"]] == [10_000, 10_001, 10_002]

    result = _cli(
        "record_video", "--scripted", "--env", "EscortEnv-v0", "--env-kwargs", "max_cycles:5", "-o", "videos", cwd=tmp_path
    )
    assert result.returncode == 0, result.stderr[-2000:]
    assert "(6 frames" in result.stdout and (tmp_path / "videos" / "scripted-EscortEnv-v0-seed0.mp4").stat().st_size > 0


def test_bad_algorithm_is_one_line_and_exit_status_1(tmp_path: Path) -> None:
    result = _cli("train", "--algo", "ma2dbtt", "--env", ENV, cwd=tmp_path)
    assert result.returncode == 1
    assert result.stderr.strip() == (
        "sb3-ma2dbt-train: error: unknown algorithm 'ma2dbtt' (did you mean 'ma2dbt'?); this package's: "
        + ", ".join(REGISTERED)
        + "; rl_zoo3's: "
        + ", ".join(name for name in zoo_utils.ALGOS if name not in ALGORITHMS)
    )
    assert not (tmp_path / "logs").exists()


@pytest.mark.parametrize("algo", ALGO_PARAMS)
def test_each_algorithm_trains_enjoys_and_reloads(algo: str, runs: Path, capsys: pytest.CaptureFixture) -> None:
    run = runs / algo / f"{ENV}_1"
    assert (run / f"{ENV}.zip").is_file() and (run / "best_model.zip").is_file()
    saved = yaml.load((run / ENV / "config.yml").read_text(), Loader=yaml.UnsafeLoader)
    assert saved["n_timesteps"] == yaml.safe_load(zoo.config_path(algo).read_text())[ENV]["n_timesteps"]
    name, model = evaluate.load_model(run / f"{ENV}.zip")
    assert name == algo and type(model) is REGISTERED[algo]
    if algo == "ippo":  # trained over SuperSuit's VecEnv: one slot per agent, per-agent observations
        assert model.n_envs == 2 and model.observation_space.shape == (5,)
    else:
        assert model.observation_space.shape == (2, 5)
    capsys.readouterr()
    enjoy.main(["--algo", algo, "--env", ENV, "-f", str(runs), "--no-render", "-n", "9"])
    assert "Episode Reward" in capsys.readouterr().out


def test_evaluate_several_policies_and_refuse_a_wrong_algorithm(runs: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "table"
    evaluate.main(["--env", ENV, "--algo", *REGISTERED, "-f", str(runs), "-n", "2", "-o", str(out)])
    document = json.loads(out.with_suffix(".json").read_text())
    assert [row["algo"] for row in document["rows"]] == list(REGISTERED)
    for row in document["rows"]:
        returns = [e["return"] for e in row["per_episode"]]
        assert row["summary"]["return"]["mean"] == pytest.approx(np.mean(returns))
        assert row["summary"]["return"]["std"] == pytest.approx(np.std(returns, ddof=1))  # the sample std
        assert row["summary"]["length"]["mean"] == 8 and row["summary"]["decision_time"]["mean"] > 0
    with open(out.with_suffix(".csv")) as f:
        rows = list(csv.DictReader(f))
    assert [r["algo"] for r in rows] == list(REGISTERED) and "decision_time_mean" in rows[0]
    assert out.with_suffix(".md").read_text().count("\n| ") == len(REGISTERED) + 1  # header + one row per policy

    # Zips by path: the algorithm is read from each zip; deterministic evaluation repeats itself.
    zips = [str(runs / a / f"{ENV}_1" / f"{ENV}.zip") for a in REGISTERED]
    evaluate.main(["--env", ENV, "--zip", *zips, "-n", "2", "-o", str(tmp_path / "zips")])
    again = json.loads((tmp_path / "zips.json").read_text())
    assert [r["summary"]["return"] for r in again["rows"]] == [r["summary"]["return"] for r in document["rows"]]

    if {"ma2dbt", "mat"} <= set(REGISTERED):
        mat_zip = runs / "mat" / f"{ENV}_1" / f"{ENV}.zip"
        argv = ["--env", ENV, "--algo", "ma2dbt", "--zip", str(mat_zip), "-n", "1", "-o", str(tmp_path / "x")]
        _one_line_error(
            evaluate.main, argv, capsys, "was saved by sb3_ma2dbt.ma2dbt.presets.MAT", "not by ma2dbt", "--algo mat"
        )
        # The same zip put in a ma2dbt run folder.
        fake = runs / "ma2dbt" / f"{ENV}_9"
        fake.mkdir()
        shutil.copy(mat_zip, fake / f"{ENV}.zip")
        argv = ["--env", ENV, "--algo", "ma2dbt", "-f", str(runs), "--exp-id", "9", "-n", "1", "-o", str(tmp_path / "x")]
        _one_line_error(evaluate.main, argv, capsys, "not by ma2dbt")
        _one_line_error(
            enjoy.main,
            ["--algo", "ma2dbt", "--env", ENV, "-f", str(runs), "--exp-id", "9", "--no-render"],
            capsys,
            "not by sb3_ma2dbt.ma2dbt.ma2dbt.MA2DBT",
        )
        shutil.rmtree(fake)


def test_bad_inputs_are_one_line_errors(runs: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    empty = tmp_path / "empty"
    empty.mkdir()
    garbage = tmp_path / "garbage.zip"
    garbage.write_bytes(b"not a zip")
    _one_line_error(
        train.main,
        ["--algo", "ma2dbt", "--env", "CoordinationGam-v0"],
        capsys,
        "unknown env 'CoordinationGam-v0'",
        "did you mean 'CoordinationGame-v0'",
    )
    _one_line_error(
        evaluate.main, ["--env", ENV, "--algo", "ma2dbt", "-f", str(empty)], capsys, "no run of ma2dbt", str(empty)
    )
    _one_line_error(enjoy.main, ["--algo", "ma2dbt", "--env", ENV, "-f", str(empty), "--no-render"], capsys, "not found")
    _one_line_error(
        evaluate.main, ["--env", ENV, "--algo", "ma2dbt", "-f", str(runs), "--exp-id", "7"], capsys, f"no run {runs}"
    )
    _one_line_error(evaluate.main, ["--env", ENV, "--zip", str(garbage)], capsys, "garbage.zip does not load")
    _one_line_error(evaluate.main, ["--env", ENV, "--zip", str(tmp_path / "missing.zip")], capsys, "no such file")
    _one_line_error(evaluate.main, ["--env", ENV], capsys, "nothing to evaluate")
    _one_line_error(evaluate.main, ["--env", ENV, "--scripted"], capsys, "EscortEnv-v0 only")
    _one_line_error(evaluate.main, ["--env", ENV, "--algo", "nope", "-f", str(runs)], capsys, "unknown algorithm 'nope'")
    # A zip in a run folder that does not load, through enjoy (rl_zoo3's loading path).
    broken = tmp_path / "logs" / "ma2dbt" / f"{ENV}_1"
    broken.mkdir(parents=True)
    shutil.copy(garbage, broken / f"{ENV}.zip")
    _one_line_error(
        enjoy.main,
        ["--algo", "ma2dbt", "--env", ENV, "-f", str(tmp_path / "logs"), "--no-render"],
        capsys,
        "unknown program (no SB3 zip data)",
    )
    # Trained on other env kwargs than those evaluated.
    argv = ["--env", ENV, "--algo", "ma2dbt", "-f", str(runs), "--env-kwargs", "n_agents:3", "-n", "1"]
    _one_line_error(evaluate.main, argv, capsys, "trained on observations of shape (2, 5)", "(3, 6)")


# ---------------------------------------------------------------------------------------------- escort metrics
def test_escort_table_has_the_papers_metrics_and_the_scripted_row(tmp_path: Path) -> None:
    """An (untrained) MA2DBT zip next to the scripted policy on the escort env: every Table 1 column, both rows;
    the scripted row, driven through the team view, equals the ParallelEnv's own episode loop."""
    from envs.escort import ScriptedPolicy, parallel_env, run_episode

    model = build_model("ma2dbt", "EscortEnv-v0", n_envs=1, hyperparams={"n_steps": 4, "batch_size": 4})
    model.save(tmp_path / "escort.zip")
    model.env.close()
    out = tmp_path / "escort"
    kwargs = ["--env-kwargs", "max_cycles:25"]
    evaluate.main(
        ["--env", "EscortEnv-v0", "--zip", str(tmp_path / "escort.zip"), "--scripted", "-n", "2", *kwargs, "-o", str(out)]
    )
    table = out.with_suffix(".md").read_text()
    for header in (
        "decision time (ms)",
        "located radars",
        "recon results",
        "scout efficiency",
        "recon cooperation",
        "blue guided fire",
        "jamming efficiency",
        "jamming cooperation",
        "access time (s)",
        "completion",
        "success rate",
        "UAV losses",
        "return",
    ):
        assert f" {header} |" in table, header
    assert "| scripted |" in table and f"| ma2dbt {tmp_path / 'escort.zip'} |" in table
    rows = json.loads(out.with_suffix(".json").read_text())["rows"]
    par_env = parallel_env(max_cycles=25)
    policy = ScriptedPolicy(par_env)
    for episode in rows[1]["per_episode"]:
        reference = run_episode(par_env, policy, episode["seed"])
        assert {k: episode[k] for k in reference} == reference


@pytest.mark.slow
def test_every_algorithm_trains_and_is_evaluated_on_the_escort_env(tmp_path: Path) -> None:
    folder = tmp_path / "logs"
    for algo in REGISTERED:
        _train(algo, folder, "--eval-freq", "-1", "--env-kwargs", "max_cycles:20", env="EscortEnv-v0")
    out = tmp_path / "escort"
    argv = ["--env", "EscortEnv-v0", "--algo", *REGISTERED, "-f", str(folder), "--scripted", "-n", "2", "-o", str(out)]
    evaluate.main(argv)  # each run's env kwargs (max_cycles 20) come from its config
    rows = json.loads(out.with_suffix(".json").read_text())["rows"]
    assert [r["algo"] for r in rows] == [*REGISTERED, "scripted"]
    for row in rows[:-1]:
        assert row["env_kwargs"] == {"max_cycles": 20} and row["summary"]["length"]["mean"] == 20
        assert "located_radars" in row["summary"] and "success" in row["summary"]
    assert rows[-1]["env_kwargs"] == {"max_cycles": 20}  # the scripted row plays on the runs' env


def test_the_scripted_row_plays_on_the_env_kwargs_the_runs_share(tmp_path: Path) -> None:
    folder = tmp_path / "logs"
    _train("ma2dbt", folder, "--eval-freq", "-1", "--env-kwargs", "max_cycles:12", env="EscortEnv-v0")
    out = tmp_path / "escort"
    evaluate.main(["--env", "EscortEnv-v0", "--algo", "ma2dbt", "-f", str(folder), "--scripted", "-n", "1", "-o", str(out)])
    rows = json.loads(out.with_suffix(".json").read_text())["rows"]
    assert [r["env_kwargs"] for r in rows] == [{"max_cycles": 12}, {"max_cycles": 12}]
    assert rows[1]["summary"]["length"]["mean"] <= 12


# ---------------------------------------------------------------------------------------------- record_video
def test_record_video_of_a_model_and_refusal_without_rgb_array(runs: Path, tmp_path: Path, capsys) -> None:
    import imageio_ffmpeg

    model = build_model("mat", "GoTogether-v0", n_envs=1, hyperparams={"n_steps": 4, "batch_size": 4})
    model.save(tmp_path / "go.zip")
    model.env.close()
    argv = ["--env", "GoTogether-v0", "--zip", str(tmp_path / "go.zip"), "-n", "12", "-o", str(tmp_path / "v")]
    # The config trains on 2 steps per decision: without those env kwargs the spaces differ.
    _one_line_error(record_video.main, argv, capsys, "actions [4, 4, 4, 4]", "[4, 4]", "--env-kwargs")
    record_video.main([*argv, "--env-kwargs", "steps_per_decision:2"])
    video = tmp_path / "v" / "mat-go-seed0.mp4"
    frames, _ = imageio_ffmpeg.count_frames_and_secs(str(video))
    assert frames == 13  # the reset frame and one per decision (the episode lasts 100 decisions)
    _one_line_error(
        record_video.main,
        ["--algo", "ma2dbt", "--env", ENV, "-f", str(runs)],
        capsys,
        "CoordinationGame-v0 cannot render rgb_array",
        "['ansi']",
    )
    _one_line_error(record_video.main, ["--env", ENV], capsys, "record one policy")


# ---------------------------------------------------------------------------------------------- tuning
def _optimize(tmp_path: Path, storage: str, seed: int) -> subprocess.Popen:
    args = [
        "--algo",
        "ma2dbt",
        "--env",
        ENV,
        "-optimize",
        "-n",
        "32",
        "--n-trials",
        "1",
        "--sampler",
        "random",
        "--pruner",
        "none",
        "--n-evaluations",
        "1",
        "--eval-episodes",
        "1",
        "--no-optim-plots",
        "--storage",
        storage,
        "--study-name",
        "shared",
        "-f",
        "logs",
        "--seed",
        str(seed),
        "-params",
        "n_envs:1",
    ]
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.Popen(
        [sys.executable, "-m", "sb3_ma2dbt.train", *args],
        cwd=tmp_path,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _two_workers_share_one_study(tmp_path: Path, storage: str, optuna_storage: Callable[[], Any]) -> None:
    """Two concurrent -optimize workers on one ``--storage``: each runs one trial, both land in one study."""
    workers = [_optimize(tmp_path, storage, seed) for seed in (1, 2)]
    outputs = [worker.communicate(timeout=600) for worker in workers]
    numbers = []
    for worker, (out, err) in zip(workers, outputs):
        assert worker.returncode == 0, err[-2000:]
        numbers += [int(n) for n in re.findall(r"Trial (\d+) finished", err + out)]
    assert sorted(numbers) == [0, 1]  # each worker ran one trial, numbered in one shared study
    study = optuna.load_study(study_name="shared", storage=optuna_storage())
    assert [t.state for t in study.trials] == [optuna.trial.TrialState.COMPLETE] * 2
    assert study.trials[0].params != study.trials[1].params  # two workers, two seeds, two draws
    assert "baseline" in study.trials[0].params and "block" in study.trials[0].params


def test_two_optimize_workers_share_a_journal_file_study_and_trial_0_loads(tmp_path: Path) -> None:
    journal = tmp_path / "tuning" / "study.log"  # rl_zoo3 creates the folder

    def storage() -> optuna.storages.JournalStorage:
        return optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(str(journal)))

    _two_workers_share_one_study(tmp_path, str(journal), storage)
    # Train from trial 0 (rl_zoo3 alone would skip id 0): its sampled values land in the run's config.
    trial = optuna.load_study(study_name="shared", storage=storage()).trials[0]
    train.main(
        [
            "--algo",
            "ma2dbt",
            "--env",
            ENV,
            "-n",
            "16",
            "-f",
            str(tmp_path / "best"),
            "--eval-freq",
            "-1",
            "--storage",
            str(journal),
            "--study-name",
            "shared",
            "--trial-id",
            "0",
            "-params",
            "n_envs:1",
        ]
    )
    saved = yaml.load((tmp_path / "best" / "ma2dbt" / f"{ENV}_1" / ENV / "config.yml").read_text(), Loader=yaml.UnsafeLoader)
    assert saved["n_epochs"] == trial.params["n_epochs"] and saved["baseline"] == trial.params["baseline"]
    assert saved["policy_kwargs"]["d_model"] == trial.params["d_model"]


@pytest.mark.slow
def test_two_optimize_workers_share_a_sqlite_study(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'study.db'}"
    _two_workers_share_one_study(tmp_path, url, lambda: url)


# ---------------------------------------------------------------------------------------------- the registry
def test_the_registry_is_the_zoos_list_and_every_entry_resolves() -> None:
    assert list(ALGORITHMS) == list(registry.ALGORITHMS)
    for name, entry in registry.ALGORITHMS.items():
        assert registry.resolve(entry.target) is REGISTERED[name]
        assert callable(registry.resolve(entry.sampler)) and callable(registry.resolve(entry.converter))
        assert zoo.SAMPLERS[name] is registry.resolve(entry.sampler)
        assert zoo.config_path(name).is_file(), f"zoo_configs/{name}.yml is missing"
    with pytest.raises(KeyError, match=r"unknown algorithm 'nope'; registered: ma2dbt, ma2dt"):
        registry.algorithm("nope")


def test_samplers_move_policy_settings_into_policy_kwargs():
    import torch.nn as nn

    from sb3_ma2dbt.zoo.hyperparams_opt import convert_maddpg_params, convert_mappo_params

    mappo = convert_mappo_params({"net_arch": "small", "activation_fn": "tanh", "learning_rate": 1e-3})
    assert mappo == {"learning_rate": 1e-3, "policy_kwargs": {"net_arch": [64, 64], "activation_fn": nn.Tanh}}
    maddpg = convert_maddpg_params({"net_arch": "small", "gumbel_tau": 0.5, "learning_rate": 1e-3})
    assert maddpg["policy_kwargs"] == {"net_arch": [64, 64], "gumbel_tau": 0.5}
    assert "policy_kwargs" not in convert_mappo_params({"learning_rate": 1e-3})


TUNED_RECON = REPO / "zoo_configs" / "ma2dbt_escort_recon.yml"


def test_the_tuned_recon_config_trains_with_its_settings_and_names_pages_that_exist(tmp_path: Path) -> None:
    """``-conf zoo_configs/ma2dbt_escort_recon.yml``: the zoo builds MA2DBT on the recon level with every
    setting of the file; each page its comments cite as evidence is in docs/results/."""
    import re

    from sb3_ma2dbt import MA2DBT

    text = TUNED_RECON.read_text()
    pages = {name.replace("..._", "escort_learning_recon_300k_") for name in re.findall(r"[\w.\-]+\.md", text)}
    assert len(pages) >= 10
    assert all((REPO / "docs" / "results" / page).is_file() for page in pages), sorted(
        p for p in pages if not (REPO / "docs" / "results" / p).is_file()
    )
    done = _cli("train", "--algo", "ma2dbt", "--env", "EscortEnv-v0", "-conf", str(TUNED_RECON), "-n", "1024",
                "-f", "logs", "--seed", "0", cwd=tmp_path)  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    model = MA2DBT.load(tmp_path / "logs" / "ma2dbt" / "EscortEnv-v0_1" / "EscortEnv-v0.zip", device="cpu")
    config = yaml.safe_load(TUNED_RECON.read_text())["EscortEnv-v0"]
    assert (model.n_steps, model.batch_size, model.n_epochs, model.n_envs) == (128, 256, 5, config["n_envs"])
    assert (model.gamma, model.ent_coef, model.max_grad_norm, model.baseline) == (0.995, 0.003, 0.5, "gae")
    assert model.policy.use_value_norm
    assert model.lr_schedule(1.0) == pytest.approx(1e-3) and model.lr_schedule(0.5) == pytest.approx(5e-4)
    saved = yaml.load((tmp_path / "logs" / "ma2dbt" / "EscortEnv-v0_1" / "EscortEnv-v0" / "config.yml").read_text(),
                      Loader=yaml.UnsafeLoader)  # fmt: skip
    assert dict(saved)["env_kwargs"] == {"level": "recon", "max_cycles": 1000}
