"""Unit checks of designs.appearance: exemplars, the appearance energy (eq. 2) and its closed-form
derivative, PatchMatch and the level model (passive cells, symmetry, self-weight)."""

import cv2
import numpy as np
import pytest
import torch
from helpers import check_mirrored_x

from designs.appearance import (
    ExemplarIndex,
    Load,
    Problem,
    Settings,
    appearance_energy,
    builtin,
    compliance_reference,
    make_exemplar,
    patchmatch,
    random_matches,
    target_patches,
)
from designs.appearance.energy import (
    appearance_gradient,
    binary_appearance_energy,
    match_counts,
    neighbourhood_patches,
)
from designs.appearance.exemplars import (
    exemplar_from_image,
    exemplar_to_image,
    load_exemplar,
    procedural_exemplar,
)
from designs.appearance.levels import GridLevel, level_shapes
from designs.appearance.matching import exact_matches, occurrence_map, upsample_matches
from torchfem.errors import TorchFEMError

# ---------------------------------------------------------------- exemplars


@pytest.mark.parametrize("kind", ["cells", "grid", "sponge", "web"])
def test_procedural_exemplars_are_binary_seeded_patterns(kind):
    a = procedural_exemplar(kind, (64, 48), seed=3)
    b = procedural_exemplar(kind, (64, 48), seed=3)
    assert a.shape == (64, 48)
    assert set(torch.unique(a).tolist()) == {0.0, 1.0}
    assert torch.equal(a, b)
    assert 0.05 < float(a.mean()) < 0.8  # a pattern, not a flat image
    if kind != "grid":  # the grid's seed only shifts its phase
        assert not torch.equal(a, procedural_exemplar(kind, (64, 48), seed=4))


def test_load_exemplar_otsu_orientation_and_invert(tmp_path):
    # a grey image: dark left half (40), bright right half (200) with a bright top-left square
    img = np.full((30, 40), 40, np.uint8)
    img[:, 20:] = 200
    img[:5, :5] = 210  # top rows of the image = high y
    path = tmp_path / "ex.png"
    cv2.imwrite(str(path), img)
    ex = load_exemplar(path)
    assert ex.shape == (40, 30)  # [ix, iy]
    assert float(ex[30, 10]) == 1.0 and float(ex[5, 10]) == 0.0
    assert float(ex[0, 29]) == 1.0  # top-left of the image is x = 0, y = top
    inv = load_exemplar(path, invert=True)
    assert torch.equal(inv, 1 - ex)
    assert np.array_equal(exemplar_to_image(ex) > 0, img > 120)
    jpg = tmp_path / "ex.jpg"
    cv2.imwrite(str(jpg), img)
    assert torch.equal(load_exemplar(jpg), ex)


def test_exemplar_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="not found"):
        load_exemplar(tmp_path / "missing.png")
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"not an image")
    with pytest.raises(TorchFEMError, match="cannot read"):
        load_exemplar(bad)
    with pytest.raises(TorchFEMError, match="uniform"):
        exemplar_from_image(np.zeros((20, 20), np.uint8))
    with pytest.raises(FileNotFoundError, match="neither a built-in pattern"):
        make_exemplar("stripes?")
    with pytest.raises(TorchFEMError, match="unknown procedural"):
        procedural_exemplar("stripes", (20, 20))
    with pytest.raises(TorchFEMError, match="smaller than the 15x15"):
        ExemplarIndex(make_exemplar("cells", size=(12, 40)), 7)


# ---------------------------------------------------------------- energy


def _brute_energy(x, ex, matches, delta, r, eps):
    """Eq. (2) by its definition: loops over e and every c with |c - e|_inf <= delta."""
    a, b = x.shape
    total = 0.0
    for ex_ in range(a):
        for ey in range(b):
            for cx in range(max(0, ex_ - delta), min(a, ex_ + delta + 1)):
                for cy in range(max(0, ey - delta), min(b, ey + delta + 1)):
                    mx, my = matches[cx * b + cy].tolist()
                    z = float(ex[mx + ex_ - cx, my + ey - cy])
                    d = float(x[ex_, ey]) - z
                    total += abs(d) ** r if eps == 0 else (d * d + eps) ** (r / 2)
    return total


def _setup(a=7, b=5, delta=2, seed=0):
    g = torch.Generator().manual_seed(seed)
    ex = make_exemplar("cells", size=(16, 14), feature=5, seed=seed)
    index = ExemplarIndex(ex, delta, dtype=torch.float64)
    matches = random_matches(a * b, index, g)
    x = torch.rand(a, b, generator=g, dtype=torch.float64)
    return ex, index, matches, x


@pytest.mark.parametrize("eps", [0.0, 1e-3])
def test_energy_matches_definition(eps):
    ex, index, matches, x = _setup()
    z = target_patches(ex, matches, 2)
    A = appearance_energy(x, z, delta=2, r=1.2, eps=eps)
    assert float(A) == pytest.approx(_brute_energy(x, ex, matches, 2, 1.2, eps), rel=1e-12)


def test_autograd_equals_paper_closed_form_derivative():
    ex, index, matches, x = _setup()
    z = target_patches(ex, matches, 2)
    xg = x.clone().requires_grad_(True)
    (g_auto,) = torch.autograd.grad(appearance_energy(xg, z, delta=2, eps=1e-4), xg)
    g_paper = appearance_gradient(x, z, delta=2, r=1.2, eps=1e-4)
    torch.testing.assert_close(g_auto, g_paper, rtol=1e-12, atol=1e-12)
    # and both are the derivative of the regularized energy (finite differences, float64)
    f = lambda t: appearance_energy(t, z, delta=2, eps=1e-4)
    assert torch.autograd.gradcheck(f, (xg,), eps=1e-6, atol=1e-5)


def test_binary_counts_form_equals_general_form():
    ex, index, matches, x = _setup(a=9, b=6)
    z = target_patches(ex, matches, 2)
    n1, nt = match_counts(index.patches, index.rows(matches), x.shape, 2)
    for eps in (0.0, 1e-4):
        a1 = appearance_energy(x, z, delta=2, eps=eps)
        a2 = binary_appearance_energy(x, n1, nt, eps=eps)
        assert float(a1) == pytest.approx(float(a2), rel=1e-12)
    xg = x.clone().requires_grad_(True)
    (g1,) = torch.autograd.grad(binary_appearance_energy(xg, n1, nt), xg)
    torch.testing.assert_close(g1, appearance_gradient(x, z, delta=2, eps=1e-4))
    # interior cells have all N^2 terms, corners (delta+1)^2
    assert float(nt[4, 3]) == 25 and float(nt[0, 0]) == 9
    # the byte patches the solver passes count the same as fold does on float patches
    u1, ut = match_counts(index.gather_patches, index.rows(matches), x.shape, 2)
    assert index.gather_patches.dtype == torch.uint8 and u1.dtype == torch.float32
    rows = index.patches[index.rows(matches)]
    fold = torch.nn.functional.fold(rows.T[None], tuple(x.shape), 5, padding=2)[0, 0]
    assert torch.equal(u1, fold) and torch.equal(n1, fold) and torch.equal(ut, nt)


# ---------------------------------------------------------------- matching


def _exact_costs(x, index, r):
    """d(c, e') for all candidates by brute force: (n_cells, n_centers)."""

    v, valid = neighbourhood_patches(x, index.delta)
    P = index.patches.to(x.dtype)
    d = (v[:, None, :] - P[None]).abs() ** r
    return (d * valid[:, None, :]).sum(-1)


def test_patchmatch_finds_exact_nearest_neighbours_of_an_exemplar_crop():
    ex = make_exemplar("sponge", size=(40, 40), seed=2, feature=12)
    index = ExemplarIndex(ex, 3)
    x = ex[5:25, 8:24].clone()  # a crop: every interior cell has a zero-cost match
    g = torch.Generator().manual_seed(0)
    m = random_matches(x.numel(), index, g)
    m, cost = patchmatch(x, index, m, None, passes=6, jumps=(8, 4, 2, 1), generator=g)
    exact = _exact_costs(x, index, 1.2)
    best = exact.min(1).values
    got = exact.gather(1, index.rows(m)[:, None])[:, 0]
    assert float((got - best).abs().max()) < 1e-4  # every cell reached its optimum
    # and the reported cost is d up to the per-cell constant sum x^r

    v, valid = neighbourhood_patches(x, 3)
    const = ((v.abs() ** 1.2) * valid).sum(1)
    torch.testing.assert_close(cost.double() + const, got, atol=1e-3, rtol=0)


def test_exact_matches_are_the_brute_force_minimum():
    ex = make_exemplar("cells", size=(30, 30), seed=1, feature=8)
    index = ExemplarIndex(ex, 2)
    x = torch.rand(9, 7, dtype=torch.float64)
    m, _ = exact_matches(x, index)
    exact = _exact_costs(x, index, 1.2)
    got = exact.gather(1, index.rows(m)[:, None])[:, 0]
    torch.testing.assert_close(got, exact.min(1).values, atol=1e-4, rtol=0)


def test_occurrence_term_and_its_normalization():
    ex = make_exemplar("cells", size=(30, 30), seed=1, feature=8)
    index = ExemplarIndex(ex, 2)
    g = torch.Generator().manual_seed(0)
    m = random_matches(12 * 10, index, g)
    O = occurrence_map(index, m)
    assert float(O.sum()) == 120 * 25  # each neighbourhood covers N^2 pixels
    # O at a pixel = number of matched neighbourhoods covering it (brute force)
    brute = torch.zeros_like(O)
    for cx, cy in m.tolist():
        brute[cx - 2 : cx + 3, cy - 2 : cy + 3] += 1
    torch.testing.assert_close(O, brute)
    # a huge lambda_occ drives matches away from over-used pixels
    x = torch.full((12, 10), 0.5)
    m1, _ = patchmatch(x, index, m, O, lambda_occ=0.0, generator=g)
    m2, _ = patchmatch(x, index, m, O, lambda_occ=1e6, generator=g)
    pen = lambda mm: float(O[mm[:, 0], mm[:, 1]].sum())
    assert pen(m2) < pen(m1)


def test_patchmatch_bookkeeping_with_occurrence_term():
    """The reported cost of every cell is the similarity of the match it ends with, recomputed
    by brute force (catches stale costs in the partial updates of the propagation)."""
    from designs.appearance.matching import _occurrence_penalty

    ex = make_exemplar("cells", size=(36, 30), seed=3, feature=8)
    index = ExemplarIndex(ex, 3)
    g = torch.Generator().manual_seed(1)
    x = torch.rand(14, 11, dtype=torch.float64)
    m0 = random_matches(x.numel(), index, g)
    O = occurrence_map(index, m0)
    m, cost = patchmatch(x, index, m0, O, lambda_occ=20.0, passes=2, jumps=(4, 2, 1), generator=g)
    v, valid = neighbourhood_patches(x, 3)
    P = index.patches.to(x.dtype)[index.rows(m)]
    data = (((v - P).abs() ** 1.2) * valid).sum(1) - ((v.abs() ** 1.2) * valid).sum(1)
    pen = _occurrence_penalty(index, O, x.numel(), 20.0).to(x.dtype)[index.rows(m)]
    torch.testing.assert_close(cost.double(), data + pen, atol=1e-4, rtol=0)
    # and no cell got worse than its start
    _, cost0 = patchmatch(x, index, m0, O, lambda_occ=20.0, passes=0, generator=g)
    assert bool((cost <= cost0 + 1e-6).all())


def test_strided_windows_equal_unfold():

    x = torch.rand(9, 6, dtype=torch.float64)
    for delta in (1, 3, 5):
        N = 2 * delta + 1
        v, valid = neighbourhood_patches(x, delta)
        torch.testing.assert_close(
            v, torch.nn.functional.unfold(x[None, None], N, padding=delta)[0].T
        )
        ones = torch.ones((1, 1, 9, 6), dtype=torch.float64)
        ref = torch.nn.functional.unfold(ones, N, padding=delta)[0].T > 0.5
        assert torch.equal(valid, ref)


def _projection_problem(n=20, seed=0):
    """min Σ (x − t)² s.t. Σ x <= V, 0 <= x <= 1: x = clip(t − μ, 0, 1) with Σ x = V."""
    gen = torch.Generator().manual_seed(seed)
    t = torch.rand(n, generator=gen, dtype=torch.float64) * 1.4 - 0.2
    V = 0.3 * n
    lo, hi = 0.0, 2.0
    for _ in range(200):  # bisection on μ
        mu = 0.5 * (lo + hi)
        lo, hi = (mu, hi) if float(torch.clamp(t - mu, 0, 1).sum()) > V else (lo, mu)
    return t, V, torch.clamp(t - 0.5 * (lo + hi), 0, 1)


def _run_gcmma(kind, t, V, steps=25, resume_at=None):
    """``steps`` steps of GCMMA (``kind="gcmma"``), with the objective closure (``"lazy"``),
    with raa_memory=0.1 (``"memory"``) or both (``"both"``); returns x and the closure calls.
    ``resume_at``: after that many steps, continue in a new optimizer from ``state_dict()``."""
    from torchfem.optim import GCMMA

    x = torch.full_like(t, 0.5).requires_grad_(True)
    calls = {"closure": 0}

    def objective():
        return ((x - t) ** 2).sum() * 50  # scaled: the approximation needs a larger raa0

    def closure():
        calls["closure"] += 1
        return objective(), x.sum() / V - 1

    def make():
        memory = 0.1 if kind in ("memory", "both") else 0.0
        return GCMMA([x], lower=0.0, upper=1.0, move=0.5, raa_memory=memory)

    lazy = {"objective": objective} if kind in ("lazy", "both") else {}
    opt = make()
    for k in range(steps):
        if k == resume_at:
            state = opt.state_dict()
            opt = make()
            opt.load_state_dict(state)
        opt.step(closure, **lazy)
        # the accepted point of every step is conservative for the objective and constraint
        assert opt.last["conservative"]
    return x.detach(), calls["closure"]


def test_lazy_gcmma_reaches_the_closed_form_optimum():
    t, V, x_star = _projection_problem()
    runs = {kind: _run_gcmma(kind, t, V) for kind in ("gcmma", "lazy", "memory", "both")}
    for x, _ in runs.values():
        torch.testing.assert_close(x, x_star, atol=1e-5, rtol=0)
    # the objective checked first: fewer constraint evaluations (measured: 50 against 59)
    assert runs["lazy"][1] < runs["gcmma"][1]
    assert runs["both"][1] < runs["memory"][1]


def test_gcmma_resumes_exactly_from_its_state_dict():
    # the state (asymptotes, previous iterates, the multipliers that start the next dual
    # iteration) is all a run needs: resuming after 10 steps gives the same iterates
    t, V, _ = _projection_problem()
    x_ref, calls_ref = _run_gcmma("lazy", t, V)
    x_res, calls_res = _run_gcmma("lazy", t, V, resume_at=10)
    assert torch.equal(x_ref, x_res) and calls_ref == calls_res


def test_lazy_gcmma_validates_raa_memory():
    from torchfem.optim import GCMMA

    with pytest.raises(TorchFEMError, match="raa_memory"):
        GCMMA([torch.zeros(3, requires_grad=True)], raa_memory=2.0)


def test_upsample_matches_keeps_coherence():
    ex = make_exemplar("cells", size=(40, 40), seed=1, feature=8)
    index = ExemplarIndex(ex, 2)
    coarse = torch.tensor([[10, 12], [10, 13], [11, 12], [11, 13]])  # a coherent 2x2 patch
    fine = upsample_matches(coarse // 2 * 2 // 2, (2, 2), (4, 4), index)
    assert fine.shape == (16, 2)
    grid = fine.reshape(4, 4, 2)
    assert torch.equal(grid[1, 0] - grid[0, 0], torch.tensor([1, 0]))


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_patchmatch_on_cuda_matches_cpu_costs():
    ex = make_exemplar("cells", size=(40, 40), seed=1, feature=8)
    x = torch.rand(20, 16, dtype=torch.float64)
    out = []
    for dev in ("cpu", "cuda"):
        index = ExemplarIndex(ex.to(dev), 3)
        g = torch.Generator(device=dev).manual_seed(0)
        m = random_matches(x.numel(), index, g)
        m, cost = patchmatch(x.to(dev), index, m, None, passes=3, generator=g)
        out.append(float(cost.sum()))
    assert out[1] == pytest.approx(out[0], rel=0.05)


# ---------------------------------------------------------------- problem and level model


def test_problem_validation():
    with pytest.raises(TorchFEMError, match="no supports"):
        Problem(shape=[8, 4], loads=[Load(box=[[0, 1], [1, 1]], force=[0, -1])])
    with pytest.raises(TorchFEMError, match="must not exceed"):
        builtin("bridge", vmin=0.5, volfrac=0.3)
    with pytest.raises(TorchFEMError, match="vmin > 0"):
        builtin("arch_selfweight", vmin=0.0)
    with pytest.raises(TorchFEMError, match="alpha must be >= 1"):
        Settings(alpha=0.9)
    with pytest.raises(TorchFEMError, match="multiple of"):
        level_shapes((30, 16), 3)


def test_problem_from_toml(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text('base = "bridge"\nshape = [32, 16]\nvolfrac = 0.3\n')
    p = Problem.from_toml(f)
    assert (p.nelx, p.nely, p.volfrac, p.name) == (32, 16, 0.3, "bridge")


def _level(problem, shape, **settings):
    return GridLevel(problem, shape, Settings(**settings))


def test_level_model_passive_symmetry_and_kosaka_swan_average():
    p = builtin("bridge_symmetric", nelx=16, nely=8)
    m = _level(p, (16, 8)).domain
    assert m.copies == 2
    # mirrored about the vertical mid-line; the gradient of f(full(x*)) / S is the average of the
    # two copies' gradients
    x = check_mirrored_x(m, (16, 8))
    assert bool((x[:, -1] == 1).all())  # the passive deck


def test_self_weight_loads_and_gradient():
    p = builtin("arch_selfweight", nelx=8, nely=4)
    m = _level(p, (8, 4)).domain
    x = torch.full((32,), 0.5, dtype=torch.float64)
    F = m.forces(x).view(-1, 2)
    # total weight = g * sum(x_e * area) = 1 * 0.5 * 32 (unit cells), all downwards
    assert float(F[:, 1].sum()) == pytest.approx(-16.0)
    assert float(F[:, 0].abs().sum()) == 0
    xg = x.clone().requires_grad_(True)
    assert torch.autograd.gradcheck(m.compliance, (xg,), eps=1e-6, atol=1e-6, rtol=1e-4)
    # Pedersen below mu = 0.25: linear stiffness
    assert float(m.stiffness(torch.tensor([0.1]))) == pytest.approx(0.1 * 0.25**2, rel=1e-6)


@pytest.mark.parametrize("name", ["bridge", "arch_selfweight"])
def test_cached_compliance_equals_the_adjoint_solve_and_reuses_its_solve(name, monkeypatch):
    """The level's compliance (one cached solve, energy surrogate for the gradient) against
    autograd through :meth:`Elasticity.solve`; a second call at the same densities (GCMMA's
    accepted point, then the next step's gradient) does not solve again."""
    p = builtin(name, nelx=16, nely=8)
    for filtered in (False, True):
        m = _level(p, (16, 8), filter="sensitivity" if filtered else "none").domain
        x = (torch.rand(m.n_vars, dtype=torch.float64) * 0.8 + 0.1).requires_grad_(True)
        xs = m.physical(x)[1]
        ref = m.elasticity.solve(m.stiffness(xs), forces=m.forces(xs)).compliance()
        (g_ref,) = torch.autograd.grad(ref, x)
        with torch.no_grad():
            c0 = m.compliance(x)
        calls, solve = [], m.elasticity.solve

        def counted(*a, calls=calls, solve=solve, **k):
            calls.append(1)
            return solve(*a, **k)

        monkeypatch.setattr(m.elasticity, "solve", counted)
        c = m.compliance(x)
        (g,) = torch.autograd.grad(c, x)
        monkeypatch.setattr(m.elasticity, "solve", solve)
        assert calls == []
        torch.testing.assert_close(c.detach(), ref.detach(), rtol=1e-12, atol=0)
        torch.testing.assert_close(c0, ref.detach(), rtol=1e-12, atol=0)
        torch.testing.assert_close(g, g_ref, rtol=1e-10, atol=1e-12 * float(g_ref.abs().max()))


@pytest.mark.parametrize(
    "name", ["bridge", "bridge_symmetric", "shelf", "phone_stand", "arch_selfweight"]
)
def test_builtin_scenarios_discretize_on_every_level(name):
    p = builtin(name)
    shapes = level_shapes(p.shape, 3, p.symmetry)
    for shape in shapes[:2]:  # the coarse levels: cheap, and the hardest for thin boxes
        m = _level(p, shape).domain
        C = float(m.compliance(torch.full((m.n_vars,), 0.5, dtype=torch.float64)))
        assert np.isfinite(C) and C > 0
        if any(region.value == 1 for region in p.passive):
            assert bool(m.passive_solid.any())


def test_self_weight_c_opt_is_consistent_across_levels():
    """Under self-weight ∂C/∂x changes sign and Sigmund's filter made the fine level's SIMP
    diverge (C_opt 1.3e8 against 3.9e4 on the coarse level); unfiltered, the levels agree."""
    p = builtin("arch_selfweight", nelx=32, nely=16)
    s = Settings(delta=2, levels=2, iterations=[6, 3], copt_iterations=[20, 10])
    ref = compliance_reference(p, s)
    coarse, fine = ref.c_opt_per_level
    assert 0.5 < fine / coarse < 2.0, ref.c_opt_per_level
    assert float(ref.density.mean()) >= p.vmin * (1 - 1e-2)
