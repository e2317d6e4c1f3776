"""The command-line wrappers' common path: :func:`run_zoo_command` registers our algorithms, checks ``--algo`` and
``--env`` up front, adds our defaults and runs an rl_zoo3 command, bad input reported as one line."""

from __future__ import annotations

import argparse
import contextlib
import sys
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from sb3_ma2dbt.zoo.errors import report_errors
from sb3_ma2dbt.zoo.exp_manager import ZooExperimentManager
from sb3_ma2dbt.zoo.registration import check_algorithm, check_env_id, register

__all__ = ["run_zoo_command"]


@contextlib.contextmanager
def _patched(target: Any, name: str, value: Any) -> Iterator[None]:
    """Set ``target.name = value`` for the duration of the block.

    :param target: a module or object
    :param name: the attribute
    :param value: its temporary value
    """
    before = getattr(target, name)
    setattr(target, name, value)
    try:
        yield
    finally:
        setattr(target, name, before)


#: Spellings of one rl_zoo3 flag (``-f`` is ``--log-folder`` in train, ``--folder`` in enjoy).
_ALIASES = {"-f": ("-f", "--folder", "--log-folder")}


def run_zoo_command(
    prog: str, command: Callable[[], Any], argv: Sequence[str], defaults: dict[str, str], train: bool = False
) -> None:
    """Run an rl_zoo3 command (``rl_zoo3.train.train``, ``rl_zoo3.enjoy.enjoy``) with our algorithms registered.

    :param prog: program name for messages and ``sys.argv[0]``
    :param command: the rl_zoo3 function (it parses ``sys.argv``)
    :param argv: the arguments
    :param defaults: flag → value added when the flag is absent (``{"--algo": "ma2dbt", ...}``)
    :param train: use :class:`ZooExperimentManager` (``rl_zoo3.train``'s experiment manager)
    """
    register()
    peek = argparse.ArgumentParser(add_help=False)
    for flag in {"--algo", "--env", *defaults}:
        peek.add_argument(*_ALIASES.get(flag, (flag,)), dest=flag)
    given = vars(peek.parse_known_args(argv)[0])
    argv = list(argv)
    for flag, value in defaults.items():
        if given.get(flag) is None and "-h" not in argv and "--help" not in argv:
            argv += [flag, value]
            given[flag] = value

    def run() -> None:
        if given["--algo"] is not None:
            check_algorithm(given["--algo"])
        if given["--env"] is not None:
            check_env_id(given["--env"])
        with contextlib.ExitStack() as stack:
            stack.enter_context(_patched(sys, "argv", [prog, *argv]))
            if train:
                import rl_zoo3.train

                stack.enter_context(_patched(rl_zoo3.train, "ExperimentManager", ZooExperimentManager))
            command()

    report_errors(prog, run)
