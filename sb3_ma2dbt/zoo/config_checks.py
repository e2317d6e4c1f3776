"""Every config entry checked before it reaches the algorithm: a key that is neither an RL Zoo key (:data:`ZOO_KEYS`)
nor an argument of the algorithm, and a ``policy_kwargs`` key that the policy does not take, are errors that name the
key, the entry and the closest valid key (those checks are :mod:`sb3_ma2dbt.common.config_checks`', which needs no
zoo extra, re-exported here); ``key:value`` command-line items read as YAML (:func:`parse_kwargs`)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import yaml

from sb3_ma2dbt.common.config_checks import (
    ZOO_KEYS,
    ZooInputError,
    accepted_arguments,
    check_hyperparameters,
    check_policy_kwargs,
)

__all__ = ["ZOO_KEYS", "accepted_arguments", "check_hyperparameters", "check_policy_kwargs", "parse_kwargs"]


def parse_kwargs(items: Sequence[str] | None) -> dict[str, Any]:
    """``["key:value", ...]`` → dict, each value read as YAML (``max_cycles:200``, ``level:jam3``, ``x:[1, 2]``).

    :param items: the command-line items (None: none)
    :return: the keyword arguments
    """
    kwargs: dict[str, Any] = {}
    for item in items or []:
        key, sep, value = item.partition(":")
        if not sep or not key:
            raise ZooInputError(f"expected key:value, got {item!r}")
        try:
            kwargs[key] = yaml.safe_load(value)
        except yaml.YAMLError as error:
            raise ZooInputError(f"cannot read the value of {key!r} ({value!r}): {error}") from error
    return kwargs
