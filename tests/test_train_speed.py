"""The training-throughput benchmark at its smallest: every requested row is on the page."""

import pathlib

from sb3_ma2dbt.benchmarks import train_speed


def test_smallest_configuration_writes_every_row(tmp_path: pathlib.Path) -> None:
    out = tmp_path / "train_speed.md"
    algos = ["MA2DBT", "MA2DBT-vanilla", "MAT", "MAPPO", "IPPO", "MADDPG", "PPO"]
    main_table = ["--timesteps", "64", "--n-steps", "32", "--batch-size", "32", "--n-epochs", "1"]
    scale = ["--agents", "2", "--envs", "1", "2", "--threads", "1", "--scale-rollout", "32", "--scale-timesteps", "64"]
    train_speed.main(["--algos", *algos, *main_table, *scale, "--in-process", "--out", str(out)])
    page = out.read_text()
    rows = [line for line in page.splitlines() if line.startswith("| ") and not line.startswith("| algorithm")]
    for algo in algos:
        assert any(line.startswith(f"| {train_speed.LABELS[algo]} |") for line in rows), algo
    for n_envs in (1, 2):
        assert any(line.startswith(f"| 2 | {n_envs} | 1 |") for line in rows), n_envs
    assert "MA2DBT / PPO =" in page
    assert "nan" not in page
