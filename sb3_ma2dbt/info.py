"""``python -m sb3_ma2dbt.info``: the library versions and the machine, for result pages."""

from __future__ import annotations

import datetime
import os
import platform
from importlib import metadata

PACKAGES = (
    "sb3_ma2dbt",
    "torch",
    "numpy",
    "gymnasium",
    "pettingzoo",
    "supersuit",
    "stable-baselines3",
    "sb3-contrib",
    "rl-zoo3",
)


def cpu_model() -> str:
    """The CPU model name (from /proc/cpuinfo where available)."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def system_info() -> dict[str, str]:
    """Versions of the stack, the CPU, its core count and today's date.

    :return: name -> value
    """
    info = {"date": datetime.date.today().isoformat(), "python": platform.python_version()}
    for name in PACKAGES:
        try:
            info[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            info[name] = "not installed"
    info["cpu"] = cpu_model()
    info["cores"] = str(os.cpu_count())
    return info


def markdown() -> str:
    """The system info as a Markdown list."""
    return "\n".join(f"- {key}: {value}" for key, value in system_info().items())


if __name__ == "__main__":
    print(markdown())
