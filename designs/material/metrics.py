"""Accuracy measures of the paper's eqs. (15)–(16) and the quantization report."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from torchfem.errors import TorchFEMError

from .adjacency import distinct_values, regions


def displacement_errors(observed, targets) -> list[float]:
    """ε_u per load case, eq. (15): max over the observed vertices v of ‖u_v − ū_v‖ / ‖ū_v‖.

    Parameters
    ----------
    observed, targets : per case (c_k, 3) tensors, S_k u_k and ū_k.

    Notes
    -----
    Vertices whose target displacement is below 1e-9 of the case's largest are skipped (their
    relative error is undefined).
    """
    out = []
    for s, t in zip(observed, targets, strict=True):
        tn = t.norm(dim=1)
        moving = tn > 1e-9 * float(tn.max())
        out.append(float(((s - t).norm(dim=1)[moving] / tn[moving]).max()))
    return out


def modulus_error(E: torch.Tensor, E_true: torch.Tensor) -> float:
    """ε_E, eq. (16): max over elements of |E_e − Ē_e| / |Ē_e|."""
    return float(((E - E_true).abs() / E_true.abs()).max())


@dataclass(frozen=True)
class Quantization:
    """Distinct materials and regions of a per-element modulus field.

    Attributes
    ----------
    tol : equality tolerance in Pa.
    n_values : distinct values up to ``tol`` (sorted values split at gaps > tol).
    n_regions : connected components of equal material over face adjacency.
    labels : (n_cells,) region index per cell.
    palette : the printable moduli (Pa) snapped to, or None.
    E_snapped : (n_cells,) moduli snapped to the palette, or None.
    eps_u_snapped : ε_u per case after snapping (a fresh forward solve), or None.
    """

    tol: float
    n_values: int
    n_regions: int
    labels: np.ndarray
    palette: tuple[float, ...] | None = None
    E_snapped: torch.Tensor | None = None
    eps_u_snapped: tuple[float, ...] | None = None


def quantize(E, pairs, tol: float, palette=None, fidelity=None) -> Quantization:
    """Count materials and regions of ``E`` (Pa); optionally snap to ``palette`` (Pa) and, given
    the :class:`~designs.material.fidelity.Fidelity`, re-solve to report ε_u of the snapped
    design."""
    n_regions, labels = regions(E, pairs, tol)
    q = dict(tol=tol, n_values=distinct_values(E, tol), n_regions=n_regions, labels=labels)
    if palette is not None:
        pal = torch.as_tensor(np.asarray(palette, dtype=np.float64)).to(E)
        if pal.dim() != 1 or len(pal) == 0 or not bool((pal > 0).all()):
            raise TorchFEMError(f"palette must be positive moduli, got {palette!r}")
        snapped = pal[torch.argmin((E[:, None] - pal[None, :]).abs(), dim=1)]
        q.update(palette=tuple(pal.tolist()), E_snapped=snapped)
        if fidelity is not None:
            with torch.no_grad():
                u = fidelity.displacements(snapped / fidelity.problem.e_ref)
            q["eps_u_snapped"] = tuple(displacement_errors(fidelity.observed(u), fidelity.targets))
    return Quantization(**q)
