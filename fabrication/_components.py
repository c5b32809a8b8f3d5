"""Thresholding and connected-component filtering of density fields (2D and 3D)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from torchfem.errors import TorchFEMError


@dataclass(frozen=True)
class ComponentReport:
    """What component filtering kept and removed.

    Attributes
    ----------
    kept, removed : number of connected solid components kept / removed.
    removed_cells : cells removed.
    removed_measure : area (2D) or volume (3D) removed, in the units of ``cell_size``.
    rule : ``"anchored"``, ``"largest"`` or ``"all"``.
    """

    kept: int
    removed: int
    removed_cells: int
    removed_measure: float
    rule: str

    def as_dict(self) -> dict:
        return {
            "kept": self.kept,
            "removed": self.removed,
            "removed_cells": self.removed_cells,
            "removed_measure": self.removed_measure,
            "rule": self.rule,
        }


def threshold(density, level: float = 0.5) -> np.ndarray:
    """Solid mask ``density > level``.

    Parameters
    ----------
    density : (nx, ny[, nz]) array in [0, 1].
    level : threshold in the open interval (0, 1).

    Raises
    ------
    TorchFEMError
        For a level outside (0, 1), non-finite values, or a field that is all void or all solid
        after thresholding (there is nothing to cut or print).
    """
    level = float(level)
    if not 0.0 < level < 1.0:
        raise TorchFEMError(f"threshold must be in the open interval (0, 1), got {level}")
    density = np.asarray(density)
    if density.ndim not in (2, 3):
        raise TorchFEMError(f"density must be a 2D or 3D array, got shape {density.shape}")
    if not np.all(np.isfinite(density)):
        raise TorchFEMError("density contains NaN or inf")
    mask = density > level
    if not mask.any():
        raise TorchFEMError(f"the field is all void at threshold {level}: nothing to fabricate")
    if mask.all():
        raise TorchFEMError(
            f"the field is all solid at threshold {level}: the part is the whole design domain"
        )
    return mask


def keep_components(
    mask, anchors=None, *, rule: str = "anchored", cell_measure: float = 1.0
) -> tuple[np.ndarray, ComponentReport]:
    """Keep the solid components a fabricated part needs.

    Components are face-connected (4-neighbours in 2D, 6 in 3D): parts that only touch at a corner
    or an edge fall apart when cut or printed.

    Parameters
    ----------
    mask : (nx, ny[, nz]) bool solid mask.
    anchors : same shape, bool: cells at supports or loads. Used by ``rule="anchored"``.
    rule : ``"anchored"`` keeps components touching an anchor (the largest one when no anchor is
        solid), ``"largest"`` keeps the largest component, ``"all"`` keeps everything.
    cell_measure : area or volume of one cell, for the report.

    Returns
    -------
    kept : bool mask, same shape.
    report : :class:`ComponentReport`.
    """
    mask = np.asarray(mask, dtype=bool)
    if rule not in ("anchored", "largest", "all"):
        raise TorchFEMError(f"rule must be 'anchored', 'largest' or 'all', got {rule!r}")
    labels, n = ndimage.label(mask)
    if n == 0:
        raise TorchFEMError("the solid mask is empty: nothing to fabricate")
    sizes = np.bincount(labels.ravel(), minlength=n + 1)
    sizes[0] = 0
    keep = np.zeros(n + 1, dtype=bool)
    if rule == "all":
        keep[1:] = True
    else:
        if rule == "anchored" and anchors is not None:
            anchors = np.asarray(anchors, dtype=bool)
            if anchors.shape != mask.shape:
                raise TorchFEMError(
                    f"anchors must have the field's shape {mask.shape}, got {anchors.shape}"
                )
            keep[np.unique(labels[anchors & mask])] = True
            keep[0] = False
        if not keep.any():
            keep[int(np.argmax(sizes))] = True
    kept = keep[labels]
    removed_cells = int(mask.sum() - kept.sum())
    report = ComponentReport(
        kept=int(keep.sum()),
        removed=int(n - keep.sum()),
        removed_cells=removed_cells,
        removed_measure=removed_cells * float(cell_measure),
        rule=rule if rule != "anchored" or anchors is not None else "largest",
    )
    return kept, report
