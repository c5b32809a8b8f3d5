"""Shared machinery of the constrained optimizers: flat views of the parameters, per-variable
bounds and hyperparameters, and closure evaluation with autograd Jacobians."""

from __future__ import annotations

import torch

from ..errors import TorchFEMError


def _as_values(out) -> tuple[torch.Tensor, torch.Tensor]:
    """Split a closure's return value into the objective (scalar) and constraints (m,)."""
    if isinstance(out, torch.Tensor):
        f0, g = out, None
    else:
        try:
            f0, g = out
        except (TypeError, ValueError):
            raise TorchFEMError(
                "the closure must return the objective, or (objective, constraints)"
            ) from None
    f0 = torch.as_tensor(f0)
    if f0.numel() != 1:
        raise TorchFEMError(f"the objective must be a scalar, got shape {tuple(f0.shape)}")
    f0 = f0.reshape(())
    if g is None:
        g = f0.new_zeros(0)
    elif isinstance(g, list | tuple):
        g = torch.stack([torch.as_tensor(v).reshape(()) for v in g]) if len(g) else f0.new_zeros(0)
    else:
        g = torch.as_tensor(g).reshape(-1)
    return f0, g


class ConstrainedOptimizer(torch.optim.Optimizer):
    """Base for optimizers of ``min f0(x) s.t. g_i(x) <= 0, lower <= x <= upper``.

    Subclasses see all parameters as one flat vector ``x`` (n,), with per-variable ``lower``,
    ``upper`` and any other per-group hyperparameter expanded to (n,).
    """

    def _params(self) -> list[torch.Tensor]:
        return [p for group in self.param_groups for p in group["params"]]

    def _flat(self) -> torch.Tensor:
        return torch.cat([p.detach().reshape(-1) for p in self._params()])

    def _set(self, x: torch.Tensor) -> None:
        i = 0
        with torch.no_grad():
            for p in self._params():
                p.copy_(x[i : i + p.numel()].reshape(p.shape))
                i += p.numel()

    def _group_vector(self, key: str) -> torch.Tensor:
        """Hyperparameter ``key`` per variable (n,): scalars broadcast, tensors reshape."""
        parts = []
        for group in self.param_groups:
            for p in group["params"]:
                v = torch.as_tensor(group[key], dtype=p.dtype, device=p.device)
                if v.numel() not in (1, p.numel()):
                    raise TorchFEMError(
                        f"{key} must be a scalar or have {p.numel()} values, got {v.numel()}"
                    )
                parts.append(v.expand(p.shape).reshape(-1) if v.numel() == 1 else v.reshape(-1))
        return torch.cat(parts)

    def _bounds(self) -> tuple[torch.Tensor, torch.Tensor]:
        lo, hi = self._group_vector("lower"), self._group_vector("upper")
        if not bool((lo < hi).all()):
            raise TorchFEMError("every variable needs lower < upper (fix variables outside)")
        return lo, hi

    def _evaluate(self, closure, grad: bool = True):
        """f0 (scalar), g (m,) and, if ``grad``, df0 (n,) and dg (m, n) by autograd."""
        params = self._params()
        if not grad:
            with torch.no_grad():
                f0, g = _as_values(closure())
            return f0.detach(), g.detach(), None, None
        with torch.enable_grad():
            f0, g = _as_values(closure())
            outs = [f0, *g.unbind()]
            rows = []
            for k, out in enumerate(outs):
                if not out.requires_grad:
                    rows.append(torch.zeros_like(self._flat()))
                    continue
                gr = torch.autograd.grad(
                    out, params, retain_graph=k < len(outs) - 1, allow_unused=True
                )
                rows.append(
                    torch.cat(
                        [
                            torch.zeros(p.numel(), dtype=p.dtype, device=p.device)
                            if d is None
                            else d.reshape(-1)
                            for p, d in zip(params, gr, strict=True)
                        ]
                    )
                )
        for name, v in (("objective", f0), ("constraints", g)):
            if not bool(torch.isfinite(v).all()):
                raise TorchFEMError(f"the {name} is not finite: {v.tolist()}")
        jac = torch.stack(rows)
        if not bool(torch.isfinite(jac).all()):
            raise TorchFEMError("a gradient of the objective or constraints is not finite")
        return f0.detach(), g.detach(), jac[0], jac[1:]

    def _state_vector(self, key: str):
        """Concatenate per-parameter state ``key`` into (n,), or None when not yet set."""
        parts = []
        for p in self._params():
            st = self.state[p]
            if key not in st:
                return None
            parts.append(st[key].reshape(-1))
        return torch.cat(parts)

    def _store(self, **vectors) -> None:
        """Save flat (n,) tensors sliced per parameter; anything else (step counts) as is."""
        params = self._params()
        n = sum(p.numel() for p in params)
        i = 0
        for p in params:
            st = self.state[p]
            for key, v in vectors.items():
                if isinstance(v, torch.Tensor) and v.dim() == 1 and v.numel() == n:
                    st[key] = v[i : i + p.numel()].reshape(p.shape).clone()
                else:
                    st[key] = v
            i += p.numel()
