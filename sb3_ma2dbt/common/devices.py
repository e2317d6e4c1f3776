"""The torch device an algorithm is asked for: a CUDA device that is not there is an error, not a silent CPU run."""

from __future__ import annotations

from typing import Any

import torch as th

__all__ = ["check_device"]


def check_device(device: Any) -> None:
    """Refuse a CUDA device when torch cannot use it (SB3's ``get_device`` would quietly fall back to the CPU).

    :param device: the ``device`` argument of an algorithm (``"auto"``, ``"cpu"``, ``"cuda"``, ``"cuda:1"``,
        a ``torch.device``)
    :raises ValueError: for a CUDA device without CUDA, or a CUDA index beyond the devices present
    """
    if isinstance(device, str) and device == "auto":
        return
    wanted = th.device(device)
    if wanted.type != "cuda":
        return
    if not th.cuda.is_available():
        raise ValueError(
            f"device={device!r} but CUDA is not available here (torch {th.__version__}, CUDA build: "
            f"{th.version.cuda or 'none'}); pass device='cpu' or 'auto'."
        )
    if wanted.index is not None and wanted.index >= th.cuda.device_count():
        raise ValueError(f"device={device!r} but only {th.cuda.device_count()} CUDA device(s) are present.")
