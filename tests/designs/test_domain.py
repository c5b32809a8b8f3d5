"""designs.domain: the design map (passive cells, mirror symmetry), the cached compliance and its
surrogate gradient, self-weight, volume bounds and anchors, on grids and on general meshes."""

import numpy as np
import pytest
import torch
from helpers import check_mirrored_x

from designs.compliance import Settings, bridge, mbb, run
from designs.domain import DesignDomain, mirror_orbits
from torchfem import Elasticity, Grid, Isotropic, Mesh
from torchfem.errors import TorchFEMError
from torchfem.optim import MMA

QUIET = Settings(progress=False, plot=False)


def _beam(shape=(8, 4), **kw):
    """A cantilever clamped at x = 0 with a downward unit load at the free end's bottom."""
    nx, ny = shape
    fe = Elasticity(Grid(shape), Isotropic(E=1.0, nu=0.3))
    fe.fix(box=([0, 0], [0, ny]))
    fe.add_force(box=([nx, 0], [nx, 0]), force=[0.0, -1.0])
    return DesignDomain(fe, **kw)


def _reference_compliance(domain, x):
    """The compliance by autograd through Elasticity.solve (adjoint solve), no cache."""
    x_phys, x_fe = domain.physical(x)
    sol = domain.elasticity.solve(domain.stiffness(x_fe), forces=domain.forces(x_fe))
    return (domain.case_weights * (sol.f * sol.u).sum(dim=(1, 2))).sum()


@pytest.mark.parametrize(
    "options",
    [
        {},
        {"filter": "density", "rmin": 1.5, "self_weight": 0.3, "interpolation": "pedersen"},
        {"filter": "sensitivity", "rmin": 1.5, "symmetry": ["y"], "interpolation": "ramp"},
    ],
)
def test_cached_compliance_is_the_adjoint_compliance_and_passes_gradcheck(options):
    domain = _beam(**options)
    gen = torch.Generator().manual_seed(1)
    x = (0.2 + 0.7 * torch.rand(domain.n_vars, generator=gen, dtype=torch.float64)).requires_grad_()
    c = domain.compliance(x)
    (g,) = torch.autograd.grad(c, x)
    ref = _reference_compliance(domain, x)
    (g_ref,) = torch.autograd.grad(ref, x)
    torch.testing.assert_close(c.detach(), ref.detach(), rtol=1e-12, atol=0)
    torch.testing.assert_close(g, g_ref, rtol=1e-9, atol=1e-12 * float(g_ref.abs().max()))
    if "sensitivity" not in options.values():  # the sensitivity hook alters the gradient
        assert torch.autograd.gradcheck(domain.compliance, (x,), eps=1e-4, atol=1e-5, rtol=1e-5)


def test_a_second_evaluation_at_the_same_design_costs_no_solve():
    domain = _beam(self_weight=0.5, filter="density", rmin=1.5, volfrac=0.6, vmin=0.2)
    x = torch.full((domain.n_vars,), 0.5, dtype=torch.float64, requires_grad=True)
    with torch.no_grad():
        c0 = domain.compliance(x)  # GCMMA's check of an accepted point
    assert domain.solves == 1
    c1 = domain.compliance(x)  # the next step's start, with gradients
    torch.autograd.grad(c1, x)
    assert domain.solves == 1
    torch.testing.assert_close(c1.detach(), c0, rtol=1e-13, atol=0)
    with torch.no_grad():
        domain.compliance(x * 0.9)
    assert domain.solves == 2


def test_a_general_mesh_uses_its_own_cell_matrices_and_volumes():
    grid = Grid((6, 3))
    nodes = grid.nodes * torch.tensor([1.0, 0.5], dtype=grid.dtype)  # cells 1 x 0.5
    nodes[:, 0] += 0.1 * nodes[:, 1] ** 2  # and no longer parallelograms
    fe = Elasticity(Mesh(nodes, grid.cells, "quad"), Isotropic(E=1.0, nu=0.3))
    fe.fix(nodes=torch.nonzero(nodes[:, 0] < 0.2).reshape(-1))
    fe.add_force(nodes=torch.tensor([int(torch.argmax(nodes[:, 0]))]), force=[0.0, -1.0])
    domain = DesignDomain(fe, filter="density", rmin=1.2, self_weight=0.2, volfrac=0.5)
    assert not domain.uniform
    x = torch.rand(domain.n_vars, dtype=torch.float64).mul(0.7).add(0.2).requires_grad_()
    assert torch.autograd.gradcheck(domain.compliance, (x,), eps=1e-4, atol=1e-5, rtol=1e-5)
    v = fe.mesh.volumes()
    x_phys = domain.physical(x.detach())[0]
    torch.testing.assert_close(domain.volume_fraction(x.detach()), (v * x_phys).sum() / v.sum())
    # the uniform start holds the volume fraction exactly
    torch.testing.assert_close(domain.volume_fraction(domain.initial()), torch.tensor(0.5).double())
    # the self-weight of a cell is its volume times g, spread over its nodes
    total = domain.forces(x_phys)[0].reshape(-1, 2).sum(0)
    torch.testing.assert_close(total[1], -1.0 - 0.2 * (v * x_phys).sum())


def test_mirror_orbits_and_the_design_map_keep_the_design_symmetric():
    orbit = mirror_orbits((4, 3), [0]).reshape(4, 3)
    assert orbit[3, 2] == orbit[0, 2] == 2 and orbit[2, 1] == orbit[1, 1] == 4
    # passive cells on one side only: the mirror images are fixed too, solid over void
    fixed = torch.full((8 * 4,), float("nan"), dtype=torch.float64)
    fixed.view(8, 4)[0, 0] = 1.0  # solid at the left end
    fixed.view(8, 4)[7, 0] = 0.0  # void at its mirror image
    fixed.view(8, 4)[1, 3] = 0.0  # void with a free mirror image
    domain = _beam(fixed=fixed, symmetry=["x"])
    solid, void = (m.reshape(8, 4) for m in (domain.passive_solid, domain.passive_void))
    assert solid[0, 0] and solid[7, 0] and solid.sum() == 2
    assert void[1, 3] and void[6, 3] and void.sum() == 2
    assert domain.copies == 2 and domain.n_vars == (32 - 4) // 2
    # symmetric designs; Kosaka & Swan: the gradient of f / copies is the mean of the copies'
    check_mirrored_x(domain, (8, 4))


def test_a_symmetric_problem_reduced_follows_the_full_problem_under_mma():
    """With the functions divided by the number of copies, MMA's subproblems of the reduced
    problem are the full problem's divided by two. Measured: 4e-8 over 12 iterations; with the
    plain sums (gradient = sum of the copies') the paths part by 4e-4."""
    kw = dict(optimizer="mma", max_iter=12, filter="density")
    half = run(bridge(24, 8, symmetry=["x"], **kw), QUIET)
    full = run(bridge(24, 8, **kw), QUIET)
    np.testing.assert_allclose(half.history["compliance"], full.history["compliance"], rtol=1e-6)
    np.testing.assert_allclose(half.density, full.density, atol=1e-6)


def test_volume_bounds_anchors_and_initial_design():
    fixed = torch.full((32,), float("nan"), dtype=torch.float64)
    fixed.view(8, 4)[:, 3] = 1.0  # a solid top row
    domain = _beam(fixed=fixed, volfrac=0.5, vmin=0.25)
    x0 = domain.initial()
    assert float(domain.volume_fraction(x0)) == pytest.approx(0.5, rel=1e-14)
    g = domain.volume_constraints(x0)
    assert len(g) == 2 and abs(float(g[0])) < 1e-14 and float(g[1]) == pytest.approx(-1.0)
    assert len(_beam(volfrac=1.0, vmin=0.2).volume_bounds(torch.tensor(0.7))) == 1
    anchors = domain.anchors().reshape(8, 4)
    assert anchors[0].all() and anchors[7, 0] and anchors.sum() == 5
    with pytest.raises(TorchFEMError, match="impossible with the passive regions"):
        _beam(fixed=fixed, volfrac=0.2).initial()


def test_a_loop_written_by_hand_takes_the_compliance_design_s_steps():
    fe = Elasticity(Grid((30, 10)), Isotropic(E=1.0, nu=0.3))
    fe.fix(box=([0, 0], [0, 10]), dofs="x").fix(box=([30, 0], [30, 0]), dofs="y")
    fe.add_force(box=([0, 10], [0, 10]), force=[0.0, -1.0])
    domain = DesignDomain(fe, volfrac=0.5, filter="density", rmin=1.5)
    x = domain.initial().requires_grad_(True)
    c0 = float(domain.compliance(x.detach()))
    opt = MMA([x], lower=0.0, upper=1.0, move=0.2)
    history = []

    def closure():
        ev = domain.evaluate(x)
        history.append(float(ev["compliance"].detach()))
        return 10 * ev["compliance"] / c0, domain.volume_bounds(ev["volume_fraction"])

    for _ in range(10):
        opt.step(closure)
    ours = run(mbb(30, 10, filter="density", optimizer="mma", max_iter=10), QUIET)
    np.testing.assert_allclose(history, ours.history["compliance"], rtol=1e-10)


def test_invalid_domains_are_refused():
    with pytest.raises(TorchFEMError, match="need 0 <= vmin < volfrac"):
        _beam(volfrac=0.3, vmin=0.3)
    with pytest.raises(TorchFEMError, match="every cell is passive"):
        _beam(fixed=torch.ones(32, dtype=torch.float64))
    with pytest.raises(TorchFEMError, match="fixed densities must lie in"):
        _beam(fixed=torch.full((32,), 2.0, dtype=torch.float64))
    with pytest.raises(TorchFEMError, match="symmetry axes"):
        _beam(symmetry=["z"])
    with pytest.raises(TorchFEMError, match="needs a radius"):
        _beam(filter="density")
    with pytest.raises(TorchFEMError, match="unknown interpolation"):
        _beam(interpolation="linear")
    fe = Elasticity(Grid((4, 2)))
    fe.fix(box=([0, 0], [0, 2]))
    with pytest.raises(TorchFEMError, match="no loads"):
        DesignDomain(fe)


def test_the_documented_example_runs():
    import doctest

    import designs.domain

    assert doctest.testmod(designs.domain).failed == 0
