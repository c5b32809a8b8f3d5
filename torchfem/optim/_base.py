"""Shared machinery of the constrained optimizers: flat views of the parameters, per-variable
bounds and hyperparameters, and closure evaluation with autograd Jacobians."""

from __future__ import annotations

import torch

from ..errors import TorchFEMError


def _as_values(out) -> tuple[torch.Tensor, torch.Tensor, list[torch.Tensor] | None]:
    """Split a closure's return value into the objective (scalar), the constraints (m,) and,
    when the closure gave them as a list, those m scalars (each has its own graph, so a NaN
    derivative in one cannot spread to the others' gradients); None when it gave a tensor."""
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
        return f0, f0.new_zeros(0), []
    if isinstance(g, list | tuple):
        parts = [torch.as_tensor(v).reshape(()) for v in g]
        return f0, torch.stack(parts) if parts else f0.new_zeros(0), parts
    return f0, torch.as_tensor(g).reshape(-1), None


def _check_values(f0: torch.Tensor, g: torch.Tensor) -> None:
    """Raise naming the objective or the constraint indices whose value is NaN or inf."""
    parts = []
    if not bool(torch.isfinite(f0)):
        parts.append(f"the objective is not finite ({float(f0.detach())})")
    bad = torch.nonzero(~torch.isfinite(g)).reshape(-1).tolist()
    if bad:
        values = ", ".join(f"{k}: {float(g[k].detach())}" for k in bad[:5])
        more = ", …" if len(bad) > 5 else ""
        parts.append(
            f"constraint {bad[0]} is not finite"
            if len(bad) == 1
            else f"{len(bad)} constraints are not finite"
        )
        parts[-1] += f" ({values}{more})"
    if parts:
        raise TorchFEMError("; ".join(parts))


def _entry_name(i: int, params: list[torch.Tensor]) -> str:
    """Flat variable index ``i`` as an index into its parameter: ``x[3]``, or ``params[1][0, 2]``
    when the optimizer has several parameters."""
    for j, p in enumerate(params):
        if i < p.numel():
            idx = [int(v) for v in torch.unravel_index(torch.tensor(i), p.shape)] if p.dim() else []
            name = "x" if len(params) == 1 else f"params[{j}]"
            return f"{name}[{', '.join(map(str, idx))}]" if idx else name
        i -= p.numel()
    raise IndexError(i)


class ConstrainedOptimizer(torch.optim.Optimizer):
    """Base for optimizers of ``min f0(x) s.t. g_i(x) <= 0, lower <= x <= upper``.

    Subclasses see all parameters as one flat vector ``x`` (n,), with per-variable ``lower``,
    ``upper`` and any other per-group hyperparameter expanded to (n,).
    """

    # torch.optim.Optimizer wraps these four in torch._disable_dynamo, whose first call imports
    # torch._dynamo (1.5 s or more, most of a small run's start-up). They are never traced here,
    # so the functions themselves (functools.wraps keeps them as __wrapped__) do the same work.
    def add_param_group(self, param_group: dict) -> None:
        torch.optim.Optimizer.add_param_group.__wrapped__(self, param_group)

    def state_dict(self) -> dict:
        return torch.optim.Optimizer.state_dict.__wrapped__(self)

    def load_state_dict(self, state_dict: dict) -> None:
        torch.optim.Optimizer.load_state_dict.__wrapped__(self, state_dict)

    def zero_grad(self, set_to_none: bool = True) -> None:
        torch.optim.Optimizer.zero_grad.__wrapped__(self, set_to_none)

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
                f0, g, _ = _as_values(closure())
            return f0.detach(), g.detach(), None, None
        with torch.enable_grad():
            f0, g, parts = _as_values(closure())
            _check_values(f0, g)
            outs = [f0, *(g.unbind() if parts is None else parts)]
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
        jac = torch.stack(rows)
        if not bool(torch.isfinite(jac).all()):
            raise TorchFEMError(self._non_finite_gradients(jac, shared=parts is None))
        return f0.detach(), g.detach(), jac[0], jac[1:]

    def _non_finite_gradients(self, jac: torch.Tensor, shared: bool, shown: int = 5) -> str:
        """One line naming each function (objective, constraint k) whose gradient has NaN or
        inf entries: how many, and the first ``shown`` of them as parameter indices. ``shared``:
        the constraints came as one tensor (one graph)."""
        params = self._params()
        parts = []
        for k, row in enumerate(jac):
            bad = torch.nonzero(~torch.isfinite(row)).reshape(-1).tolist()
            if not bad:
                continue
            where = ", ".join(_entry_name(i, params) for i in bad[:shown])
            more = ", …" if len(bad) > shown else ""
            name = "the objective" if k == 0 else f"constraint {k - 1}"
            parts.append(
                f"the gradient of {name} is not finite in {len(bad)} of {row.numel()} entries "
                f"({where}{more})"
            )
        if shared and len(parts) > 1:
            parts[-1] += (
                " (constraints returned as one tensor share its graph, so a NaN derivative in "
                "one reaches every row: return them as a list to isolate it)"
            )
        return "; ".join(parts)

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
