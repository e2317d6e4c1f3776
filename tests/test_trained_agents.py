"""The agents shipped in ``trained_agents/`` (RL Zoo layout) load, stay small and play through ``evaluate``."""

from __future__ import annotations

import json
import pathlib

import pytest
import yaml

ROOT = pathlib.Path(__file__).resolve().parent.parent / "trained_agents"
AGENTS = sorted(p.parent for p in ROOT.glob("*/EscortEnv-v0_*/EscortEnv-v0.zip"))


def test_the_table_one_agents_are_there_each_at_most_2_mb_with_its_command_and_config():
    assert {p.parent.name for p in AGENTS} >= {"ma2dbt", "mat", "mappo"}
    for run in AGENTS:
        assert (run / "EscortEnv-v0.zip").stat().st_size <= 2 * 1024 * 1024, run
        assert (run / "EscortEnv-v0" / "command.txt").read_text().startswith("python -m sb3_ma2dbt."), run
        with open(run / "EscortEnv-v0" / "config.yml") as f:
            config = dict(yaml.load(f, Loader=yaml.UnsafeLoader))
        assert config["env_kwargs"] == {"max_cycles": 1000}, run  # the thesis' episode length, the full mission


def test_the_shipped_mat_is_a_float16_policy_only_zip_that_mat_loads():
    """MAT's float32 zip with Adam's state is 7.6 MB; the shipped one is its policy-only float16 rewrite."""
    import torch as th

    from sb3_ma2dbt.common.save_util import saved_value
    from sb3_ma2dbt.ma2dbt import MAT

    path = ROOT / "mat" / "EscortEnv-v0_1" / "EscortEnv-v0.zip"
    assert saved_value(path, "saved_without", None) == ["policy.optimizer"]
    model = MAT.load(path, device="cpu")
    weights = [p for p in model.policy.parameters() if p.numel() > 1000]
    assert weights and all(th.equal(p, p.half().float()) for p in weights)  # values a float16 can hold


def test_evaluate_plays_every_shipped_agent(tmp_path):
    pytest.importorskip("rl_zoo3")
    from sb3_ma2dbt import evaluate

    algos = sorted({p.parent.name for p in AGENTS})
    out = tmp_path / "table"
    argv = ["--env", "EscortEnv-v0", "--algo", *algos, "-f", str(ROOT), "-n", "1", "--env-kwargs", "max_cycles:15"]
    evaluate.main([*argv, "--scripted", "-o", str(out)])
    rows = json.loads(out.with_suffix(".json").read_text())["rows"]
    assert [row["algo"] for row in rows] == [*algos, "scripted"]
    assert all(row["env_kwargs"] == {"max_cycles": 15} for row in rows)


def test_load_model_as_a_library_call_in_a_fresh_process():
    """``load_model`` registers the algorithms itself: a script that never ran a CLI loads a shipped zip."""
    import subprocess
    import sys

    pytest.importorskip("rl_zoo3")
    code = (
        "from sb3_ma2dbt.evaluate import load_model\n"
        "for algo in ('ma2dbt', 'mat', 'mappo'):\n"
        f"    name, model = load_model({str(ROOT)!r} + f'/{{algo}}/EscortEnv-v0_1/EscortEnv-v0.zip')\n"
        "    print(name, type(model).__name__)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["ma2dbt", "MA2DBT", "mat", "MAT", "mappo", "MAPPO"]
