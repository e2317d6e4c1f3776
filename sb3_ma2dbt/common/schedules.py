"""Picklable hyperparameter schedules, importable from any process (a saved model's zip refers to them by name)."""

from __future__ import annotations

__all__ = ["LinearSchedule"]


class LinearSchedule:
    """``x · progress_remaining``: from ``x`` at the start of ``learn`` to 0 at its end (the RL Zoo's ``lin_<x>``).

    It lives here, not in the script that uses it: a class defined in a ``__main__`` (or a worker's
    ``__mp_main__``) is pickled under that name, and no other process can load it back.

    :param initial: the value at the start
    """

    def __init__(self, initial: float) -> None:
        self.initial = initial

    def __call__(self, progress_remaining: float) -> float:
        """:param progress_remaining: SB3's remaining progress, 1 at the start of ``learn`` and 0 at its end"""
        return self.initial * progress_remaining

    def __repr__(self) -> str:
        return f"LinearSchedule({self.initial})"
