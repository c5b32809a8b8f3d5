"""Linear elastic materials as differentiable Voigt tensors, batched per cell.

Each material returns ``C`` of shape (n, 6, 6) in 3D or (n, 3, 3) in 2D (n = 1 for uniform
parameters), Voigt order (xx, yy, zz, yz, xz, xy) with engineering shear. Parameters may be floats
or tensors of shape (n_cells,); gradients flow to tensor parameters.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from .errors import TorchFEMError

Scalar = float | torch.Tensor


def _t(x: Scalar) -> torch.Tensor:
    # Python numbers become float64 whatever the default dtype: FE accuracy needs it, and the
    # caller casts to the mesh's dtype afterwards.
    x = torch.as_tensor(x, dtype=None if torch.is_tensor(x) else torch.float64)
    if not torch.is_floating_point(x):
        x = x.double()
    return x.reshape(-1)


def reduce_to_2d(C: torch.Tensor, plane: str = "stress") -> torch.Tensor:
    """2D Voigt tensor (…, 3, 3) from a 3D one (…, 6, 6).

    Plane strain keeps the in-plane rows (ε_zz = γ_yz = γ_xz = 0); plane stress condenses out the
    out-of-plane stresses (σ_zz = τ_yz = τ_xz = 0), which is exact for any anisotropy.
    """
    a, b = [0, 1, 5], [2, 3, 4]
    Caa = C[..., a, :][..., :, a]
    if plane == "strain":
        return Caa
    if plane != "stress":
        raise TorchFEMError(f"plane must be 'stress' or 'strain', got {plane!r}")
    Cab = C[..., a, :][..., :, b]
    Cbb = C[..., b, :][..., :, b]
    return Caa - Cab @ torch.linalg.solve(Cbb, Cab.transpose(-1, -2))


class Material:
    """Base class: subclasses implement :meth:`voigt3d`."""

    density: Scalar = 1.0

    def voigt3d(self) -> torch.Tensor:
        raise NotImplementedError

    def voigt(self, dim: int = 3, plane: str = "stress") -> torch.Tensor:
        """Voigt stiffness for ``dim`` = 2 or 3, shape (n, 3, 3) or (n, 6, 6)."""
        C = self.voigt3d()
        if not torch.isfinite(C).all():
            raise TorchFEMError(f"{type(self).__name__} has non-finite parameters")
        return C if dim == 3 else reduce_to_2d(C, plane)


@dataclass
class Isotropic(Material):
    """Isotropic material from Young's modulus ``E`` (Pa or any consistent unit) and Poisson's
    ratio ``nu`` in (-1, 0.5). ``density`` is used by mass matrices."""

    E: Scalar = 1.0
    nu: Scalar = 0.3
    density: Scalar = 1.0

    def __post_init__(self):
        E, nu = _t(self.E), _t(self.nu)
        if (E <= 0).any():
            raise TorchFEMError(f"Young's modulus must be positive, got min {E.min().item():g}")
        if ((nu <= -1) | (nu >= 0.5)).any():
            raise TorchFEMError(f"Poisson's ratio must lie in (-1, 0.5), got {nu.tolist()[:4]}")

    def voigt3d(self):
        E, nu = _t(self.E), _t(self.nu)
        lam = E * nu / ((1 + nu) * (1 - 2 * nu))
        mu = E / (2 * (1 + nu))
        return _from_lame(lam, mu)

    @property
    def shear_modulus(self):
        return _t(self.E) / (2 * (1 + _t(self.nu)))


def _from_lame(lam, mu):
    lam, mu = torch.broadcast_tensors(lam, mu)
    n = len(lam)
    C = lam.new_zeros(n, 6, 6)
    C[:, :3, :3] = lam[:, None, None]
    idx = torch.arange(3)
    C[:, idx, idx] = lam[:, None] + 2 * mu[:, None]
    C[:, idx + 3, idx + 3] = mu[:, None]
    return C


@dataclass
class Cubic(Material):
    """Cubic symmetry (three constants): ``E`` and ``nu`` along the axes, shear modulus ``G``."""

    E: Scalar = 1.0
    nu: Scalar = 0.3
    G: Scalar = 0.5
    density: Scalar = 1.0

    def voigt3d(self):
        E, nu, G = torch.broadcast_tensors(_t(self.E), _t(self.nu), _t(self.G))
        return Orthotropic(E, E, E, nu, nu, nu, G, G, G).voigt3d()


@dataclass
class Orthotropic(Material):
    """Orthotropic material in its axes: moduli Ex, Ey, Ez; Poisson's ratios nu_xy, nu_xz, nu_yz
    (strain in the second axis from stress in the first); shear moduli Gyz, Gxz, Gxy."""

    Ex: Scalar = 1.0
    Ey: Scalar = 1.0
    Ez: Scalar = 1.0
    nu_xy: Scalar = 0.3
    nu_xz: Scalar = 0.3
    nu_yz: Scalar = 0.3
    Gyz: Scalar = 0.5
    Gxz: Scalar = 0.5
    Gxy: Scalar = 0.5
    density: Scalar = 1.0

    def voigt3d(self):
        Ex, Ey, Ez, nxy, nxz, nyz, Gyz, Gxz, Gxy = torch.broadcast_tensors(
            *map(
                _t,
                (
                    self.Ex,
                    self.Ey,
                    self.Ez,
                    self.nu_xy,
                    self.nu_xz,
                    self.nu_yz,
                    self.Gyz,
                    self.Gxz,
                    self.Gxy,
                ),
            )
        )
        n = len(Ex)
        S = Ex.new_zeros(n, 6, 6)  # compliance, symmetric by construction
        S[:, 0, 0], S[:, 1, 1], S[:, 2, 2] = 1 / Ex, 1 / Ey, 1 / Ez
        S[:, 0, 1] = S[:, 1, 0] = -nxy / Ex
        S[:, 0, 2] = S[:, 2, 0] = -nxz / Ex
        S[:, 1, 2] = S[:, 2, 1] = -nyz / Ey
        S[:, 3, 3], S[:, 4, 4], S[:, 5, 5] = 1 / Gyz, 1 / Gxz, 1 / Gxy
        C = torch.linalg.inv(S)
        if (torch.linalg.eigvalsh(C) <= 0).any():
            raise TorchFEMError("orthotropic constants do not give a positive-definite C")
        return C


@dataclass
class Anisotropic(Material):
    """Any symmetric positive-definite Voigt tensor ``C`` (6, 6) or (n_cells, 6, 6)."""

    C: torch.Tensor = None
    density: Scalar = 1.0

    def voigt3d(self):
        C = torch.as_tensor(self.C)
        C = C.reshape(-1, 6, 6)
        if not torch.allclose(C, C.transpose(-1, -2), rtol=1e-10, atol=1e-12 * C.abs().max()):
            raise TorchFEMError("anisotropic C must be symmetric")
        return C
