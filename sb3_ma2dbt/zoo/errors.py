"""Bad input as one line: :class:`ZooInputError`, the "did you mean" hint (both defined in
:mod:`sb3_ma2dbt.common.config_checks`, re-exported here) and :func:`report_errors` (the commands'
``"<prog>: error: …"`` and exit status 1; ``SB3_MA2DBT_TRACEBACK=1`` re-raises instead)."""

from __future__ import annotations

import os
import sys
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import optuna

from sb3_ma2dbt.common.config_checks import ZooInputError, did_you_mean

__all__ = ["INPUT_ERRORS", "TRACEBACK_VARIABLE", "ZooInputError", "did_you_mean", "report_errors"]

#: Environment variable that makes :func:`run_zoo_command` re-raise instead of printing one line.
TRACEBACK_VARIABLE = "SB3_MA2DBT_TRACEBACK"


def _one_line(error: BaseException) -> str:
    """``"Type: message"`` on one line.

    :param error: the exception
    :return: the line
    """
    message = " ".join(str(error).split()) or "(no message)"
    # rl_zoo3 and our algorithms say what is wrong in ValueError / AssertionError messages; other types name themselves.
    return message if type(error) in (ZooInputError, ValueError, AssertionError) else f"{type(error).__name__}: {message}"


#: Exceptions that a bad input raises (bugs raise them too: ``SB3_MA2DBT_TRACEBACK=1`` shows the traceback).
INPUT_ERRORS = (
    ValueError,
    TypeError,
    KeyError,
    AssertionError,
    OSError,
    ImportError,
    gym.error.Error,
    optuna.exceptions.OptunaError,
)


def report_errors(prog: str, function: Callable[[], Any]) -> Any:
    """Run ``function``; a bad input becomes one line ``"<prog>: error: …"`` on stderr and exit status 1.

    :param prog: the program name for the message
    :param function: what to run
    :return: what ``function`` returns
    """
    try:
        return function()
    except INPUT_ERRORS as error:
        if os.environ.get(TRACEBACK_VARIABLE):
            raise
        print(f"{prog}: error: {_one_line(error)}", file=sys.stderr)
        raise SystemExit(1) from None
