"""Checkpoints of the subspace-projection optimizer: a run saved at any iteration boundary and
continued by a new PropertyMinimizer ends bit for bit where the uninterrupted run ends."""

import io

import pytest
import torch

from torchfem.errors import TorchFEMError
from torchfem.optim.subspace import PropertyMinimizer, minimize_properties


class Shifted:
    """φ(x) = A (x + s) + c |x + s|² + sin((x + s)₀) e₀ with a re-centring shift s (the state a
    shape model keeps beside the optimizer: ``recentre`` moves it, the parameters go to 0)."""

    def __init__(self, m=24, k=4, seed=1):
        g = torch.Generator().manual_seed(seed)
        self.A = torch.randn(k, m, generator=g) / m**0.5
        self.shift = torch.zeros(m)
        x_true = 0.8 * torch.randn(m, generator=g)
        self.targets = self(x_true).detach() + torch.arange(3.0, 3.0 + k)

    def __call__(self, x):
        y = x + self.shift
        phi = self.A @ y + 0.3 * (y * y).sum() + torch.arange(3.0, 3.0 + len(self.A))
        return phi + torch.nn.functional.one_hot(torch.tensor(0), len(self.A)) * torch.sin(y[0])

    def recentre(self, x):
        self.shift = self.shift + x.detach()
        return torch.zeros_like(x)


def _options(prob, method, subspace, general):
    opts = dict(method=method, subspace=subspace, tol=1e-9, max_evals=400, max_inner=200)
    if general:  # a general objective without a least-squares form (BFGS only)
        t = prob.targets
        opts.update(objective=lambda p: ((p - t) ** 2).sum() + 0.01 * p[0], scales=[1.0] * 4)
    else:
        opts.update(targets=prob.targets)
    return opts


def _disk(state):
    """The state through torch.save/torch.load, as a checkpoint file carries it."""
    buf = io.BytesIO()
    torch.save(state, buf)
    buf.seek(0)
    return torch.load(buf, weights_only=False)


CASES = [("lm", True, False), ("lm", False, False), ("qn", True, False), ("qn", False, False),
         ("qn", True, True), ("qn", False, True)]  # fmt: skip


@pytest.mark.parametrize("method,subspace,general", CASES)
def test_resume_at_every_iteration_is_bit_for_bit(method, subspace, general):
    prob = Shifted()
    saved = []

    def keep(opt):
        saved.append((_disk(opt.state_dict()), prob.shift.clone()))

    straight = minimize_properties(
        prob, torch.zeros(24), **_options(prob, method, subspace, general),
        recentre=prob.recentre, on_iteration=keep,
    )  # fmt: skip
    assert straight.converged, straight.reason
    assert len(saved) >= 3  # a few boundaries to resume from
    for state, shift in saved[:-1]:
        prob.shift = shift.clone()  # the model state saved beside the optimizer's
        resumed = minimize_properties(
            prob, torch.zeros(24), **_options(prob, method, subspace, general),
            recentre=prob.recentre, state=state,
        )  # fmt: skip
        assert torch.equal(resumed.x, straight.x)
        assert torch.equal(resumed.properties, straight.properties)
        assert resumed.objective == straight.objective and resumed.reason == straight.reason
        assert resumed.history["objective"] == straight.history["objective"]
        assert resumed.history["space"] == straight.history["space"]
        counts = ("n_full", "n_sub", "iterations", "outer_iterations")
        assert [getattr(resumed, c) for c in counts] == [getattr(straight, c) for c in counts]
        assert torch.equal(prob.shift, saved[-1][1])


def test_the_state_holds_the_carried_curvature_and_damping():
    """What a boundary saves: the subspace curvature of a general objective (carried to the next
    basis) with the last subspace Jacobian, or the full-space damping and inverse Hessian."""
    prob = Shifted()
    opt = PropertyMinimizer(
        prob, torch.zeros(24), **_options(prob, "qn", True, True), recentre=prob.recentre
    )
    opt.step()
    state = opt.state_dict()
    assert state["iteration"] == 1 and state["outer"] == 1 and state["n_full"] == 1
    assert state["H"].shape == (4, 4) and state["G"].shape == (4, 4)
    for method in ("lm", "qn"):
        full = PropertyMinimizer(prob, torch.zeros(24), **_options(prob, method, False, False))
        full.step()
        full.step()
        s = full.state_dict()
        assert s["iteration"] == 2 and s["steps"] == 2 and s["outer"] == 0
        if method == "lm":
            assert s["mu"] == full._mu != 1e-3  # moved from its start by the trials
        else:
            memory = full._memory
            assert torch.equal(s["bfgs"]["H"], memory.H) and s["bfgs"]["first"] == memory.first
            assert torch.equal(s["bfgs"]["g"], full.state.J.T @ full.state.df)


def test_clear_errors():
    prob = Shifted()
    opt = PropertyMinimizer(prob, torch.zeros(24), targets=prob.targets)
    with pytest.raises(TorchFEMError, match="not started"):
        opt.state_dict()
    opt.step()
    other = PropertyMinimizer(prob, torch.zeros(24), targets=prob.targets, tau=0.6)
    with pytest.raises(TorchFEMError, match="other options"):
        other.load_state_dict(opt.state_dict())
    while not opt.finished:
        opt.step()
    with pytest.raises(TorchFEMError, match="finished"):
        opt.step()
