"""Evaluation that keeps the env's action masks, for SB3's callbacks and the RL Zoo.

SB3's ``evaluate_policy`` and ``EvalCallback`` call ``model.predict(obs)`` without masks, so a team policy that
was trained with masks is scored on unmasked play (on the escort env one model scored -6.66 unmasked against
-3.64 masked over 3 episodes). sb3-contrib's maskable ``evaluate_policy``
(``sb3_contrib.common.maskable.evaluation``) passes ``action_masks=get_action_masks(env)``, which every team
algorithm of this package accepts; :class:`TeamEvalCallback` is sb3-contrib's ``MaskableEvalCallback`` that
masks exactly when both sides can: the model's ``predict`` takes ``action_masks`` and the env has
``action_masks()`` (the team view always has). Otherwise it evaluates as SB3's ``EvalCallback`` does.
"""

from __future__ import annotations

import inspect
from typing import Any

from sb3_contrib.common.maskable.callbacks import MaskableEvalCallback
from sb3_contrib.common.maskable.utils import is_masking_supported

__all__ = ["TeamEvalCallback", "predict_takes_masks"]


def predict_takes_masks(model: Any) -> bool:
    """Whether ``model.predict`` accepts an ``action_masks`` argument.

    :param model: an SB3 algorithm (or anything with ``predict``)
    :return: True for this package's team algorithms and sb3-contrib's MaskablePPO
    """
    try:
        return "action_masks" in inspect.signature(model.predict).parameters
    except (TypeError, ValueError):
        return False


class TeamEvalCallback(MaskableEvalCallback):
    """``EvalCallback`` with the env's action masks when the model and the env support them.

    Every argument is SB3's ``EvalCallback``'s; ``use_masking`` (default True) may switch masking off. At the
    start of training masking is kept only if the model's ``predict`` takes ``action_masks`` and the eval env
    has ``action_masks()``; :attr:`masked` says which applies.
    """

    def __init__(self, *args: Any, use_masking: bool = True, **kwargs: Any) -> None:
        super().__init__(*args, use_masking=use_masking, **kwargs)
        self._requested_masking = use_masking
        self.masked = False

    def _init_callback(self) -> None:
        super()._init_callback()
        self.use_masking = self._requested_masking and predict_takes_masks(self.model) and is_masking_supported(self.eval_env)
        self.masked = self.use_masking
