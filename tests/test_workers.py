"""Worker processes of ``sb3_ma2dbt.common.workers`` end when only their parent is killed.

A parent process starts a pool, hands a worker a two-minute task and prints the worker's pid; the test kills the
parent alone with SIGKILL (not its process group, as ``kill -9 PID`` or the OOM killer would) and waits for the
worker to go. Without the watch the worker would live on as an orphan for the rest of its task.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

PARENTS = {
    "worker_pool": (
        "import time\n"
        "from sb3_ma2dbt.common.workers import worker_pool\n"
        "with worker_pool(1) as pool:\n"
        "    future = pool.submit(time.sleep, 120)\n"
        "    while not pool._processes:\n"
        "        time.sleep(0.05)\n"
        "    print(*pool._processes, flush=True)\n"
        "    future.result()\n"
    ),
    "pool": (
        "import time\n"
        "from sb3_ma2dbt.common.workers import pool\n"
        "with pool(1) as p:\n"
        "    result = p.map_async(time.sleep, [120])\n"
        "    print(*(w.pid for w in p._pool), flush=True)\n"
        "    result.get()\n"
    ),
}


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    try:  # an exited orphan that nobody reaped yet (a container's init may not) is a zombie: gone too
        return Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0] == "Z"
    except FileNotFoundError:
        return True


@pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")
@pytest.mark.parametrize("kind", sorted(PARENTS))
def test_workers_exit_when_their_parent_is_killed(kind: str) -> None:
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    parent = subprocess.Popen([sys.executable, "-c", PARENTS[kind]], cwd=ROOT, env=env, stdout=subprocess.PIPE, text=True)
    worker = 0
    try:
        worker = int(parent.stdout.readline().split()[0])
        time.sleep(1.0)
        assert not _gone(worker), "the worker must be running before its parent is killed"
        parent.send_signal(signal.SIGKILL)  # the parent alone, not its group
        parent.wait(timeout=10)
        deadline = time.monotonic() + 15
        while not _gone(worker) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert _gone(worker), f"worker {worker} outlived its killed parent"
    finally:
        parent.kill()
        if worker and not _gone(worker):
            os.kill(worker, signal.SIGKILL)
