"""Run the unfinished runs of a grid: in local worker processes or as Ray tasks, with a progress bar.

:func:`run_grid` takes the grid's lock (``DIR/<name>/.lock``: one runner per grid folder at a time; the
operating system releases it when the runner dies, even by ``kill -9``), removes what killed runs left
(:func:`~sb3_ma2dbt.experiments.runner.clean_stale`), skips every run whose ``result.json`` exists and hands
the others to a backend:

* ``local`` — a ``ProcessPoolExecutor`` of ``--workers`` processes started with ``spawn`` (forking a process
  that holds torch's thread pools is unsafe) that exit when the runner dies (:mod:`sb3_ma2dbt.common.workers`:
  otherwise a rerun, which takes the released lock, would train the same runs beside the orphans); each run
  writes its files beside its final folder and renames
  them into place (:func:`~sb3_ma2dbt.experiments.runner.run_in_place`);
* ``ray`` — one Ray task per run (``num_cpus=1``) on a local Ray started here, or on the cluster at
  ``--ray-address``; a task trains in a temporary folder of its node and returns the files, which this
  process writes into place, so the nodes need no shared file system. ``--workers`` caps the tasks in flight.

``summary.csv`` is rebuilt from the ``result.json`` files after each finished run and at the end. A run that
raises is reported (``DIR/<name>/failures.log``) and left unfinished: running the command again retries it.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import sys
import traceback
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, wait
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from tqdm.auto import tqdm

from sb3_ma2dbt.common.extras import missing_extra
from sb3_ma2dbt.common.workers import worker_pool
from sb3_ma2dbt.experiments.runner import (
    RESULT,
    RunTask,
    clean_stale,
    make_tasks,
    run_in_place,
    run_to_files,
    write_atomic,
    write_files,
    write_summary,
)
from sb3_ma2dbt.experiments.spec import ExperimentSpec, SpecError

__all__ = ["BACKENDS", "GridReport", "grid_lock", "run_grid"]

BACKENDS = ("local", "ray")
RUN_LOG = "runs.log"
FAILURES = "failures.log"


@dataclass
class GridReport:
    """What one :func:`run_grid` call did.

    :param root: ``DIR/<name>``
    :param total: runs of the grid
    :param skipped: runs finished before this call
    :param finished: runs finished by this call
    :param failed: ``(run folder, error line)`` of the runs that raised
    """

    root: Path
    total: int
    skipped: int = 0
    finished: list[str] = field(default_factory=list)
    failed: list[tuple[str, str]] = field(default_factory=list)


@contextlib.contextmanager
def grid_lock(root: Path) -> Iterator[None]:
    """Hold ``root/.lock`` for the block; another runner of the same grid folder is refused.

    :param root: ``DIR/<name>``
    :raises SpecError: when another process holds it
    """
    root.mkdir(parents=True, exist_ok=True)
    with open(root / ".lock", "a+") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            f.seek(0)
            owner = f.read().strip() or "?"
            raise SpecError(f"another runner works in {root} (pid {owner}); wait for it or stop it") from None
        f.seek(0)
        f.truncate()
        f.write(str(os.getpid()))
        f.flush()
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def _log(root: Path, name: str, line: str) -> None:
    with open(root / name, "a") as f:  # one short append per line: whole lines even when a runner is killed
        f.write(line + "\n")


def _local(tasks: Sequence[RunTask], root: Path, workers: int, done: Callable[[RunTask, BaseException | None], None]) -> None:
    with worker_pool(workers) as pool:
        futures = {pool.submit(run_in_place, task, str(root)): task for task in tasks}
        while futures:
            finished, _ = wait(futures, return_when=FIRST_COMPLETED)
            for future in finished:
                done(futures.pop(future), future.exception())


def _import_ray() -> Any:
    try:
        import ray
    except ModuleNotFoundError as error:
        missing_extra("ray", error)
    return ray


def _ray(
    tasks: Sequence[RunTask],
    root: Path,
    workers: int | None,
    address: str | None,
    done: Callable[[RunTask, BaseException | None], None],
) -> None:
    ray = _import_ray()
    started = not ray.is_initialized()
    if started:
        kwargs: dict[str, Any] = {"address": address, "log_to_driver": False, "include_dashboard": False}
        if address is None:
            # A local Ray: its workers import this very checkout of the package, as the driver does.
            here = str(Path(__file__).resolve().parents[2])
            path = os.pathsep.join([here, *filter(None, [os.environ.get("PYTHONPATH")])])
            kwargs.update(num_cpus=workers or os.cpu_count(), runtime_env={"env_vars": {"PYTHONPATH": path}})
        ray.init(**kwargs)
    try:
        remote = ray.remote(num_cpus=1, max_retries=0)(run_to_files)
        queue = list(tasks)
        in_flight: dict[Any, RunTask] = {}
        limit = workers or len(queue)
        while queue or in_flight:
            while queue and len(in_flight) < limit:
                task = queue.pop(0)
                in_flight[remote.remote(task)] = task
            ready, _ = ray.wait(list(in_flight), num_returns=1)
            task = in_flight.pop(ready[0])
            try:
                write_files(root, task, ray.get(ready[0]))
            except Exception as error:  # the task's own error, re-raised by ray.get
                done(task, error)
            else:
                done(task, None)
    finally:
        if started:
            ray.shutdown()


def _check_finished(root: Path, tasks: Sequence[RunTask]) -> None:
    """Refuse a grid folder whose finished runs were made with other settings (another budget, ``--scale``, override).

    :param root: ``DIR/<name>``
    :param tasks: the runs of this command
    :raises SpecError: naming the first such run and what differs
    """
    for task in tasks:
        path = root / task.relpath / RESULT
        if not path.is_file():
            continue
        saved = json.loads(path.read_text()).get("task", {})
        wanted = json.loads(json.dumps(asdict(task), default=str))
        changed = sorted(key for key in wanted if saved.get(key) != wanted[key])
        if changed:
            detail = ", ".join(f"{key} {saved.get(key)!r} → {wanted[key]!r}" for key in changed[:3])
            raise SpecError(
                f"{root / task.relpath} was finished with other settings ({detail}); "
                "rerun with the settings it was made with, or use another --out"
            )


def select_algos(tasks: list[RunTask], algos: Sequence[str] | None) -> list[RunTask]:
    """The tasks of the algorithms labelled ``algos`` (all of them for None), refusing a label the grid lacks.

    :param tasks: a spec's tasks (:func:`~sb3_ma2dbt.experiments.runner.make_tasks`)
    :param algos: algorithm labels, or None
    :return: the selected tasks, in spec order
    :raises SpecError: for an unknown label, naming the spec's labels
    """
    if algos is None:
        return tasks
    labels = list(dict.fromkeys(task.algo_label for task in tasks))
    unknown = [label for label in algos if label not in labels]
    if unknown:
        raise SpecError(f"--algos names {', '.join(map(repr, unknown))}, not among the spec's algorithms: {', '.join(labels)}")
    return [task for task in tasks if task.algo_label in algos]


def run_grid(
    spec: ExperimentSpec,
    out: str | Path,
    backend: str = "local",
    workers: int | None = None,
    scale: float = 1.0,
    ray_address: str | None = None,
    progress: bool = True,
    algos: Sequence[str] | None = None,
) -> GridReport:
    """Run every unfinished run of a checked spec under ``out/<name>/``.

    :param spec: the spec (:func:`~sb3_ma2dbt.experiments.spec.load_spec`)
    :param out: the output folder
    :param backend: ``"local"`` or ``"ray"``
    :param workers: parallel runs (local: worker processes, default 1; Ray: tasks in flight, default no cap)
    :param scale: multiplies every budget
    :param ray_address: the Ray cluster (None: start a local Ray)
    :param progress: show a progress bar over the runs
    :param algos: run only the runs of these algorithm labels (the spec's ``label``, or its ``algo`` without one);
        None: all. The others stay unfinished for a later call, which finds these done
    :return: the report (``total`` counts the selected runs)
    :raises SpecError: for a label that is not among the spec's algorithms
    """
    if backend not in BACKENDS:
        raise SpecError(f"unknown backend {backend!r}; choose one of {', '.join(BACKENDS)}")
    if not scale > 0:
        raise SpecError(f"--scale must be > 0, got {scale}")
    if workers is not None and workers < 1:
        raise SpecError(f"--workers must be ≥ 1, got {workers}")
    if backend == "ray":
        _import_ray()  # before anything runs: one line naming the extra
    root = Path(out) / spec.name
    tasks = select_algos(make_tasks(spec, scale), algos)
    report = GridReport(root, len(tasks))
    with grid_lock(root):
        clean_stale(root)
        write_atomic(root / "spec.yml", Path(spec.path).read_text())
        _check_finished(root, tasks)
        pending = [task for task in tasks if not (root / task.relpath / RESULT).is_file()]
        report.skipped = len(tasks) - len(pending)
        bar = tqdm(total=len(tasks), initial=report.skipped, unit="run", disable=not progress, desc=spec.name, file=sys.stderr)

        def done(task: RunTask, error: BaseException | None) -> None:
            run = str(task.relpath)
            if error is None:
                report.finished.append(run)
                result = json.loads((root / task.relpath / RESULT).read_text())
                score = result["summary"].get(spec.metric, result["summary"]["return"])["mean"]
                _log(root, RUN_LOG, f"finished {run} {spec.metric}={score:.4g} train_s={result['train_seconds']:.0f}")
                write_summary(root)
                bar.set_postfix_str(f"{run}: {score:.4g}", refresh=False)
                bar.update(1)
            else:
                line = f"{type(error).__name__}: {' '.join(str(error).split())}"
                report.failed.append((run, line))
                _log(root, FAILURES, f"{run}: {line}\n" + "".join(traceback.format_exception(error)))
                bar.write(f"{run} failed: {line}")

        try:
            if backend == "local":
                _local(pending, root, workers or 1, done)
            else:
                _ray(pending, root, workers, ray_address, done)
        finally:
            bar.close()
        write_summary(root)
    return report
