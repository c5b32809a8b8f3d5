"""The properties the frequency design tunes: the counted natural frequencies of a model as a
differentiable function φ(α) of its design parameters (Musialski et al. 2016, §6.1), with locked
pairs as (mean, split) and, for vertical bending, the classification shortfalls."""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

from torchfem.errors import TorchFEMError

from .bar import ExtrudedBar, Modes
from .problem import Problem, Settings


@dataclass
class FrequencyProperties:
    """φ(α): the counted frequencies (Hz) of the bar, with locked pairs as (mean, split).

    Call it with α (m,) to get φ (k,), or (2k,) with ``purity``: then the k frequencies are
    followed by one classification shortfall per counted mode (target 0;
    :meth:`targets_and_scales` gives targets and scales of the whole vector): how far its z share
    of kinetic energy lies below ``purity``, plus how far the share of any other even mode
    between it and the previous counted one lies above 1 − ``purity``. ``last`` keeps the modes
    of the latest call.

    Why: with ``modes="vertical"`` a mode counts when its share z > 0.5. Where a bending mode
    veers with the first longitudinal mode (they couple because the bar is carved from below
    only), both hybrids sit near z = 0.5 and the vertical/other split flips between them from
    one step to the next, so φ jumps; worse, a target beyond the counted branch's turning point
    drives the optimizer onto that ridge from either side, and it stalls there. The shortfalls
    are 0 (without gradient) while the split is clear; on a hybrid their exact gradients
    (:meth:`~designs.frequency.ExtrudedBar.vertical_share_with_grad`) separate the pair. Members
    of a repeated cluster (basis-dependent shares) are not held.
    """

    bar: ExtrudedBar
    n_targets: int
    modes: str = "vertical"
    lock: tuple = ()
    extra_modes: int = 8
    purity: float = 0.0
    last: Modes | None = field(default=None, repr=False)

    def counted(self, m: Modes) -> torch.Tensor:
        """Indices of the counted modes among the computed ones."""
        if self.modes == "all":
            idx = list(range(len(m.kind)))
        else:
            idx = [i for i, k in enumerate(m.kind) if k == "vertical"]
        return torch.as_tensor(idx[: self.n_targets], dtype=torch.long)

    def __call__(self, alpha: torch.Tensor) -> torch.Tensor:
        from torchfem.linalg.eigen import cluster_means, eigenvalue_clusters

        n = self.n_targets * (3 if self.modes == "vertical" else 1) + self.extra_modes
        if not self.bar.is_valid(alpha):
            # a folded outline (cage): no physical spectrum; the optimizer rejects the step
            return torch.full((self.n_targets,), torch.nan, dtype=alpha.dtype)
        m = self.bar.modes(alpha, n, grad=False)
        self.last = m
        idx = self.counted(m)
        if len(idx) < self.n_targets:
            raise TorchFEMError(
                f"only {len(idx)} {self.modes} modes among the first {n}: raise extra_modes"
            )
        # repeated eigenvalues: only symmetric functions of a cluster are differentiable
        clusters = eigenvalue_clusters(m.eigenvalues.detach(), 1e-7)
        counted = set(idx.tolist())
        need = sorted(counted | {i for c in clusters if counted.intersection(c) for i in c})
        need_t = torch.as_tensor(need, dtype=torch.long)
        lam = (
            m.eigenvalues.detach()
            .to(alpha)
            .index_put((need_t,), self.bar.eigenvalues_with_grad(alpha, m, need))
        )
        lam = cluster_means(lam, clusters)
        f = torch.sqrt(lam[idx].clamp_min(0)) / (2 * torch.pi)
        out = list(f.unbind())
        for i, j in self.lock:
            mean, split = 0.5 * (f[i] + f[j]), f[j] - f[i]
            out[i], out[j] = mean, split
        if self._holds_purity:
            out += self._shortfalls(alpha, m, idx.tolist(), clusters)
        return torch.stack(out)

    def _shortfalls(self, alpha, m: Modes, counted: list, clusters) -> list:
        """Per counted mode c_i: max(0, purity − z) of its own share, plus max(0, z − (1 −
        purity)) of every other even mode between c_{i−1} and c_i (the modes that would take
        its place if their share crossed 0.5)."""
        skip = {i for c in clusters for i in c}  # shares of cluster members depend on the basis
        share, even = m.vertical_share, m.even
        out, prev = [], -1
        for c in counted:
            terms = []
            if share[c] < self.purity and c not in skip:
                terms.append(self.purity - self.bar.vertical_share_with_grad(alpha, m, c))
            for j in range(prev + 1, c):
                if even[j] and share[j] > 1 - self.purity and j not in skip:
                    z = self.bar.vertical_share_with_grad(alpha, m, j)
                    terms.append(z - (1 - self.purity))
            out.append(torch.stack(terms).sum() if terms else torch.zeros((), dtype=alpha.dtype))
            prev = c
        return out

    @property
    def _holds_purity(self) -> bool:
        return self.modes == "vertical" and self.purity > 0

    def targets_and_scales(self, targets) -> tuple[torch.Tensor, torch.Tensor]:
        """Targets and scales of φ: the frequencies relative to their targets (a locked pair's
        split to 0 relative to its pitch), the purity shortfalls to 0 in units of 1."""
        t = torch.as_tensor(targets, dtype=torch.float64).clone()
        s = t.clone()
        for _i, j in self.lock:
            t[j] = 0.0  # the split of a locked pair goes to zero, measured relative to its pitch
        if self._holds_purity:
            t = torch.cat([t, torch.zeros(len(t), dtype=t.dtype)])
            s = torch.cat([s, torch.ones(len(s), dtype=s.dtype)])
        return t, s


def frequency_properties(
    problem: Problem, settings: Settings | None = None, model: ExtrudedBar | None = None
) -> FrequencyProperties:
    """The property function φ(α) of a problem, on ``model`` (default: the problem's model,
    :func:`~designs.frequency.build_model`); ``settings`` gives the spare modes."""
    from .model import build_model

    p = problem.resolved()
    model = build_model(p) if model is None else model
    extra = (Settings() if settings is None else settings).spare_modes(p)
    return FrequencyProperties(model, len(p.targets), p.modes, tuple(p.lock), extra, p.purity)


def check_pairs_locked(bell, problem: Problem, extra_modes: int) -> None:
    """Refuse targets that would split a degenerate pair of the start shape: only the pair's
    mean is differentiable there (and a round bell keeps its pairs), so two counted members of
    one pair must be locked to one tone."""
    from torchfem.linalg.eigen import eigenvalue_clusters

    k = len(problem.targets)
    m = bell.modes(torch.zeros(bell.n_params, dtype=torch.float64), k + extra_modes, False)
    locked = set(problem.lock)
    for group in eigenvalue_clusters(m.eigenvalues.detach(), 1e-7):
        inside = tuple(i for i in group if i < k)
        if len(inside) >= 2 and not (len(inside) == 2 and inside in locked):
            f = float(m.frequencies[inside[0]])
            raise TorchFEMError(
                f"modes {', '.join(map(str, inside))} of the bell are a degenerate pair at "
                f"{f:.1f} Hz: give them one target and lock them (lock=({inside[0]}, "
                f"{inside[1]}), CLI --lock {inside[0]},{inside[1]})"
            )
