"""Generalized eigenproblem with gradients, and modal analysis against closed forms."""

import math
import warnings

import numpy as np
import pytest
import torch
from torch.autograd import gradcheck

from torchfem import ConvergenceError, Elasticity, Grid, Isotropic, Modal, TorchFEMError
from torchfem.assembly import Assembler
from torchfem.interpolation import pedersen, simp
from torchfem.linalg import (
    ClusterCutWarning,
    ClusterGradientError,
    available_backends,
    cluster_means,
    eigenvalue_clusters,
    eigsh,
)
from torchfem.modal import (
    LocalModeWarning,
    beam_bending_frequency,
    beam_beta_l,
    classify_beam_mode,
    square_torsion_constant,
    verification_frequencies,
)

E, NU, RHO = 1000.0, 0.3, 1.0


def beam(L, shape, clamped=True, E=E, nu=NU, rho=RHO):
    """Square 1 × 1 beam along x, meshed by a Grid of H8; clamped at x = 0 or free-free."""
    nx, ny, nz = shape
    grid = Grid(shape, cell_size=(L / nx, 1 / ny, 1 / nz))
    model = Elasticity(grid, Isotropic(E=E, nu=nu, density=rho))
    if clamped:
        model.fix(where=lambda x: x[:, 0] < 1e-9)
    return grid, model


def symmetric_parametrisation(pattern):
    """Index of each CSR entry's transpose: values v -> ½ (v + v[T]) is symmetric in v."""
    key = pattern.row * pattern.n + pattern.col
    return torch.searchsorted(key, pattern.col * pattern.n + pattern.row)


def dense_eigenvalues(pattern, K, M):
    """Reference: all eigenvalues of the dense pencil (K, M) by Cholesky reduction (LAPACK)."""
    Kd, L = (
        pattern.scipy(K).toarray(),
        torch.linalg.cholesky(torch.from_numpy(pattern.scipy(M).toarray())),
    )
    X = torch.linalg.solve_triangular(L, torch.from_numpy(Kd), upper=False)
    A = torch.linalg.solve_triangular(L, X.T.contiguous(), upper=False)
    return torch.linalg.eigvalsh(0.5 * (A + A.T)).numpy()


def matrices(model, density=1.0):
    modal = Modal(model)
    asm = modal.assembler
    K = asm.values(model.element_stiffness())
    M = asm.values(modal.element_mass(density=density))
    return asm.pattern, K, M


# ---------------------------------------------------------------------------- closed forms
def test_beta_l_roots_match_the_published_tables():
    # Blevins, Formulas for natural frequency and mode shape, Table 8-1
    assert [round(beam_beta_l(n), 4) for n in (1, 2, 3)] == [1.8751, 4.6941, 7.8548]
    assert [round(beam_beta_l(n, "free-free"), 4) for n in (1, 2)] == [4.7300, 7.8532]
    assert square_torsion_constant(1.0) == pytest.approx(0.1406, abs=5e-5)


# ---------------------------------------------------------------------------- eigsh
@pytest.mark.parametrize("backend", ["auto", "splu", "pardiso", "pcg"])
def test_eigsh_matches_dense_generalized_eigh(backend):
    if backend not in available_backends() + ["auto"]:
        pytest.skip(f"{backend} not installed")
    _, model = beam(4.0, (8, 2, 2))
    pattern, K, M = matrices(model)
    lam, V = eigsh(pattern, K, M, 6, backend=backend)
    Kd, Md = pattern.scipy(K).toarray(), pattern.scipy(M).toarray()
    ref = dense_eigenvalues(pattern, K, M)[:6]
    assert np.allclose(lam.numpy(), ref, rtol=1e-10)
    assert torch.allclose(V.T @ torch.from_numpy(Md) @ V, torch.eye(6), atol=1e-12)
    R = torch.from_numpy(Kd) @ V - torch.from_numpy(Md) @ V * lam
    assert R.abs().max() < 1e-9 * lam.max()


def test_eigsh_shift_inside_the_spectrum_finds_the_nearest_eigenvalues():
    _, model = beam(4.0, (8, 2, 2))
    pattern, K, M = matrices(model)
    ref = dense_eigenvalues(pattern, K, M)
    sigma = 0.5 * (ref[9] + ref[10])
    lam = eigsh(pattern, K, M, 2, sigma=sigma).eigenvalues
    nearest = np.sort(ref[np.argsort(np.abs(ref - sigma))[:2]])
    assert np.allclose(lam.numpy(), nearest, rtol=1e-10)


def test_eigsh_free_free_negative_shift_finds_rigid_modes():
    grid = Grid((6, 2, 2))
    model = Elasticity(grid, Isotropic(E=1.0, nu=0.3))
    asm = Assembler(grid.cell_dofs, ~model.fixed)  # no constraints: K is singular
    K = asm.values(model.element_stiffness())
    M = asm.values(grid.element.mass(grid.cell_coords(), 1.0))
    lam = eigsh(asm.pattern, K, M, 8).eigenvalues
    assert lam[:6].abs().max() < 1e-10 * lam[6]
    assert lam[6] > 1e-3


def test_eigsh_rejects_bad_input():
    _, model = beam(4.0, (4, 1, 1))
    pattern, K, M = matrices(model)
    with pytest.raises(TorchFEMError, match="k must be"):
        eigsh(pattern, K, M, pattern.n)
    with pytest.raises(TorchFEMError, match="values"):
        eigsh(pattern, K[:-1], M, 2)
    with pytest.raises(TorchFEMError, match="NaN"):
        eigsh(pattern, K, M * float("nan"), 2)


def test_eigsh_warns_when_k_cuts_a_repeated_cluster():
    _, model = beam(4.0, (8, 2, 2))
    pattern, K, M = matrices(model)
    with pytest.warns(UserWarning, match="cluster"):
        lam, _ = eigsh(pattern, K, M, 1)  # the first bending pair is repeated
    assert lam.shape == (1,)


def test_clusters_and_cluster_means():
    lam = torch.tensor([0.0, 1e-14, 1.0, 2.0, 2.0 + 1e-8, 2.0 + 2e-8, 5.0, 5.0 * (1 + 1e-3)])
    assert eigenvalue_clusters(lam, atol=1e-12) == ((0, 1), (3, 4, 5))
    assert eigenvalue_clusters(lam, rtol=2e-3, atol=1e-12) == ((0, 1), (3, 4, 5), (6, 7))
    means = cluster_means(lam, rtol=1e-6, atol=1e-12)
    assert torch.allclose(means[3:6], lam[3:6].mean().expand(3))
    assert means[2] == lam[2] and means[6] == lam[6]


def test_gradcheck_eigsh_values_and_vectors_wrt_K_and_M():
    # plane-stress Q4 cantilever: simple eigenvalues
    grid = Grid((2, 1))
    model = Elasticity(grid, Isotropic(1.0, 0.3))
    model.fix(where=lambda x: x[:, 0] < 1e-9)
    asm = model.assembler
    K0 = asm.values(model.element_stiffness(torch.rand(grid.n_cells) + 0.5))
    M0 = asm.values(grid.element.mass(grid.cell_coords(), torch.rand(grid.n_cells) + 0.5))
    T = symmetric_parametrisation(asm.pattern)

    def f(k, m):
        lam, V = eigsh(asm.pattern, 0.5 * (k + k[T]), 0.5 * (m + m[T]), 3)
        return lam, V

    lam = f(K0, M0)[0]
    assert eigenvalue_clusters(lam, rtol=1e-3) == ()
    assert gradcheck(f, (K0.clone().requires_grad_(), M0.clone().requires_grad_()))


def test_eigenvector_gradient_in_a_repeated_cluster_is_refused():
    _, model = beam(4.0, (4, 2, 2))
    pattern, K, M = matrices(model)
    K = K.clone().requires_grad_()
    lam, V = eigsh(pattern, K, M, 3)
    with pytest.raises(TorchFEMError, match="repeated cluster"):
        V[:, 0].sum().backward()


# ---------------------------------------------------------------------------- Modal: physics
def bending_errors(modes, L, support):
    ref = [beam_bending_frequency(n, L, E, 1 / 12, RHO, 1.0, support) for n in (1, 1, 2, 2)]
    return [float(f) / r - 1 for f, r in zip(modes.frequencies[:4], ref, strict=True)]


def test_clamped_free_beam_within_two_percent_of_euler_bernoulli():
    grid, model = beam(20.0, (100, 4, 4))
    modes = Modal(model).modes(4)
    assert modes.n_rigid == 0 and len(modes.rigid_eigenvalues) == 0
    assert modes.clusters == ((0, 1), (2, 3))  # square section: y and z bending pairs
    assert all(classify_beam_mode(grid, s) == "bending" for s in modes.shapes)
    errors = bending_errors(modes, 20.0, "clamped-free")
    assert max(abs(e) for e in errors) < 0.02, errors
    # mode shapes are mass-normalised and vanish on the clamped face
    assert modes.shapes[:, grid.select_nodes(lambda x: x[:, 0] < 1e-9)].abs().max() == 0


def test_free_free_beam_skips_six_rigid_modes_and_matches_euler_bernoulli():
    grid, model = beam(20.0, (100, 4, 4), clamped=False)
    modal = Modal(model)
    modes = modal.modes(4)
    assert modes.n_rigid == 6
    assert modes.rigid_eigenvalues.abs().max() < 1e-9 * modes.eigenvalues[0]
    assert modes.clusters == ((0, 1), (2, 3))
    errors = bending_errors(modes, 20.0, "free-free")  # βL = 4.7300, 7.8532
    assert max(abs(e) for e in errors) < 0.02, errors
    with pytest.warns(UserWarning, match="cluster"):  # 2 of the 6 zero eigenvalues
        kept = modal.modes(2, skip_rigid=False)
    assert kept.eigenvalues.abs().max() < 1e-9 * modes.eigenvalues[0]
    assert kept.clusters == ((0, 1),)  # the two returned rigid modes: one zero cluster


def test_rigid_mode_count_of_partial_supports():
    grid, model = beam(4.0, (4, 1, 1), clamped=False)
    model.fix(where=lambda x: x[:, 0] < 1e-9, dofs="x")  # a roller face: 3 rigid modes left
    assert Modal(model).n_rigid == 3
    q = Elasticity(Grid((3, 2)))
    assert Modal(q).n_rigid == 3


def test_2d_modes_scale_with_thickness_and_density():
    grid = Grid((8, 2), cell_size=0.5)
    lam = []
    for t, rho in [(1.0, 1.0), (2.0, 1.0), (1.0, 4.0)]:
        model = Elasticity(grid, Isotropic(1.0, 0.3, density=rho), thickness=t)
        model.fix(where=lambda x: x[:, 0] < 1e-9)
        lam.append(Modal(model).modes(3).eigenvalues)
    assert torch.allclose(lam[1], lam[0], rtol=1e-10)  # K and M both scale with thickness
    assert torch.allclose(lam[2], lam[0] / 4, rtol=1e-10)


def test_verification_frequencies_identifies_modes():
    r = verification_frequencies()
    assert list(r) == [f"frequency_{i}" for i in range(1, 7)]
    kinds = [e["mode"] for e in r.values()]
    assert kinds == ["bending 1", "bending 1", "bending 2", "bending 2", "torsion 1", "axial 1"]
    G = E / (2 * (1 + NU))
    assert r["frequency_5"]["reference"] == pytest.approx(
        math.sqrt(G * 0.1406 / (1 / 6)) / 40, rel=1e-3
    )
    assert r["frequency_6"]["reference"] == pytest.approx(math.sqrt(E) / 40)
    # the first bending pair and the axial mode are close on this 40×4×4 mesh (L/h = 10: shear
    # and rotary inertia lower bending 2 by a few % relative to Euler–Bernoulli)
    assert r["frequency_1"]["rel_error"] < 0.02
    assert r["frequency_6"]["rel_error"] < 0.01
    assert max(e["rel_error"] for e in r.values()) < 0.05


def test_modes_rejects_bad_input():
    _, model = beam(4.0, (4, 1, 1))
    modal = Modal(model)
    with pytest.raises(TorchFEMError, match="k must"):
        modal.modes(0)
    with pytest.raises(TorchFEMError, match="free dofs"):
        modal.modes(10_000)
    with pytest.raises(TorchFEMError, match="density"):
        modal.modes(2, density=-1.0)
    with pytest.raises(TorchFEMError, match="mass_scale"):
        modal.modes(2, mass_scale=torch.ones(3))


# ---------------------------------------------------------------------------- Modal: gradients
@pytest.fixture
def small_beam():
    grid, model = beam(4.0, (4, 2, 2), E=1.0)
    return grid, Modal(model)


def test_small_beam_spectrum(small_beam):
    grid, modal = small_beam
    modes = modal.modes(5)
    assert modes.clusters == ((0, 1), (3, 4))  # bending pair, torsion (simple), bending pair
    kinds = [classify_beam_mode(grid, x) for x in modes.shapes]
    assert kinds == ["bending", "bending", "torsion", "bending", "bending"]


def test_gradcheck_simple_eigenvalue_wrt_cell_stiffness_and_nodes(small_beam):
    grid, modal = small_beam
    s = (torch.rand(grid.n_cells) + 0.5).requires_grad_()
    assert gradcheck(lambda x: modal.modes(3, x).eigenvalues[2], (s,))
    nodes = grid.nodes.clone().requires_grad_()  # 135 inputs: one random direction (fast mode)
    assert gradcheck(lambda x: modal.modes(3, nodes=x).eigenvalues[2], (nodes,), fast_mode=True)
    mid = grid.select_nodes(lambda x: (x[:, 0] - 2).abs() < 1e-9)  # every input: one section

    def on_section(x):
        return modal.modes(3, nodes=grid.nodes.index_put((mid,), x)).eigenvalues[2]

    assert gradcheck(on_section, (grid.nodes[mid].clone().requires_grad_(),))


def test_gradcheck_repeated_pair_sum_and_mean(small_beam):
    grid, modal = small_beam
    # stiffness varying along x only keeps the y–z symmetry: the pair stays exactly repeated
    s = (torch.rand(grid.shape[0], 1, 1) + 0.5).expand(grid.shape).reshape(-1).clone()
    modes = modal.modes(3, s)  # bending pair, torsion
    assert modes.clusters == ((0, 1),)
    assert float(modes.eigenvalues[1] - modes.eigenvalues[0]) < 1e-10 * float(modes.eigenvalues[0])
    s.requires_grad_()
    assert gradcheck(lambda x: modal.modes(3, x).eigenvalues[:2].sum(), (s,))
    assert gradcheck(lambda x: modal.modes(3, x).cluster_means()[:2], (s,), fast_mode=True)
    nodes = grid.nodes.clone().requires_grad_()
    f = lambda x: modal.modes(3, nodes=x).frequencies[:2].mean()  # noqa: E731
    assert gradcheck(f, (nodes,), fast_mode=True)


def test_gradcheck_density_mass_scale_and_material(small_beam):
    grid, modal = small_beam
    rho = (torch.rand(grid.n_cells) + 0.5).requires_grad_()
    assert gradcheck(lambda r: modal.modes(3, density=r).eigenvalues[2], (rho,))
    m = (torch.rand(grid.n_cells) + 0.5).requires_grad_()
    assert gradcheck(lambda x: modal.modes(3, mass_scale=x).frequencies[2], (m,), fast_mode=True)
    Ec = (torch.rand(grid.n_cells) + 0.5).requires_grad_()
    f = lambda e: modal.modes(3, C=Isotropic(e, 0.3).voigt(3)).eigenvalues[2]  # noqa: E731
    assert gradcheck(f, (Ec,), fast_mode=True)


def test_mode_shape_gradient_for_a_simple_mode(small_beam):
    grid, modal = small_beam
    s = (torch.rand(grid.n_cells) + 0.5).requires_grad_()
    tip = grid.select_nodes(lambda x: x[:, 0] > 4 - 1e-9)
    assert gradcheck(lambda x: modal.modes(3, x).shapes[2, tip, 1], (s,))  # torsion, tip u_y


def test_no_warning_when_clusters_are_whole(small_beam):
    _, modal = small_beam
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # any warning fails the test
        assert len(modal.modes(3).eigenvalues) == 3
    with pytest.warns(UserWarning, match="cluster"):
        assert len(modal.modes(4).eigenvalues) == 4


# ---------------------------------------------------------------------------- repeated clusters
def test_one_member_of_a_repeated_pair_has_no_gradient_eigenvalue_or_vector(small_beam):
    """The square cantilever's first bending pair is exactly repeated: λ₁ alone, a weighted
    combination and a mode shape of the pair all raise, the same way; the sum does not."""
    grid, modal = small_beam
    s = torch.ones(grid.n_cells, requires_grad=True)
    modes = modal.modes(3, s)
    assert modes.clusters == ((0, 1),)
    with pytest.raises(ClusterGradientError, match=r"repeated eigenvalues \(0, 1\) unequally"):
        modes.eigenvalues[0].backward(retain_graph=True)
    with pytest.raises(ClusterGradientError, match="unequally"):
        (modes.frequencies[0] + 2 * modes.frequencies[1]).backward(retain_graph=True)
    with pytest.raises(ClusterGradientError, match="eigenvector 1 belongs to the repeated"):
        modes.shapes[1].sum().backward(retain_graph=True)
    assert s.grad is None
    (modes.eigenvalues[0] ** 2 + modes.eigenvalues[1] ** 2).backward()  # symmetric: fine
    assert torch.isfinite(s.grad).all() and s.grad.abs().max() > 0


def test_a_cluster_cut_by_k_has_no_gradient(small_beam):
    grid, modal = small_beam
    s = torch.ones(grid.n_cells, requires_grad=True)
    with pytest.warns(ClusterCutWarning, match="mode 0 belongs to a repeated cluster"):
        modes = modal.modes(1, s)
    assert modes.cut == (0,) and modes.clusters == ()
    with pytest.raises(ClusterGradientError, match="continues beyond the eigenpairs computed"):
        modes.eigenvalues[0].backward()


def test_cut_cluster_policies(small_beam):
    grid, modal = small_beam
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        dropped = modal.modes(4, cut_cluster="drop")  # bending pair, torsion, half a pair
    whole = modal.modes(5)
    assert dropped.cut == (3,) and len(dropped.eigenvalues) == 3
    assert torch.allclose(dropped.eigenvalues, whole.eigenvalues[:3], rtol=1e-10)
    assert dropped.clusters == ((0, 1),) and dropped.shapes.shape[0] == 3
    with pytest.raises(TorchFEMError, match="mode 3 belongs to a repeated cluster"):
        modal.modes(4, cut_cluster="raise")
    with pytest.raises(TorchFEMError, match="cut_cluster must be one of 'warn', 'drop', 'raise'"):
        modal.modes(4, cut_cluster="ignore")
    pattern, K, M = matrices(beam(4.0, (4, 2, 2), E=1.0)[1])
    pairs = eigsh(pattern, K, M, 4, cut_cluster="drop")
    assert pairs.cut == (3,) and len(pairs.eigenvalues) == 3 and pairs.eigenvectors.shape[1] == 3


def test_eigenpairs_report_the_solve(small_beam):
    """The public result: clusters, the solver's backend and shift, its shift-invert solves and
    residual (independently recomputed); it unpacks as (eigenvalues, eigenvectors)."""
    _, model = beam(4.0, (4, 2, 2), E=1.0)
    pattern, K, M = matrices(model)
    pairs = eigsh(pattern, K, M, 5)
    lam, V = pairs
    assert lam is pairs.eigenvalues and V is pairs.eigenvectors
    assert pairs.clusters == ((0, 1), (3, 4)) and pairs.cut == ()
    assert pairs.backend == "splu" and pairs.sigma < 0 and 10 <= pairs.iterations <= 200
    assert pairs.residual < 1e-12
    loose = eigsh(pattern, K, M, 5, tol=1e-6)  # fewer solves, a residual above round-off
    lam, V = loose
    assert loose.iterations < pairs.iterations
    Kd, Md = (torch.from_numpy(pattern.scipy(v).toarray()) for v in (K, M))
    res = torch.linalg.vector_norm(Kd @ V - Md @ V * lam, dim=0)
    ref = torch.linalg.vector_norm(Kd @ V, dim=0) + (lam.abs() + abs(loose.sigma)) * (
        torch.linalg.vector_norm(Md @ V, dim=0)
    )
    assert 1e-11 < loose.residual < 1e-6
    assert loose.residual == pytest.approx(float((res / ref).max()), rel=1e-3)
    modes = Modal(model).modes(5)
    assert modes.eigenpairs.backend == "splu" and modes.eigenpairs.iterations > 0


@pytest.mark.parametrize("support", ["clamped", "roller", "free"])
def test_modal_matches_dense_eigh_with_and_without_the_block_mass(support):
    """Modal uses M = M₁ ⊗ I₃ (``mass_block``) when every node is fixed in all axes or none
    (clamped, free) and the full M otherwise (roller): both equal scipy.linalg.eigh on the
    same dense matrices."""
    import scipy.linalg as sla

    grid, model = beam(3.0, (3, 2, 2), clamped=support == "clamped")
    if support == "roller":
        model.fix(where=lambda x: x[:, 0] < 1e-9, dofs="x")
        model.fix(where=lambda x: (x[:, 0] < 1e-9) & (x[:, 1] < 1e-9), dofs="yz")
    modal = Modal(model)
    assert modal._mass_block(modal.assembler) == (1 if support == "roller" else 3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ClusterCutWarning)  # where the 6th mode's pair is cut
        modes = modal.modes(6)
    pattern, K, M = matrices(model)
    ref = sla.eigh(pattern.scipy(K).toarray(), pattern.scipy(M).toarray(), eigvals_only=True)
    ref = ref[modes.n_rigid : modes.n_rigid + 6]
    assert np.allclose(modes.eigenvalues.numpy(), ref, rtol=1e-10)


# ---------------------------------------------------------------------------- density designs
def strip_design(interpolation):
    """A plane-stress cantilever domain 40 × 10, clamped at x = 0, whose density is 1 in a
    horizontal strip 4 cells high and 1e-3 (void) elsewhere: a thresholded design with void
    on both sides of the structure."""
    grid = Grid((40, 10))
    model = Elasticity(grid, Isotropic(1.0, 0.3, density=1.0))
    model.fix(where=lambda p: p[:, 0] < 1e-9)
    y = grid.centroids()[:, 1]
    x = torch.where((y > 3) & (y < 7), 1.0, 1e-3)
    return Modal(model), interpolation(x), x


def strip_alone_frequencies(n=4):
    """Reference: the strip alone (40 × 4, clamped), by scipy.linalg.eigh on its dense K, M."""
    import scipy.linalg as sla

    grid = Grid((40, 4))
    model = Elasticity(grid, Isotropic(1.0, 0.3, density=1.0))
    model.fix(where=lambda p: p[:, 0] < 1e-9)
    pattern, K, M = matrices(model)
    lam = sla.eigh(pattern.scipy(K).toarray(), pattern.scipy(M).toarray(), eigvals_only=True)
    return np.sqrt(lam[:n]) / (2 * np.pi)


def test_pedersen_law_on_a_thresholded_design_gives_the_structure_frequencies():
    """scale = pedersen(x), mass_scale = x with void x = 1e-3: the first four frequencies are
    the strip's own (its FE model alone, dense eigh) to 0.1 %, with no local-mode warning; the
    first is Euler–Bernoulli's to 1 %."""
    modal, scale, x = strip_design(pedersen)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        modes = modal.modes(4, scale, x)
    ref = strip_alone_frequencies()
    assert np.allclose(modes.frequencies.numpy(), ref, rtol=1e-3, atol=0)
    eb = beam_bending_frequency(1, 40.0, 1.0, 4.0**3 / 12, 1.0, 4.0)
    assert float(modes.frequencies[0]) == pytest.approx(eb, rel=0.01)
    pattern, K, M = matrices(modal.model)  # the same solver on these matrices: dense eigh
    asm = modal.assembler
    Kd = pattern.scipy(asm.values(modal.model.element_stiffness(scale))).toarray()
    Md = pattern.scipy(asm.values(modal.element_mass(x))).toarray()
    import scipy.linalg as sla

    dense = sla.eigh(Kd, Md, eigvals_only=True, subset_by_index=[0, 3])
    assert np.allclose(modes.eigenvalues.numpy(), dense, rtol=1e-10)


@pytest.mark.parametrize("law", ["simp", "power"])
def test_simp_on_a_thresholded_design_warns_of_local_void_modes(law):
    """scale = simp(x) or x**3 with mass_scale = x: the void's stiffness-to-mass ratio falls
    like x², its local modes come first (f₁ 5–8× below the structure's) and are flagged."""
    f = simp if law == "simp" else (lambda x: x**3)
    modal, scale, x = strip_design(f)
    with pytest.warns(LocalModeWarning, match=r"mode\(s\) \[0, 1, 2, 3\].*pedersen"):
        modes = modal.modes(4, scale, x)
    assert float(modes.frequencies[0]) < 0.2 * strip_alone_frequencies(1)[0]


def test_advice_for_void_without_mass_and_unseparable_spectra():
    modal, _, x = strip_design(pedersen)
    with pytest.raises(TorchFEMError, match=r"dofs without mass .*mass_scale=x.clamp_min"):
        modal.modes(2, pedersen(x), torch.where(x < 1, 0.0, 1.0))
    tiny = torch.where(x < 1, 1e-6, 1.0)  # void at 1e-6: x**3 / x = 1e-12 there
    with pytest.raises(ConvergenceError, match=r"ARPACK found only .*pedersen.*tol.*maxiter"):
        modal.modes(4, tiny**3, tiny, maxiter=5)
    with pytest.raises(TorchFEMError, match="tol must be in"):
        modal.modes(2, tol=-1.0)
    with pytest.raises(TorchFEMError, match="maxiter must be a positive integer"):
        modal.modes(2, maxiter=0)
