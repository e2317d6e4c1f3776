"""The threads benchmark's page: every measured cell, the slowdown against the same thread count alone, the verdict."""

import argparse

from sb3_ma2dbt.benchmarks import threads


def _args(**kwargs):
    defaults = {"timesteps": 100, "n_envs": 2, "batch": 64, "epochs": 1, "repeats": 1, "seed": 0}
    return argparse.Namespace(**{**defaults, **kwargs})


def test_the_page_has_every_cell_and_judges_the_one_thread_rows():
    rows = [
        (1, "none", 10.0, 9.0, 11.0, [10.0]),
        (1, "torch", 30.0, 29.0, 31.0, [30.0]),  # 3x: misses the 2.5x goal
        (2, "none", 5.0, 5.0, 5.0, [5.0]),
        (2, "torch", 50.0, 50.0, 50.0, [50.0]),  # 10x, but not the default thread count
    ]
    page = threads.render(_args(), rows, 0.5, ["--threads", "1", "2"])
    assert "python -m sb3_ma2dbt.benchmarks.threads --threads 1 2" in page
    assert "| 1 | torch | 30.0 | 29.0 | 31.0 | 3 | 3.00x |" in page
    assert "| 2 | torch | 50.0 | 50.0 | 50.0 | 2 | 10.00x |" in page
    assert "Goal missed: the worst slowdown with 1 thread is 3.00x" in page
    met = threads.render(_args(), [(1, "none", 10.0, 10.0, 10.0, [10.0]), (1, "python", 12.0, 12.0, 12.0, [12.0])], 0.1, [])
    assert "Goal met: the worst slowdown with 1 thread is 1.20x" in met
    assert "No verdict" in threads.render(_args(), [(2, "none", 1.0, 1.0, 1.0, [1.0])], 0.1, [])


def test_main_writes_its_page_into_a_new_folder(tmp_path, monkeypatch):
    """``main`` ends with ``write_page``: the folders of ``--out`` are made (no training: the runs are faked)."""
    times = {"none": 10.0, "python": 15.0}
    monkeypatch.setattr(threads, "timed_run", lambda args, n_threads, competitor: times[competitor])
    out = tmp_path / "new" / "folder" / "threads.md"
    argv = ["--threads", "1", "--competitors", "none", "python", "--timesteps", "150", "--repeats", "1", "--out", str(out)]
    threads.main(argv)
    page = out.read_text()
    assert "| 1 | python | 15.0 | 15.0 | 15.0 | 10 | 1.50x |" in page  # 150 team-steps in 15 s
    assert "Goal met: the worst slowdown with 1 thread is 1.50x" in page
