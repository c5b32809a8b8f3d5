"""Stress measures for density designs: relaxation, aggregation and local constraints.

A density design's stress is read in the solid material: ``σ_e = C_0 B u_e`` at the cell's
points (:meth:`torchfem.Solution.stress` with ``solid=True``), compared with the limit σ_lim.
Void cells carry no stress, but their solid stress does not vanish (the "singularity" of stress
constraints, Kirsch 1990), so the measure is *relaxed* by a factor η(x) that is 1 for solid
cells and falls to 0 with the density (:func:`relaxation`). A design has one stress per cell;
an optimizer sees them as

* one aggregate (:func:`aggregate`: p-norm, p-mean or KS of the relaxed stresses), rescaled
  each iteration towards the true maximum (:class:`AdaptiveNormalization`, Le et al. 2010), or
* one constraint per cell, folded into the objective by an augmented Lagrangian
  (:class:`AugmentedLagrangian`, PolyStress: Giraldo-Londoño & Paulino 2021).

Every function is plain torch and differentiable; the von Mises and J2 invariants are
:func:`torchfem.quantities.von_mises` and :func:`j2`.

Examples
--------
>>> import torch
>>> x = torch.tensor([1.0, 0.5, 0.0], dtype=torch.float64)
>>> sigma = torch.tensor([90.0, 120.0, 300.0], dtype=torch.float64)   # solid von Mises, MPa
>>> relaxed = relaxation(x, "qp", q=0.5) * sigma
>>> [round(v, 1) for v in relaxed.tolist()]
[90.0, 83.7, 0.0]
"""

from __future__ import annotations

import math

import torch

from .errors import TorchFEMError
from .quantities import ks, p_norm, von_mises

__all__ = [
    "AdaptiveNormalization",
    "AugmentedLagrangian",
    "RELAXATIONS",
    "AGGREGATES",
    "aggregate",
    "j2",
    "polynomial_vanishing",
    "relaxation",
]

RELAXATIONS = ("qp", "epsilon", "none")
AGGREGATES = ("pnorm", "pmean", "ks")


def j2(stress: torch.Tensor, plane: str = "stress", nu: float | None = None) -> torch.Tensor:
    """The second invariant of the deviatoric stress, ``J2 = σ_vm² / 3`` (..., from Voigt
    stresses (..., 3) or (..., 6)); yield by von Mises' criterion at ``J2 = κ²`` with κ the
    yield stress in shear (σ_y / √3)."""
    return von_mises(stress, plane=plane, nu=nu) ** 2 / 3


def relaxation(x: torch.Tensor, kind: str = "qp", *, q: float = 0.5, eps: float = 0.2):
    """The factor η(x) (same shape as ``x``) that relaxes a solid stress in a cell of density
    ``x`` ∈ [0, 1]: η(1) = 1, η(0) = 0, with a finite slope everywhere.

    * ``"qp"`` (Bruggi 2008): ``((x + δ)^q − δ^q) / ((1 + δ)^q − δ^q)`` with δ = 1e-3, q ∈ (0, 1]
      — x^q with the infinite slope of q < 1 at 0 shifted away (slope ≤ q δ^(q−1)).
    * ``"epsilon"`` (Cheng & Guo 1997, in the form of Duysinx & Bendsøe 1998): ``x / (x + ε (1
      − x))``; ``σ η(x) ≤ σ_lim`` is their ε-relaxed constraint ``x (σ/σ_lim − 1) ≤ ε (1 −
      x)``.
    * ``"none"``: η = 1 (no relaxation).
    """
    if kind == "qp":
        if not 0 < q <= 1:
            raise TorchFEMError(f"the qp relaxation needs 0 < q <= 1, got q={q}")
        d = 1e-3
        return ((x + d) ** q - d**q) / ((1 + d) ** q - d**q)
    if kind == "epsilon":
        if not 0 < eps < 1:
            raise TorchFEMError(f"the epsilon relaxation needs 0 < eps < 1, got eps={eps}")
        return x / (x + eps * (1 - x))
    if kind == "none":
        return torch.ones_like(x)
    raise TorchFEMError(f"relaxation must be one of {RELAXATIONS}, got {kind!r}")


def aggregate(values: torch.Tensor, kind: str = "pnorm", *, p: float = 8.0, rho: float = 50.0):
    """One differentiable stand-in for ``max(values)`` (last axis):

    * ``"pnorm"``: ``(Σ v^p)^(1/p)`` ≥ max (Duysinx & Sigmund 1998);
    * ``"pmean"``: ``(Σ v^p / n)^(1/p)`` ≤ max;
    * ``"ks"``: ``max + log(Σ exp(ρ (v − max))) / ρ`` ≥ max, for values of order one
      (normalized stresses σ/σ_lim) — :func:`torchfem.quantities.ks`.

    All three approach the maximum as p, ρ → ∞; :class:`AdaptiveNormalization` closes the gap
    at finite p.
    """
    if kind == "pnorm":
        return p_norm(values, p)
    if kind == "pmean":
        return p_norm(values, p) / values.shape[-1] ** (1 / p)
    if kind == "ks":
        return ks(values, rho)
    raise TorchFEMError(f"aggregate must be one of {AGGREGATES}, got {kind!r}")


class AdaptiveNormalization:
    """Le et al. (2010)'s adaptive normalization: ``c · aggregate`` tracks the true maximum.

    After each iteration ``update(max, aggregate)`` sets ``c ← α max / aggregate + (1 − α) c``
    (α = 1: the last ratio; smaller α damps oscillations between iterations). ``c`` is a
    constant within an iteration, so the gradient is that of the aggregate times ``c``; it is
    piecewise constant and the design converges as ``c`` does.

    Examples
    --------
    >>> n = AdaptiveNormalization(alpha=0.5)
    >>> round(n.update(max_value=1.2, aggregate=1.5), 6)      # the first ratio
    0.8
    >>> round(n.update(max_value=1.0, aggregate=1.25), 6)     # damped: (0.8 + 0.8) / 2
    0.8
    """

    def __init__(self, alpha: float = 0.5):
        if not 0 < alpha <= 1:
            raise TorchFEMError(f"alpha must be in (0, 1], got {alpha}")
        self.alpha, self.c = float(alpha), None

    def update(self, max_value: float, aggregate: float) -> float:
        ratio = float(max_value) / float(aggregate)
        if not math.isfinite(ratio) or ratio <= 0:
            raise TorchFEMError(f"cannot normalize: max {max_value}, aggregate {aggregate}")
        self.c = ratio if self.c is None else self.alpha * ratio + (1 - self.alpha) * self.c
        return self.c

    def state_dict(self) -> dict:
        return {"alpha": self.alpha, "c": self.c}

    def load_state_dict(self, state: dict) -> None:
        self.alpha, self.c = state["alpha"], state["c"]


def polynomial_vanishing(ratio: torch.Tensor, eta: torch.Tensor) -> torch.Tensor:
    """PolyStress's constraint per cell, ``g = η (s³ + s)`` with ``s = ratio − 1`` (ratio the
    solid stress over the limit, η the relaxation): ``g ≤ 0`` ⇔ ratio ≤ 1 wherever η > 0, and
    the constraint vanishes with the cell (η → 0). The cubic term steepens it above the limit."""
    s = ratio - 1
    return eta * (s**3 + s)


class AugmentedLagrangian:
    """Local constraints ``g_j ≤ 0`` (j = 1..n) folded into the objective (PolyStress,
    Giraldo-Londoño & Paulino 2021, eqs. 10–14):

    ``P(g) = (1/n) Σ_j λ_j h_j + μ/2 h_j²``, ``h_j = max(g_j, −λ_j/μ)``,

    minimized together with the objective for fixed λ, μ; then :meth:`update` sets
    ``λ ← λ + μ h(g)`` and ``μ ← min(α μ, μ_max)``. λ ≥ 0 by construction.

    Parameters
    ----------
    n : number of constraints.
    mu0, mu_max, alpha : the penalty's start, cap and growth factor (PolyStress: 10, 10⁴, 1.1).

    Examples
    --------
    >>> al = AugmentedLagrangian(2, mu0=10.0)
    >>> g = torch.tensor([0.5, -1.0], dtype=torch.float64)
    >>> round(float(al(g)), 4), al.update(g).tolist()
    (0.625, [5.0, 0.0])
    """

    def __init__(self, n: int, *, mu0: float = 10.0, mu_max: float = 1e4, alpha: float = 1.1):
        if not (0 < mu0 <= mu_max and alpha >= 1):
            raise TorchFEMError(
                f"need 0 < mu0 <= mu_max and alpha >= 1, got {mu0}, {mu_max}, {alpha}"
            )
        self.n, self.mu, self.mu_max, self.alpha = int(n), float(mu0), float(mu_max), alpha
        self.lam: torch.Tensor | None = None

    def _multipliers(self, g: torch.Tensor) -> torch.Tensor:
        if self.lam is None:
            self.lam = torch.zeros(self.n, dtype=g.dtype, device=g.device)
        if g.shape != (self.n,):
            raise TorchFEMError(f"expected {self.n} constraint values, got {tuple(g.shape)}")
        return self.lam

    def h(self, g: torch.Tensor) -> torch.Tensor:
        """``max(g, −λ/μ)`` (n,)."""
        lam = self._multipliers(g)
        return torch.maximum(g, -lam / self.mu)

    def __call__(self, g: torch.Tensor) -> torch.Tensor:
        """The penalty term P(g) (scalar), differentiable in ``g``."""
        h = self.h(g)
        return (self._multipliers(g) * h + self.mu / 2 * h**2).sum() / self.n

    def update(self, g: torch.Tensor) -> torch.Tensor:
        """The multiplier and penalty update after an (approximate) minimization; returns λ."""
        g = g.detach()
        self.lam = self._multipliers(g) + self.mu * self.h(g)
        self.mu = min(self.alpha * self.mu, self.mu_max)
        return self.lam

    def state_dict(self) -> dict:
        return {"mu": self.mu, "lam": None if self.lam is None else self.lam.clone()}

    def load_state_dict(self, state: dict) -> None:
        self.mu, self.lam = float(state["mu"]), state["lam"]
