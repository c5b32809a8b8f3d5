"""Torch devices from what a user types: ``None``, ``"cpu"``, ``"cuda"``, ``"cuda:1"``, ``"mps"``
or a :class:`torch.device`, checked before any tensor is made there."""

from __future__ import annotations

import torch

from .errors import TorchFEMError

__all__ = ["resolve_device"]


def resolve_device(device=None) -> torch.device:
    """The :class:`torch.device` for ``device`` (``None``: the CPU), or a TorchFEMError naming
    the value and the devices this machine has."""
    if device is None:
        return torch.device("cpu")
    if isinstance(device, torch.device):
        dev = device
    else:
        try:
            dev = torch.device(str(device).strip())
        except (RuntimeError, ValueError):
            raise TorchFEMError(
                f"device {device!r} is not a torch device; use one of {', '.join(_available())}"
            ) from None
    if dev.type == "cuda":
        count = torch.cuda.device_count() if torch.cuda.is_available() else 0
        if count == 0 or (dev.index is not None and dev.index >= count):
            raise TorchFEMError(
                f"device {device!r} is not available here; use one of {', '.join(_available())}"
            )
    elif dev.type == "mps" and not (
        hasattr(torch.backends, "mps") and torch.backends.mps.is_available()
    ):
        raise TorchFEMError(f"device {device!r} is not available here; use one of cpu")
    elif dev.type not in ("cpu", "cuda", "mps"):
        raise TorchFEMError(
            f"device {device!r} is not supported; use one of {', '.join(_available())}"
        )
    return dev


def _available() -> list[str]:
    out = ["cpu"]
    if torch.cuda.is_available():
        out += ["cuda"] + [f"cuda:{i}" for i in range(torch.cuda.device_count())]
    if hasattr(torch.backends, "mps") and torch.backends.mps.is_available():
        out.append("mps")
    return out
