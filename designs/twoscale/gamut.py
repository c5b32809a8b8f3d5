"""Material property gamuts: the properties a cell's microstructure can reach, as Φ(p) ≤ 0.

A cell's property vector is ``p = [ρ, e₁, …, e_k]``: its density (solid fraction) followed by the
engineering constants of one symmetry class, moduli relative to the stiffest base material
(E₀ = 1). Zhu et al. 2017 (§6) optimize ``p`` per cell under ``Φ(p) ≤ 0``.

- :class:`Gamut` is the interface a two-scale design uses: ``phi`` (differentiable), ``stiffness``
  (the Voigt tensor of each cell's ``p``), the box ``lower``/``upper``, and ``properties`` (from a
  homogenized tensor back to ``p``).
- :class:`AnalyticGamut` is the paper's analytic gamut ``E ≤ ρ^q E₀`` (isotropic, fixed ν): the
  SIMP law as a bound instead of an equality.
"""

from __future__ import annotations

import torch

from torchfem.errors import TorchFEMError
from torchfem.homogenization import fit_symmetry

#: Engineering constants after the density, per symmetry class (2D).
CONSTANTS_2D = {
    "isotropic": ("E", "nu"),
    "cubic": ("E", "nu", "G"),
    "orthotropic": ("Ex", "Ey", "nu_xy", "Gxy"),
}


def stiffness_2d(symmetry: str, e: torch.Tensor) -> torch.Tensor:
    """Plane Voigt stiffness (n, 3, 3) from engineering constants ``e`` (n, k) of ``symmetry``.

    The constants are those :func:`torchfem.homogenization.fit_symmetry` reports for a 2D tensor,
    so ``stiffness_2d(kind, constants)`` inverts it. Differentiable in ``e``.

    Examples
    --------
    >>> C = stiffness_2d("cubic", torch.tensor([[0.5, 0.3, 0.1]], dtype=torch.float64))
    >>> fit = fit_symmetry(C[0], "cubic").constants
    >>> [round(fit[k], 12) for k in ("E", "nu", "G")]
    [0.5, 0.3, 0.1]
    """
    if symmetry not in CONSTANTS_2D:
        raise TorchFEMError(f"symmetry must be one of {sorted(CONSTANTS_2D)}, got {symmetry!r}")
    if e.ndim != 2 or e.shape[1] != len(CONSTANTS_2D[symmetry]):
        raise TorchFEMError(
            f"{symmetry} constants {CONSTANTS_2D[symmetry]} need shape (n, "
            f"{len(CONSTANTS_2D[symmetry])}), got {tuple(e.shape)}"
        )
    if symmetry == "isotropic":
        E, nu = e.unbind(1)
        Ex, Ey, nxy, G = E, E, nu, E / (2 * (1 + nu))
    elif symmetry == "cubic":
        E, nu, G = e.unbind(1)
        Ex, Ey, nxy = E, E, nu
    else:
        Ex, Ey, nxy, G = e.unbind(1)
    # C = S⁻¹ with S = [[1/Ex, −ν/Ex, 0], [−ν/Ex, 1/Ey, 0], [0, 0, 1/G]], written out
    d = 1 - nxy**2 * Ey / Ex
    C = torch.zeros(e.shape[0], 3, 3, dtype=e.dtype, device=e.device)
    C[:, 0, 0] = Ex / d
    C[:, 1, 1] = Ey / d
    C[:, 0, 1] = C[:, 1, 0] = nxy * Ey / d
    C[:, 2, 2] = G
    return C


class Gamut:
    """The set of reachable property vectors ``p = [ρ, e…]`` of one symmetry class (2D).

    Subclasses implement :meth:`phi`. ``lower``/``upper`` bound each coordinate of ``p`` (the
    optimizer's box; the normalized space of the paper maps it to the unit cube).
    """

    symmetry: str
    lower: torch.Tensor
    upper: torch.Tensor

    @property
    def names(self) -> tuple[str, ...]:
        return ("density", *CONSTANTS_2D[self.symmetry])

    def phi(self, p: torch.Tensor) -> torch.Tensor:
        """Level set per row of ``p`` (n, len(names)): ≤ 0 inside the gamut; differentiable."""
        raise NotImplementedError

    def stiffness(self, p: torch.Tensor) -> torch.Tensor:
        """Voigt stiffness (n, 3, 3) of each cell's properties (relative to E₀ = 1)."""
        return stiffness_2d(self.symmetry, p[:, 1:])

    def normalize(self, p: torch.Tensor) -> torch.Tensor:
        """``p`` mapped to the unit cube of the box."""
        lo, hi = self.lower.to(p), self.upper.to(p)
        return (p - lo) / (hi - lo)

    def properties(self, C, density: float) -> torch.Tensor:
        """``p`` (len(names),) of a homogenized 2D tensor ``C`` projected onto this class."""
        fit = fit_symmetry(C, self.symmetry)
        return torch.tensor(
            [density, *(fit.constants[k] for k in CONSTANTS_2D[self.symmetry])],
            dtype=torch.float64,
        )


class AnalyticGamut(Gamut):
    """Isotropic cells with ``E ≤ ρ^exponent`` (E relative to E₀) and a fixed Poisson ratio.

    ``p = [ρ, E, ν]``; ``ν`` is held at ``nu`` by the box. ``phi = E − ρ^exponent``.

    Examples
    --------
    >>> g = AnalyticGamut(exponent=3.0, nu=0.3)
    >>> g.phi(torch.tensor([[0.5, 0.1, 0.3]], dtype=torch.float64)) <= 0
    tensor([True])
    """

    symmetry = "isotropic"

    def __init__(self, exponent: float = 3.0, nu: float = 0.3):
        if exponent < 1:
            raise TorchFEMError(f"exponent must be ≥ 1, got {exponent}")
        if not -1 < nu < 0.5:
            raise TorchFEMError(f"nu must lie in (−1, 0.5), got {nu}")
        self.exponent, self.nu = float(exponent), float(nu)
        self.lower = torch.tensor([0.0, 0.0, nu], dtype=torch.float64)
        self.upper = torch.tensor([1.0, 1.0, nu], dtype=torch.float64)

    def phi(self, p: torch.Tensor) -> torch.Tensor:
        return p[:, 1] - p[:, 0].clamp_min(0) ** self.exponent
