"""Frequency tuning of 2.5D metallophone bars (Musialski et al. 2016, §6.1)."""

import numpy as np
import pytest
import torch

from designs.frequency import Problem, Settings, build_model, frequency_properties, run
from designs.frequency.bar import ExtrudedBar
from designs.frequency.outline import rectangle_mesh, star
from torchfem.errors import TorchFEMError
from torchfem.materials import Isotropic

ALU = Isotropic(69e9, 0.33, 2700.0)


def test_uniform_bar_matches_beam_theory():
    """Free-free bending of a uniform bar, L/h = 30: Euler–Bernoulli f_n = (β_n L)² c h /
    (2π L² √12), β₁L = 4.7300, β₂L = 7.8532. Shear and rotary inertia (Timoshenko) lower the FE
    values by ≈ ½ (β L)² (h/L)² (1 + E/κG)/12: 0.4 % for mode 1, 1.1 % for mode 2."""
    L, b, h = 0.3, 0.03, 0.01
    pts, tri = rectangle_mesh(L, b, 30, 2)
    bar = ExtrudedBar(
        pts, tri, ALU, thickness=h, bounds=(0.002, 0.012), n_harmonics=4, symmetric=True
    )
    m = bar.modes(torch.zeros(4), 8)
    f = m.frequencies.numpy()[[i for i, k in enumerate(m.kind) if k == "vertical"]]
    c = np.sqrt(69e9 / 2700) * h / np.sqrt(12)
    eb = np.array([4.730041, 7.853205]) ** 2 / (2 * np.pi * L**2) * c
    shear = 0.5 * np.array([4.730041, 7.853205]) ** 2 * (h / L) ** 2 * (1 + 2 * 1.33 / 0.85) / 12
    rel = f[:2] / eb - 1
    assert (rel < 0).all()
    np.testing.assert_allclose(-rel, shear, rtol=0.35)


def _area(pts, tri):
    p = pts[tri]
    u, v = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    return 0.5 * np.abs(u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]).sum()


def test_frequency_gradient_matches_finite_differences():
    """∂φ/∂α through assembly and the eigen-solve, against central differences (the two
    frequencies; the classification shortfalls that follow them are 0 on this bar)."""
    p = Problem(length=0.2, width=0.04, mesh_size=0.02, n_harmonics=3, targets=[600.0, 2000.0])
    props = frequency_properties(p)
    a = torch.tensor([3e-4, -2e-4, 1e-4], requires_grad=True)
    phi = props(a)
    assert phi.shape == (4,) and (phi[2:] == 0).all()
    J = torch.stack([torch.autograd.grad(phi[i], a, retain_graph=True)[0] for i in range(2)])
    eps = 1e-6
    for j in range(3):
        e = torch.zeros(3)
        e[j] = eps
        fd = (props(a.detach() + e) - props(a.detach() - e))[:2] / (2 * eps)
        torch.testing.assert_close(
            J[:, j], fd, rtol=1e-5, atol=1e-6 * float(phi.detach().abs().max())
        )


def test_bar_tuned_to_a4_with_marimba_overtones():
    """The built-in aluminium bar reaches A4 with overtones 1 : 4 : 10 (440, 1760, 4400 Hz) in
    its first three vertical bending modes, every target within the tolerance (0.1 %), in 7
    evaluations (3 full-space + 4 subspace; 10 allowed). The optimizer finds the marimba
    undercut: the middle of the bar about half as thick as its ends (measured 0.46)."""
    p = Problem(shape="bar", targets=[440.0, 1760.0, 4400.0], mesh_size=0.012)
    s = Settings(max_evals=80, progress=False)
    r = run(p, s)
    assert r.optimizer.converged, r.optimizer.reason
    assert np.abs(r.rel_errors).max() <= s.tol
    lo, hi = r.problem.bounds
    assert r.thickness.min() > lo and r.thickness.max() < hi
    assert all(r.kinds[i] == "vertical" for i in r.counted)
    assert r.optimizer.n_full == r.optimizer.outer_iterations == r.iterations
    assert r.optimizer.n_full + r.optimizer.n_sub <= 10
    x = np.abs(r.model.points[:, 0])
    centre, ends = r.thickness[x < 0.02].mean(), r.thickness[x > 0.1].mean()
    assert centre < 0.6 * ends
    assert r.summary()["mass_kg"] == pytest.approx(2700 * float(r.model.volume(r.alpha)))


def test_locked_pair_reaches_one_frequency():
    """A square-section bar has (nearly) repeated bending pairs, vertical and lateral; locking
    the first pair tunes it as one tone: mean to the target, split to zero (both within the
    tolerance, relative to the target), in one outer iteration."""
    p = Problem(
        shape="bar", length=0.2, width=0.01, thickness=0.01, bounds=[0.004, 0.016],
        mesh_size=0.01, n_harmonics=8, modes="all", targets=[1250.0, 1250.0],
    )  # fmt: skip
    assert p.resolved().lock == [(0, 1)]  # equal neighbouring targets are locked by default
    s = Settings(max_evals=40, progress=False)
    r = run(p, s)
    assert r.optimizer.converged, r.optimizer.reason
    f = r.achieved
    assert abs(f.mean() - 1250) / 1250 <= s.tol
    assert abs(f[1] - f[0]) / 1250 <= s.tol
    assert r.summary()["locked_splits_hz"] == [pytest.approx(f[1] - f[0])]
    assert r.optimizer.n_full + r.optimizer.n_sub <= 5  # measured 1 + 2


def test_clear_errors(tmp_path):
    with pytest.raises(TorchFEMError, match="increasing"):
        Problem(targets=[440.0, 400.0])
    with pytest.raises(TorchFEMError, match="at least 1 item"):
        Problem(targets=[])
    with pytest.raises(TorchFEMError, match="equal targets"):
        Problem(targets=[440.0, 450.0], lock=[[0, 1]])
    with pytest.raises(TorchFEMError, match="neighbouring"):
        Problem(targets=[440.0, 440.0, 440.0], lock=[[0, 2]])
    with pytest.raises(FileNotFoundError):
        Problem(shape=str(tmp_path / "missing.csv"))
    with pytest.raises(TorchFEMError, match="strictly inside"):
        Problem(thickness=0.02)
    with pytest.raises(TorchFEMError, match="lo < hi"):
        Problem(bounds=[0.01, 0.002])
    with pytest.raises(TorchFEMError, match="symmetric"):
        build_model(Problem(shape="fish", modes="vertical", length=0.2))
    with pytest.raises(TorchFEMError, match="cuda"):  # not here, or not for these eigen-solves
        run(Problem(), device="cuda")


def test_polygon_file_outline(tmp_path):
    """An outline from a CSV file (mm, with a header row) gives the model of the same built-in
    outline: the same vertices over exactly its area, and the same spectrum to 1e-3 (Delaunay
    ties on the lattice may flip a few diagonals: measured 3e-4)."""
    from shapely.geometry import Polygon

    poly = star(80.0, 44.0, 5)  # mm: the built-in star of length 0.16 m
    path = tmp_path / "star.csv"
    path.write_text("x,y\n" + "\n".join(f"{float(x)!r},{float(y)!r}" for x, y in poly))
    common = dict(modes="all", mesh_size=0.02, n_harmonics=4, targets=[1000.0])
    bar = build_model(Problem(shape=str(path), outline_scale=1e-3, **common))
    ref = build_model(Problem(shape="star", length=0.16, **common))
    assert _area(bar.points, bar.triangles) == pytest.approx(Polygon(poly * 1e-3).area, rel=1e-9)
    np.testing.assert_allclose(bar.points, ref.points, rtol=0, atol=1e-15)
    assert len(bar.triangles) == len(ref.triangles)
    f = bar.modes(torch.zeros(4), 3).frequencies
    torch.testing.assert_close(f, ref.modes(torch.zeros(4), 3).frequencies, rtol=1e-3, atol=0)


def test_block_mass_eigensolve_equals_full_mass():
    """``eigsh(..., mass_block=3)`` (ARPACK's M-products through M₁ of M = M₁ ⊗ I₃) returns the
    same eigenpairs as the full M to round-off, and the mode classification agrees with the
    per-mode energies uᵀ M u of the full matrix; a non-block M is refused."""
    from torchfem.linalg.eigen import eigsh

    pts, tri = rectangle_mesh(0.2, 0.03, 10, 2)
    bar = ExtrudedBar(pts, tri, ALU, thickness=0.008, n_harmonics=4, symmetric=True)
    K, M = (v.detach() for v in bar.matrices(torch.zeros(4)))
    pattern = bar.assembler.pattern
    sigma = -1e-5 * float((pattern.diagonal(K) / pattern.diagonal(M)).max())
    full = eigsh(pattern, K, M, 14, sigma=sigma, backend="splu")
    block = eigsh(pattern, K, M, 14, sigma=sigma, backend="splu", mass_block=3)
    lam = full.eigenvalues[6:]
    np.testing.assert_allclose(block.eigenvalues[6:], lam, rtol=1e-10)
    Ms = pattern.scipy(M)
    Vf, Vb = full.eigenvectors[:, 6:].numpy(), block.eigenvectors[:, 6:].numpy()
    overlap = np.abs(Vf.T @ (Ms @ Vb))
    np.testing.assert_allclose(np.diag(overlap), 1.0, atol=1e-8)  # simple modes: same vectors
    m = bar.modes(torch.zeros(4), 8)
    V = m.vectors.reshape(-1, 8).numpy()
    e_all = np.einsum("ik,ik->k", V, Ms @ V)
    Vz = np.zeros_like(V)
    Vz[2::3] = V[2::3]
    e_z = np.einsum("ik,ik->k", Vz, Ms @ Vz)
    z_dominant = e_z > 0.5 * e_all
    assert all(k == "other" for k, z in zip(m.kind, z_dominant, strict=True) if not z)
    assert m.kind.count("vertical") >= 2
    xy = ((pattern.row == 0) & (pattern.col == 1)) | ((pattern.row == 1) & (pattern.col == 0))
    bad = M.clone()
    bad[xy] = 1e-3 * float(M[(pattern.row == 0) & (pattern.col == 0)])  # couples x and y
    with pytest.raises(TorchFEMError, match="mass_block"):
        eigsh(pattern, K, bad, 14, sigma=sigma, backend="splu", mass_block=3)


@pytest.mark.parametrize(
    "kw, count",
    [
        (dict(length=1e7, mesh_size=0.03), "1.33e+09 triangles"),  # metres typed as micrometres
        (dict(shape="fish", mesh_size=1e-5), "3.16e+08 triangles"),
        (dict(shape="bell", n_around=10_000, n_profile=100), "1e+06 bell vertices"),
    ],
)
def test_a_model_too_fine_to_solve_is_refused_before_meshing(kw, count):
    """The element count comes from the outline's area and the mesh size (a 10^7 m bar at
    3 cm had the fuzzer's process killed for memory); the message says what to change."""
    with pytest.raises(TorchFEMError, match="more than the 200,000 this design solves") as exc:
        build_model(Problem(targets=[900.0], **kw))
    assert count in str(exc.value)


def test_a_sound_with_every_mode_above_nyquist_is_silent_with_a_warning():
    """A bar of very low density rings above 22 kHz; the WAV is then silence, not a crash."""
    from designs.frequency.sound import synthesize

    with pytest.warns(UserWarning, match="above 22050 Hz"):
        y = synthesize([30e3, 45e3], [1.0, 0.5], duration=0.1)
    assert y.shape == (4410,) and not y.any()
    y = synthesize([440.0, 30e3], [1.0, 0.5], duration=0.1)  # the audible partial alone
    assert np.abs(y).max() == pytest.approx(1.0)
