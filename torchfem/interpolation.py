"""Material interpolation laws: stiffness scale as a differentiable function of density.

Each law maps densities ``x`` in [0, 1] (any shape) to a Young's modulus ``E(x)`` of the same shape,
with ``E(0) = E_min`` and ``E(1) = E0``. Pass the result as ``scale`` to
:meth:`torchfem.Elasticity.solve` (with the material's E = 1) or multiply a material tensor by it.
All are plain torch expressions, so autograd gives their derivatives.
"""

from __future__ import annotations

import torch

from .errors import TorchFEMError

__all__ = ["INTERPOLATIONS", "interpolate", "pedersen", "ramp", "simp"]


def _check(E0, E_min):
    if not (0 <= E_min < E0):
        raise TorchFEMError(f"need 0 <= E_min < E0, got E_min={E_min}, E0={E0}")


def simp(x: torch.Tensor, penal: float = 3.0, *, E0: float = 1.0, E_min: float = 1e-9):
    """Modified SIMP (Sigmund 2007, top88): ``E = E_min + x**penal * (E0 - E_min)``.

    Parameters
    ----------
    x : densities in [0, 1], any shape.
    penal : penalization exponent p >= 1.
    E0, E_min : Young's modulus of solid and of void (E_min > 0 keeps K regular).

    Examples
    --------
    >>> float(simp(torch.tensor(0.5), 3.0, E_min=0.0))
    0.125
    """
    _check(E0, E_min)
    if penal < 1:
        raise TorchFEMError(f"penal must be >= 1, got {penal}")
    return E_min + x**penal * (E0 - E_min)


def ramp(x: torch.Tensor, q: float = 8.0, *, E0: float = 1.0, E_min: float = 1e-9):
    """RAMP (Stolpe & Svanberg 2001): ``E = E_min + x / (1 + q (1 - x)) * (E0 - E_min)``.

    Unlike SIMP its slope at x = 0 is non-zero (1 / (1 + q)), which matters for design-dependent
    loads.

    Examples
    --------
    >>> round(float(ramp(torch.tensor(0.5), 8.0, E_min=0.0)), 6)
    0.1
    """
    _check(E0, E_min)
    if q < 0:
        raise TorchFEMError(f"q must be >= 0, got {q}")
    return E_min + x / (1 + q * (1 - x)) * (E0 - E_min)


def pedersen(
    x: torch.Tensor, penal: float = 3.0, mu: float = 0.25, *, E0: float = 1.0, E_min: float = 1e-9
):
    """SIMP with a linear law below ``mu`` (Pedersen 2000), the self-weight law of Martínez et al.
    (2015, §5.1, eq. 3):

    ``E = E_min + x**p (E0 - E_min)`` for ``x > mu`` and ``E = E_min + x mu**(p-1) (E0 - E_min)``
    for ``x <= mu``. The two branches meet at ``x = mu``; the linear part keeps the ratio of
    self-weight to stiffness bounded as x → 0 (plain SIMP lets it blow up like x**(1-p)).

    Examples
    --------
    >>> round(float(pedersen(torch.tensor(0.1, dtype=torch.float64), 3.0, 0.25, E_min=0.0)), 8)
    0.00625
    """
    _check(E0, E_min)
    if not (0 < mu <= 1):
        raise TorchFEMError(f"mu must be in (0, 1], got {mu}")
    if penal < 1:
        raise TorchFEMError(f"penal must be >= 1, got {penal}")
    low = x * mu ** (penal - 1)
    # clamp inside the power so the unused branch never produces NaN gradients
    high = torch.clamp(x, min=mu) ** penal
    return E_min + torch.where(x > mu, high, low) * (E0 - E_min)


INTERPOLATIONS = {"simp": simp, "ramp": ramp, "pedersen": pedersen}


def interpolate(name: str, x: torch.Tensor, **params) -> torch.Tensor:
    """Apply the law ``name`` (``"simp"``, ``"ramp"`` or ``"pedersen"``) to ``x``."""
    try:
        law = INTERPOLATIONS[name]
    except KeyError:
        raise TorchFEMError(
            f"unknown interpolation {name!r}; choose one of {sorted(INTERPOLATIONS)}"
        ) from None
    return law(x, **params)
