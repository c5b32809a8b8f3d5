"""Interleaved planes in 3D (Martínez et al. 2015 §5.3): two crossing planks solved as one 3D
problem."""

import numpy as np
import pytest
import torch
from helpers import run_example

from designs.appearance import ExemplarIndex, PlanesProblem, Settings, make_exemplar, run
from designs.appearance.energy import binary_appearance_energy, match_counts
from designs.appearance.loop import images_energy
from designs.appearance.matching import random_matches
from designs.appearance.planes import PlanesLevel
from torchfem.errors import TorchFEMError
from torchfem.interpolation import simp


def _planes(problem, backend="auto"):
    return PlanesLevel(problem, Settings(levels=1, backend=backend))


def _counts(model, delta=1, seed=0):
    gen = torch.Generator().manual_seed(seed)
    out = []
    for s in (seed, seed + 1):
        index = ExemplarIndex(make_exemplar("cells", size=(16, 16), seed=s, feature=4), delta)
        m = random_matches(model.image_cells[0].numel(), index, gen)
        n1, nt = match_counts(index.patches, index.rows(m), model.image_shapes[0], delta)
        out.append((n1.double(), nt.double()))
    return out


def test_mesh_is_the_union_of_both_planks_with_one_variable_per_hex():
    p = PlanesProblem(n=7, height=4, top_solid=False)
    model = _planes(p)
    n, h = 7, 4
    assert model.mesh.n_cells == model.n_cells == model.domain.n_vars == 2 * n * h - h
    a, b = model.image_cells
    # every variable is in some image; exactly the crossing column is in both
    seen = torch.bincount(torch.cat([a, b]), minlength=model.n_cells)
    assert (seen >= 1).all()
    assert torch.equal(torch.nonzero(seen == 2).reshape(-1), torch.sort(model.shared).values)
    # the crossing column sits at pixel i = n // 2 of both images
    A, B = (c.reshape(n, h) for c in model.image_cells)
    assert torch.equal(A[n // 2], model.shared) and torch.equal(B[n // 2], model.shared)
    # centroids: plank A at y = m + 1/2, plank B at x = m + 1/2
    c = model.mesh.centroids()
    assert torch.allclose(c[a, 1], torch.full((n * h,), n // 2 + 0.5))
    assert torch.allclose(c[b, 0], torch.full((n * h,), n // 2 + 0.5))
    # the table top: the top layer (2n − 1 cells) is passive solid, everything else designable
    top = _planes(PlanesProblem(n=7, height=4))
    assert top.domain.n_vars == 2 * n * h - h - (2 * n - 1)
    xf = top.domain.full(torch.zeros(top.domain.n_vars, dtype=torch.float64))
    assert torch.equal(xf == 1, top.mesh.centroids()[:, 2] > h - 1)
    assert torch.equal(top.domain.design(xf), torch.zeros(top.domain.n_vars, dtype=torch.float64))


def test_shared_cell_gradient_is_the_sum_of_both_planks_gradients():
    model = _planes(PlanesProblem(n=7, height=4, top_solid=False))
    counts = _counts(model)
    x = torch.rand(model.n_cells, dtype=torch.float64).requires_grad_(True)
    (g,) = torch.autograd.grad(images_energy(model, x, counts, 1.2, 1e-4), x)
    per_plank = []
    for img_cells, (n1, nt) in zip(model.image_cells, counts, strict=True):
        img = x.detach()[img_cells].reshape(model.image_shapes[0]).requires_grad_(True)
        (gi,) = torch.autograd.grad(binary_appearance_energy(img, n1, nt, r=1.2, eps=1e-4), img)
        per_plank.append(gi)
    m = model.image_shapes[0][0] // 2
    assert torch.allclose(g[model.shared], per_plank[0][m] + per_plank[1][m], rtol=1e-12)
    assert per_plank[0][m].abs().min() > 0 and per_plank[1][m].abs().min() > 0
    # finite differences on the shared cells and on two cells of one plank only
    probe = torch.cat([model.shared, model.image_cells[0][:2]])
    fd = []
    with torch.no_grad():
        for v in probe:
            e = torch.zeros_like(x)
            e[v] = 1e-6
            hi = images_energy(model, x + e, counts, 1.2, 1e-4)
            lo = images_energy(model, x - e, counts, 1.2, 1e-4)
            fd.append((hi - lo) / 2e-6)
    assert torch.allclose(g[probe], torch.stack(fd), rtol=1e-6, atol=1e-8)


def test_compliance_gradient_matches_finite_differences_and_the_plain_solve():
    p = PlanesProblem(n=5, height=3)
    model = _planes(p, backend="splu")
    domain = model.domain
    x0 = 0.3 + 0.6 * torch.rand(domain.n_vars, dtype=torch.float64)
    # value: f·u of Elasticity.solve on the same mesh
    E = simp(domain.full(x0), p.penal, E0=p.E0, E_min=p.E_min)
    u = model.elasticity.solve(E, forces=domain.external).u.reshape(-1)
    assert torch.allclose(domain.compliance(x0), domain.external[0] @ u, rtol=1e-12)
    sub = domain.variables[torch.tensor([0, 3, int(model.shared[1])])]

    def C(xs):
        return domain.compliance(x0.index_put((sub,), xs))

    assert torch.autograd.gradcheck(C, (x0[sub].clone().requires_grad_(True),), eps=1e-6, atol=1e-6)


def test_validation_errors():
    with pytest.raises(TorchFEMError, match="odd"):
        PlanesProblem(n=8)
    with pytest.raises(TorchFEMError, match="vmin"):
        PlanesProblem(vmin=0.5, volfrac=0.3)
    with pytest.raises(TorchFEMError, match="load"):
        PlanesProblem(load=-1.0)
    with pytest.raises(TorchFEMError, match="one resolution level"):
        run(PlanesProblem(n=5, height=3), Settings(levels=3))


def test_joint_run_keeps_the_bound_and_beats_the_c_opt_shape(tmp_path):
    p = PlanesProblem(
        n=11, height=8, volfrac=0.4, exemplar="cells", exemplar_b="grid", exemplar_size=32,
        exemplar_feature=7,
    )  # fmt: skip
    s = Settings(
        alpha=1.2, delta=2, levels=1, iterations=[12], copt_iterations=[30], progress=False
    )
    res = run(p, s, out=tmp_path)
    assert res.compliance <= s.alpha * res.c_opt * (1 + 1e-3)
    assert res.appearance_energy < res.appearance_energy_c_opt
    assert res.volume_fraction <= p.volfrac * (1 + 1e-3)
    # the images see the shared column through the same variables
    m = p.n // 2
    assert np.array_equal(res.images[0][m], res.images[1][m])
    assert (tmp_path / "planes.png").read_bytes()[:4] == b"\x89PNG"
    assert {"plank_a.svg", "plank_b.svg"} <= set(res.files)
    from fabrication import cut_paths

    assert all(cut_paths(i, a).area_mm2 > 0 for i, a in zip(res.images, res.anchors, strict=True))
    assert "<svg" in (tmp_path / "plank_b.svg").read_text()


@pytest.mark.slow
def test_planes_example_runs_small(tmp_path):
    run_example("appearance_planes.py", tmp_path / "ex")
    for name in ("planes.png", "plank_a.svg", "plank_b.svg"):
        assert (tmp_path / "ex" / name).exists()
