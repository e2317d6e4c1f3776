"""Optional dependencies (setup.cfg's extras): one clear line naming the ``pip install`` when one is missing.

The RL Zoo commands (``python -m sb3_ma2dbt.train``, ``enjoy``, ``evaluate``, ``record_video`` and their console
scripts) need the ``zoo`` extra; TensorBoard logging (``tensorboard_log=``, the zoo's ``-tb``) needs ``tensorboard``
(also in ``zoo``); the plots of ``python -m sb3_ma2dbt.experiments`` need ``experiments`` (rliable), its Ray backend
``ray``. Without them a raw ``ModuleNotFoundError`` deep in an import says nothing of the fix.
"""

from __future__ import annotations

import importlib.util
import os
import sys
from typing import NoReturn

__all__ = ["COMMANDS", "EXTRAS", "MissingExtraError", "missing_extra", "missing_modules", "running_command"]

#: extra -> the modules it provides (import names, as declared in setup.cfg's ``[options.extras_require]``)
EXTRAS: dict[str, tuple[str, ...]] = {
    "zoo": ("rl_zoo3", "optuna", "pandas", "seaborn", "requests", "imageio_ffmpeg", "tensorboard"),
    "tensorboard": ("tensorboard",),
    "experiments": ("rliable",),
    "ray": ("ray",),
}


class MissingExtraError(ModuleNotFoundError):
    """An optional dependency of sb3_ma2dbt is not installed; the message names the ``pip install`` that fixes it."""


def _absent(module: str) -> bool:
    if module in sys.modules:
        return sys.modules[module] is None  # None: an import of it has been blocked
    return importlib.util.find_spec(module) is None


def missing_modules(extra: str) -> list[str]:
    """The modules of an extra that cannot be imported.

    :param extra: a key of :data:`EXTRAS`
    :return: the missing import names, in :data:`EXTRAS` order
    """
    return [module for module in EXTRAS[extra] if _absent(module)]


#: ``python -m`` module -> command name of the CLIs that need the zoo extra (console scripts are named alike)
COMMANDS = {
    "sb3_ma2dbt.train": "sb3-ma2dbt-train",
    "sb3_ma2dbt.enjoy": "sb3-ma2dbt-enjoy",
    "sb3_ma2dbt.evaluate": "sb3-ma2dbt-evaluate",
    "sb3_ma2dbt.record_video": "sb3-ma2dbt-record-video",
}


def running_command() -> str | None:
    """The name of the sb3_ma2dbt command this process runs, if it runs one.

    :return: e.g. ``"sb3-ma2dbt-train"`` for ``python -m sb3_ma2dbt.train`` or the console script; None otherwise
    """
    spec = getattr(sys.modules.get("__main__"), "__spec__", None)
    if spec is not None and spec.name in COMMANDS:
        return COMMANDS[spec.name]
    script = os.path.basename(sys.argv[0]) if sys.argv and sys.argv[0] else ""
    return script if script in COMMANDS.values() else None


def missing_extra(extra: str, error: ModuleNotFoundError) -> NoReturn:
    """Report an import of an extra's module that failed: one line in a command, an exception in a library.

    Call it from ``except ModuleNotFoundError as error:`` around the imports that need the extra.

    :param extra: a key of :data:`EXTRAS`
    :param error: the failed import's error
    :raises MissingExtraError: outside an sb3_ma2dbt command (its message names the ``pip install``)
    :raises SystemExit: inside one, after printing ``<command>: error: …`` on stderr (status 1, as argparse)
    """
    missing = missing_modules(extra) or [error.name or "a module"]
    message = f'{", ".join(missing)} not installed; install the {extra!r} extra: pip install "sb3_ma2dbt[{extra}]"'
    prog = running_command()
    if prog is not None:
        print(f"{prog}: error: {message}", file=sys.stderr)
        raise SystemExit(1)
    raise MissingExtraError(message, name=error.name) from error
