"""The training-throughput benchmark at its smallest: every requested row is on the page."""

import pathlib

import pytest
import torch as th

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


def test_the_before_table_times_mat_and_ma2dbt_against_a_copy_of_the_package(tmp_path: pathlib.Path) -> None:
    # The "before" package is this checkout's own: both columns run the same code in separate processes.
    root = pathlib.Path(__file__).resolve().parent.parent
    out = tmp_path / "train_speed.md"
    argv = ["--algos", "MA2DBT", "--timesteps", "64", "--n-steps", "32", "--batch-size", "32", "--n-epochs", "1"]
    argv += ["--no-scale", "--threads", "1", "--in-process", "--out", str(out), "--before", str(root)]
    argv += ["--before-rows", "vanilla", "mat", "--before-label", "this checkout", "--update-repeats", "1"]
    train_speed.main([*argv, "--update-rollout", "32"])
    page = out.read_text()
    rows = [line for line in page.splitlines() if line.startswith(("| MAT (preset) | 1 |", "| MA2DBT, vanilla | 1 |"))]
    assert len(rows) == 2, page
    for line in rows:
        before, after = (float(cell.split()[0]) for cell in line.split("|")[3:5])
        assert before > 0 and after > 0
    assert "(this checkout)" in page and "minibatches of\n32 team-steps" in page


def test_time_update_refuses_a_block_for_mat() -> None:
    with pytest.raises(ValueError, match="MAT without one"):
        train_speed.time_update("delight", threads=1, repeats=1, algo="MAT")


def test_an_empty_update_rollout_is_refused() -> None:
    with pytest.raises(SystemExit):
        train_speed.main(["--update-rollout", "0", "--no-scale", "--algos", "PPO"])


def test_the_rollout_device_reaches_the_transformer_rows_and_the_page(tmp_path: pathlib.Path) -> None:
    out = tmp_path / "train_speed.md"
    argv = ["--algos", "MA2DBT", "PPO", "--timesteps", "64", "--n-steps", "32", "--batch-size", "32", "--n-epochs", "1"]
    train_speed.main([*argv, "--no-scale", "--in-process", "--device", "cpu", "--rollout-device", "cpu", "--out", str(out)])
    page = out.read_text()
    assert "device cpu, MA2DBT and MAT deciding on cpu (`rollout_device`)" in page
    (row,) = [line for line in page.splitlines() if line.startswith("| MA2DBT (DeLighT")]
    rate, hours = float(row.split("|")[2]), float(row.split("|")[7])
    assert abs(hours - 5_000_000 / rate / 3600) <= 0.05 + 0.01 * hours  # the paper's budget at the printed rate
    model = train_speed.build("MA2DBT", 2, 1, 8, 8, 1, rollout_device="cpu")
    assert model.rollout_device == "cpu"
    assert train_speed.build("PPO", 2, 1, 8, 8, 1).device.type == "cpu"


@pytest.mark.skipif(th.cuda.is_available(), reason="CUDA is present here: no absent device to refuse")
def test_an_absent_cuda_device_is_one_error(capsys) -> None:
    with pytest.raises(SystemExit):
        train_speed.main(["--device", "cuda", "--no-scale", "--algos", "PPO"])
    assert "CUDA is not available" in capsys.readouterr().err
