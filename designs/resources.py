"""Refusing a design that cannot fit before anything is allocated.

A grid design estimates the peak memory of its solves (:func:`torchfem.linalg.estimate_memory`:
mesh, pattern, factor fill or multigrid levels, vectors) from the problem's size alone, and stops
with the estimate and the limit when it exceeds the memory the machine has available (or the
user's ``max_memory``), instead of failing in the allocator minutes later.
"""

from __future__ import annotations

from torchfem.errors import TorchFEMError
from torchfem.linalg import available_memory, estimate_memory
from torchfem.linalg.memory import format_bytes

__all__ = ["check_memory"]


def check_memory(shape, *, backend="auto", n_cases=1, device="cpu", limit=None):
    """Raise a TorchFEMError when a grid of ``shape`` cells would need more memory than
    ``limit`` bytes (default: what this machine has available; None when unknown: no check).
    Returns the :class:`~torchfem.linalg.MemoryEstimate`."""
    estimate = estimate_memory(tuple(shape), backend=backend, n_cases=n_cases, device=str(device))
    given = limit is not None
    limit = int(limit) if given else available_memory()
    if limit is not None and not estimate.fits(limit):
        cells = " x ".join(str(n) for n in shape)
        bound = (
            f"the max_memory limit of {format_bytes(limit)}"
            if given
            else f"the {format_bytes(limit)} available on this machine"
        )
        raise TorchFEMError(
            f"a {cells} grid needs about {format_bytes(estimate.total)} with the "
            f"{estimate.backend} solver, more than {bound}: use a coarser grid or another "
            "backend, or set max_memory (--max-memory) if the estimate is too cautious"
        )
    return estimate
