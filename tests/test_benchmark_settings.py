"""``zoo_configs/benchmarks.yml``: the main job's and three benchmarks' hyperparameters, read and checked at import.

Each module uses the settings it used when they were Python dicts (written out here by hand, not read from the code
or the file), and a bad file is one ``ZooInputError`` naming the file, the entry and the key."""

import os
import pathlib
import subprocess
import sys
from pathlib import Path

import pytest
import torch as th
import yaml
from stable_baselines3 import PPO

from sb3_ma2dbt import MA2DBT, __main__, registry
from sb3_ma2dbt.benchmarks import baseline_choice, baselines, coordination
from sb3_ma2dbt.common.benchmark_settings import (
    BENCHMARKS,
    BENCHMARKS_FILE,
    EntryFormat,
    Section,
    benchmark_settings,
    load_benchmark_settings,
)
from sb3_ma2dbt.common.config_checks import CONFIG_DIR, ZooInputError

ROOT = pathlib.Path(__file__).resolve().parent.parent
PPO_SETTINGS = {"n_steps": 256, "n_epochs": 10, "learning_rate": 5e-4, "ent_coef": 0.01, "gamma": 0.99}


def test_the_file_is_a_zoo_config_with_one_section_per_benchmark() -> None:
    assert BENCHMARKS_FILE == CONFIG_DIR / "benchmarks.yml" and BENCHMARKS_FILE.is_file()
    assert set(yaml.safe_load(BENCHMARKS_FILE.read_text())) == set(BENCHMARKS)
    assert BENCHMARKS == ("main_job", "baseline_choice", "baselines", "coordination")


def test_the_main_job_settings_and_the_line_it_prints() -> None:
    assert __main__.MAIN_JOB_SETTINGS == {"n_steps": 128, "learning_rate": 1e-3, "n_epochs": 5, "gamma": 0.995}
    # The README quotes the line the main job prints: the same keys in the same order, the same numbers.
    assert str(__main__.MAIN_JOB_SETTINGS) == "{'n_steps': 128, 'learning_rate': 0.001, 'n_epochs': 5, 'gamma': 0.995}"
    assert __main__.MAIN_JOB_N_ENVS == 8 and __main__.MAIN_JOB_POLICY == "MlpPolicy"


def test_the_main_job_reads_its_settings_without_the_zoo_extra(tmp_path: Path) -> None:
    code = (
        "import sys\nsys.modules['rl_zoo3'] = None\n"
        "import sb3_ma2dbt.__main__ as m\n"
        "print(m.MAIN_JOB_N_ENVS, 'sb3_ma2dbt.zoo' in sys.modules)\n"
    )
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=300, env=env)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split() == ["8", "False"]


def test_the_escort_settings_of_baseline_choice() -> None:
    assert baseline_choice.ESCORT_KWARGS == {
        "n_steps": 64,
        "batch_size": 256,
        "learning_rate": 1e-3,
        "critic_learning_rate": 1e-4,
    }
    assert str(baseline_choice.ESCORT_KWARGS) == (  # as the page prints it
        "{'n_steps': 64, 'batch_size': 256, 'learning_rate': 0.001, 'critic_learning_rate': 0.0001}"
    )
    assert baseline_choice.ESCORT_N_ENVS == 8 and baseline_choice.ESCORT_POLICY == "MlpPolicy"


def test_the_rows_of_baselines() -> None:
    assert baselines.PPO_COMMON == PPO_SETTINGS and list(baselines.PPO_COMMON) == list(PPO_SETTINGS)  # the page's text
    assert baselines.BATCH == 256
    expected = {
        "MA2DBT": ("ma2dbt", {"baseline": "counterfactual", "batch_size": 256, **PPO_SETTINGS}),
        "MAT": (
            "ma2dbt",
            {
                "baseline": "counterfactual",
                "batch_size": 256,
                "policy_kwargs": {"block": "vanilla", "split_actions": False},
                **PPO_SETTINGS,
            },
        ),
        "MAPPO": ("mappo", {"batch_size": 256, **PPO_SETTINGS}),
        "IPPO": ("ippo", {"n_copies": 1, **PPO_SETTINGS}),
        "MADDPG": ("maddpg", {"train_freq": 10, "batch_size": 256}),
    }
    assert list(baselines.ROWS) == list(expected)
    for name, (algo, settings) in expected.items():
        row = baselines.ROWS[name]
        assert row.algo == algo
        assert set(row.entries) == {"GoTogether-v0", "FireFighter-v0"}
        for entry in row.entries.values():
            assert entry == {"policy": "MlpPolicy", **settings}, name
    assert baselines.ROWS["IPPO"].per_run(1000, 3) == {"batch_size": 768}
    assert baselines.ROWS["MADDPG"].per_run(6_144, 3) == {"learning_starts": 307}
    assert baselines.ROWS["MADDPG"].per_run(1_000, 3) == {"learning_starts": 256}
    assert baselines.ROWS["MA2DBT"].per_run(1_000, 3) == {}
    with pytest.raises(ValueError, match="No settings of MAPPO on 'Cleaner-v0'"):
        baselines.build("MAPPO", "Cleaner-v0", 0, 100)


def _same_model(built, ref) -> None:
    keys = ("n_steps", "batch_size", "n_epochs", "learning_rate", "ent_coef", "gamma", "n_envs", "seed")
    assert type(built) is type(ref)
    assert {k: repr(getattr(built, k)) for k in keys} == {k: repr(getattr(ref, k)) for k in keys}
    a, b = built.policy.state_dict(), ref.policy.state_dict()
    assert a.keys() == b.keys() and all(th.equal(a[key], b[key]) for key in a)


@pytest.mark.parametrize("algo", ["ma2dbt-delight", "ma2dbt-vanilla", "ppo"])
def test_the_rows_of_coordination_are_the_models_they_were(algo: str) -> None:
    """The constructors the benchmark called before its settings moved to the YAML, written out."""
    from stable_baselines3.common.env_util import make_vec_env

    th.set_num_threads(1)
    env_kwargs = {"n_agents": 2, "n_sub": 2, "n_contexts": 3, "trap": True}
    venv = make_vec_env("CoordinationGame-v0", n_envs=4, seed=5, env_kwargs=env_kwargs)
    common = {"n_steps": 16, "batch_size": 64, "n_epochs": 10, "seed": 5, "device": "cpu"}
    if algo == "ppo":
        ref = PPO("MlpPolicy", venv, ent_coef=0.01, learning_rate=5e-4, **common)
    else:
        ref = MA2DBT("MlpPolicy", venv, policy_kwargs={"block": algo.split("-")[1], "d_model": 32}, **common)
    built = coordination.make_model(algo, env_kwargs, seed=5)
    _same_model(built, ref)
    if algo != "ppo":
        assert built.policy.d_model == 32
    assert list(coordination.ALGORITHMS) == ["ma2dbt-delight", "ma2dbt-vanilla", "ppo"]


class _NoAliases(yaml.SafeDumper):
    def ignore_aliases(self, data) -> bool:
        return True


def _bad_file(tmp_path: Path, change) -> Path:
    """A copy of benchmarks.yml with ``change(document)`` applied (its anchors written out)."""
    document = yaml.safe_load(yaml.dump(yaml.safe_load(BENCHMARKS_FILE.read_text()), Dumper=_NoAliases))
    change(document)
    path = tmp_path / "benchmarks.yml"
    path.write_text(yaml.safe_dump(document, sort_keys=False))
    return path


def _load(benchmark: str, path: Path) -> None:
    """Read one benchmark's section of ``path`` as its module does."""
    module = {"main_job": __main__, "baseline_choice": baseline_choice, "baselines": baselines, "coordination": coordination}
    if benchmark in ("main_job", "baseline_choice"):
        sections = {"ma2dbt": Section(MA2DBT, ("EscortEnv-v0",), zoo_name="ma2dbt")}
    elif benchmark == "baselines":
        classes = {row: registry.algorithm(algo).load() for row, algo in baselines.ROW_ALGORITHMS.items()}
        sections = {row: Section(cls, baselines.ENV_IDS) for row, cls in classes.items()}
    else:
        sections = {row: Section(cls, ("CoordinationGame-v0",)) for row, cls in coordination.ALGORITHMS.items()}
    benchmark_settings(benchmark, sections, module[benchmark]._ENTRY_FORMAT, path)


@pytest.mark.parametrize(
    ("section", "change", "needles"),
    [
        (
            "main_job",
            lambda d: d["main_job"]["ma2dbt"]["EscortEnv-v0"].update(n_epoch=5),
            ["main_job/ma2dbt/EscortEnv-v0", "unknown key 'n_epoch' for MA2DBT", "did you mean 'n_epochs'"],
        ),
        (
            "main_job",
            lambda d: d["main_job"]["ma2dbt"]["EscortEnv-v0"].update(n_timesteps=100),
            ["'n_timesteps'", "--timesteps"],
        ),
        ("main_job", lambda d: d["main_job"]["ma2dbt"]["EscortEnv-v0"].pop("n_envs"), ["no 'n_envs'"]),
        (
            "baseline_choice",
            lambda d: d["baseline_choice"]["ma2dbt"]["EscortEnv-v0"].update(critic_lr=1e-4),
            ["baseline_choice/ma2dbt/EscortEnv-v0", "'critic_lr'"],
        ),
        (
            "baselines",
            lambda d: d["baselines"]["MAPPO"]["FireFighter-v0"].update(btach_size=256),
            ["baselines/MAPPO/FireFighter-v0", "unknown key 'btach_size' for MAPPO", "did you mean 'batch_size'"],
        ),
        (
            "baselines",
            lambda d: d["baselines"]["MAT"]["GoTogether-v0"]["policy_kwargs"].update(blok="vanilla"),
            ["baselines/MAT/GoTogether-v0", "unknown policy_kwargs key 'blok'", "'block'"],
        ),
        ("baselines", lambda d: d["baselines"]["IPPO"]["GoTogether-v0"].update(n_envs=2), ["'n_envs'", "one env"]),
        ("baselines", lambda d: d["baselines"].pop("MADDPG"), ["no section 'baselines/MADDPG'"]),
        ("baselines", lambda d: d["baselines"].update(QMIX={}), ["unknown row 'baselines/QMIX'"]),
        ("baselines", lambda d: d["baselines"]["MAPPO"].pop("GoTogether-v0"), ["baselines/MAPPO/GoTogether-v0: missing"]),
        (
            "coordination",
            lambda d: d["coordination"]["ppo"].update({"CoordinationGame-v1": {}}),
            ["unknown env 'CoordinationGame-v1'", "'CoordinationGame-v0'"],
        ),
        (
            "coordination",
            lambda d: d["coordination"]["ppo"]["CoordinationGame-v0"].update(policy="CnnPolicyy"),
            ["coordination/ppo/CoordinationGame-v0", "unknown policy 'CnnPolicyy'"],
        ),
        (
            "coordination",
            lambda d: d["coordination"]["ppo"]["CoordinationGame-v0"].update(seed=3),
            ["'seed'", "--seed"],
        ),
        ("coordination", lambda d: d.update(cordination={}), ["unknown benchmark section 'cordination'", "'coordination'"]),
        ("main_job", lambda d: d.pop("main_job"), ["no benchmark section 'main_job'"]),
    ],
)
def test_a_bad_file_is_an_error_naming_the_entry_and_the_key(tmp_path: Path, section: str, change, needles) -> None:
    path = _bad_file(tmp_path, change)
    with pytest.raises(ZooInputError) as excinfo:
        _load(section, path)
    assert str(path) in str(excinfo.value)
    for needle in needles:
        assert needle in str(excinfo.value), (needle, str(excinfo.value))


def test_the_file_as_shipped_reads_for_every_benchmark(tmp_path: Path) -> None:
    for benchmark in BENCHMARKS:
        _load(benchmark, _bad_file(tmp_path, lambda d: None))


def test_a_file_of_algorithm_sections_with_replacements(tmp_path: Path) -> None:
    """The toy benchmark's layout: sections at the top level, ``per_k`` replacements checked at each k."""
    path = tmp_path / "settings.yml"
    fmt = EntryFormat(reader="a test", replacements="per_k", section_kind="algorithm section")
    sections = {"ma2dbt": Section(MA2DBT, ("GoTogether-v0",), zoo_name="ma2dbt")}
    entry = {"n_envs": 2, "policy": "MlpPolicy", "n_steps": 8, "per_k": {3: {"n_steps": 16}}}
    path.write_text(yaml.safe_dump({"ma2dbt": {"GoTogether-v0": entry}}))
    assert load_benchmark_settings(path, sections, fmt) == {"ma2dbt": {"GoTogether-v0": entry}}
    entry["per_k"][3] = {"n_stepz": 16}
    path.write_text(yaml.safe_dump({"ma2dbt": {"GoTogether-v0": entry}}))
    with pytest.raises(ZooInputError, match=r"ma2dbt/GoTogether-v0 at k = 3: unknown key 'n_stepz'.*'n_steps'"):
        load_benchmark_settings(path, sections, fmt)
    path.write_text(yaml.safe_dump({"ma2dbt": {"GoTogether-v0": entry}, "mapo": {}}))
    with pytest.raises(ZooInputError, match=r"unknown algorithm section 'mapo'"):
        load_benchmark_settings(path, sections, fmt)
