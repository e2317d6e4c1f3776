"""The clone-agreement diagnosis: the agreement shares by hand, and a tiny run end to end."""

import json

import numpy as np
import pytest

from sb3_ma2dbt.benchmarks import clone_agreement as bench


def test_agreement_by_hand():
    # two UAVs with two sub-actions each, three steps; UAV 1 is destroyed at the last step
    labels = np.array([[0, 1, 2, 0], [1, 1, 0, 0], [2, 2, 1, 1]])
    predicted = np.array([[0, 0, 2, 0], [1, 1, 0, 1], [2, 2, 0, 0]])
    alive = np.array([[True, True], [True, True], [True, False]])
    phases = np.array(["scout", "gather", "gather"])
    table = bench.agreement(predicted, labels, alive, phases, ["a", "b"])
    # live (step, UAV) pairs: (0,0) (0,1) (1,0) (1,1) (2,0); sub-action a agrees in all 5, b in 3 of 5
    assert table["all"] == pytest.approx({"share": 1.0, "steps": 3, "a": 1.0, "b": 3 / 5, "whole action": 3 / 5})
    assert table["scout"] == pytest.approx({"share": 1 / 3, "steps": 1, "a": 1.0, "b": 0.5, "whole action": 0.5})
    assert table["gather"] == pytest.approx({"share": 2 / 3, "steps": 2, "a": 1.0, "b": 2 / 3, "whole action": 2 / 3})


def test_sub_action_names_match_every_levels_action_space():
    import gymnasium as gym

    import envs  # noqa: F401

    for level in ("recon", "jam3", "jam6", "full"):
        for variant in ("paper", "reduced"):
            env = gym.make("EscortEnv-v0", level=level, variant=variant)
            base = env.unwrapped.par_env
            names = bench.sub_action_names(base.has_recon, base.has_jam, base.variant)
            assert len(names) == len(env.unwrapped.nvec_agent), (level, variant, names)
            env.close()
    assert bench.sub_action_names(True, True, "paper") == [
        "flight",
        "speed",
        "scan",
        "jam target",
        "jam intensity",
        "jam band",
    ]
    assert bench.sub_action_names(False, True, "reduced") == ["flight", "speed", "jam"]


def test_a_tiny_diagnosis_runs_and_writes_its_page(tmp_path):
    out = tmp_path / "page.md"
    argv = ["--level", "recon", "--demos", "2", "--epochs", "1", "--episodes", "1", "--max-cycles", "30"]
    argv += ["--hyperparams", "n_steps:32", "batch_size:32", "policy_kwargs:dict(d_model=16)", "--out", str(out)]
    bench.main(argv)
    result = json.loads(out.with_suffix(".json").read_text())
    for kind in ("teacher's states", "clone's states"):
        table = result[kind]["agreement"]
        assert table["all"]["steps"] == 30 and set(table) >= {"all", "scout"}  # recon: the scout phase only
        assert set(table["all"]) == {"share", "steps", "flight", "speed", "scan", "whole action"}
        assert all(0.0 <= v <= 1.0 for k, v in table["all"].items() if k != "steps" and np.isfinite(v))
    page = out.read_text()
    assert "## The teacher's states" in page and "## The clone's states" in page
