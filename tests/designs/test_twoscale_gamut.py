"""The microstructure database and the gamut SDF (Zhu et al. 2017, §5): the SDF against analytic
signed distances, its gradient, the shipped database against homogenization and the
Hashin–Shtrikman bounds, the sampler's growth, files and the fast batched homogenization."""

import doctest
import importlib

import numpy as np
import pytest
import torch

from designs.twoscale.cells import (
    connected,
    corner_contacts,
    cubic_constants,
    expand,
    homogenize_small,
    n_triangle,
    triangle_index,
    triangle_of,
)
from designs.twoscale.database import Database, load_database, parse_materials
from designs.twoscale.gamut import Gamut
from designs.twoscale.sampling import build_database, cell_properties
from designs.twoscale.sdf import GamutSDF, interpolate, load_gamut, signed_distance_grid
from torchfem import TorchFEMError
from torchfem.homogenization import fit_symmetry, homogenize


# ---------------------------------------------------------------------------- the SDF
def _uniform_ball(n, dim, centre, radius, rng):
    d = rng.normal(size=(n, dim))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return centre + d * radius * rng.random((n, 1)) ** (1 / dim)


def _query(phi, resolution, q):
    n = phi.shape[0]
    values = torch.as_tensor(phi).reshape(-1)
    return interpolate(values, n, torch.as_tensor(q), resolution, 3).numpy()


@pytest.mark.parametrize("dim, n, resolution", [(2, 6000, 48), (3, 20000, 24), (4, 15000, 14)])
def test_sdf_of_points_in_a_ball_is_its_signed_distance(dim, n, resolution):
    rng = np.random.default_rng(dim)
    centre, radius = np.full(dim, 0.5), 0.3
    phi, r = signed_distance_grid(_uniform_ball(n, dim, centre, radius, rng), resolution)
    h = 1 / resolution
    q = rng.random((4000, dim)) * 1.4 - 0.2  # also outside the grid
    exact = np.linalg.norm(q - centre, axis=1) - radius
    err = np.abs(_query(phi, resolution, q) - exact)
    # Zhu & Bridson's surface lies about 0.6 r outside the outermost points (r the particle
    # radius, about a cell: 1.06 h in 2D, 1.5 h in 4D); the far field adds under half a cell
    assert r <= 1.5 * h + 1e-12
    assert err.max() < 0.5 * h + r, (err.max() / h, r / h)
    assert np.median(err) < r, (np.median(err) / h, r / h)


def test_sdf_of_points_in_a_box_is_its_signed_distance():
    rng = np.random.default_rng(7)
    lo, hi = np.array([0.2, 0.3, 0.25]), np.array([0.8, 0.6, 0.7])
    phi, r = signed_distance_grid(lo + rng.random((30000, 3)) * (hi - lo), 32)
    q = rng.random((4000, 3))
    # the exact signed distance to a box
    d = np.maximum(lo - q, q - hi)
    exact = np.linalg.norm(np.clip(d, 0, None), axis=1) + np.minimum(d.max(1), 0)
    err = np.abs(_query(phi, 32, q) - exact)
    assert err.max() < 0.5 / 32 + r, (err.max() * 32, r * 32)  # the box's corners round off


def test_phi_gradient_gradcheck_and_finite_differences():
    g = load_gamut("2d-cubic")
    db = load_database("2d-cubic")
    rng = np.random.default_rng(0)
    p = torch.as_tensor(db.properties[rng.choice(len(db), 6, replace=False)])
    p = (p + 0.01 * torch.randn(p.shape, dtype=torch.float64)).requires_grad_(True)
    assert torch.autograd.gradcheck(g.phi, (p,), eps=1e-7, atol=1e-6)
    # ∇Φ against central differences of Φ itself
    grad = g.grad(p)
    eps = 1e-6
    for a in range(4):
        e = torch.zeros(4, dtype=torch.float64)
        e[a] = eps
        fd = (g.phi(p.detach() + e) - g.phi(p.detach() - e)) / (2 * eps)
        torch.testing.assert_close(grad[:, a], fd, rtol=1e-5, atol=1e-6)


def test_phi_batched_device_agnostic_and_outside_is_positive():
    g = load_gamut("2d-cubic")
    assert isinstance(g, Gamut) and g.symmetry == "cubic"
    u = torch.rand(200_000, 4, dtype=torch.float64)
    phi = g.phi(g.lower + u * (g.upper - g.lower))
    assert phi.shape == (200_000,) and torch.isfinite(phi).all()
    p32 = torch.tensor(load_database("2d-cubic").properties[:5], dtype=torch.float32)
    assert g.phi(p32).dtype == torch.float32
    # stiffer than the solid, or denser than 1: outside
    bad = torch.tensor([[0.5, 1.2, 0.3, 0.1], [1.3, 0.5, 0.3, 0.2]], dtype=torch.float64)
    assert (g.phi(bad) > 0).all()


# ---------------------------------------------------------------------------- the database
def test_every_database_point_lies_inside_its_gamut():
    db, g = load_database("2d-cubic"), load_gamut("2d-cubic")
    phi = g.phi(torch.tensor(db.properties))
    assert float(phi.max()) <= 0.5 * g.h, float(phi.max())


@pytest.mark.slow  # all 5,513 cells: 6–20 s on 2 loaded cores
def test_database_cells_rehomogenize_to_their_properties():
    db = load_database("2d-cubic")
    assert db.voxels.shape[1:] == (16, 16) and 2000 <= len(db)
    props = cell_properties(db.voxels, db.materials, db.nu)
    np.testing.assert_allclose(props, db.properties, rtol=1e-8, atol=1e-12)
    # and the reference homogenization (sparse direct, one cell at a time) on a sample
    rng = np.random.default_rng(1)
    pick = rng.choice(len(db), 8, replace=False)
    x = torch.as_tensor(db.voxels[pick], dtype=torch.float64)
    C = homogenize(x, E=1.0, nu=db.nu, void_E=db.materials[0], dim=2)
    for i, Ci in zip(pick, C, strict=True):
        fit = fit_symmetry(Ci, "cubic")
        assert fit.error < 1e-10  # the cells are exactly square-symmetric
        expected = [db.voxels[i].mean(), *(fit.constants[k] for k in ("E", "nu", "G"))]
        np.testing.assert_allclose(expected, db.properties[i], rtol=1e-6)


def test_database_cells_are_valid_microstructures():
    db = load_database("2d-cubic")
    v = db.voxels
    np.testing.assert_array_equal(db.properties[:, 0], v.mean(axis=(1, 2)))
    assert (v == v.transpose(0, 2, 1)).all() and (v == v[:, ::-1]).all()  # D4
    assert connected(v).all() and not corner_contacts(v).any()
    keys = {c.tobytes() for c in np.packbits(v.reshape(len(v), -1), axis=1)}
    assert len(keys) == len(v)  # no duplicates
    assert set(db.provenance["origin"]) == {"random", "resampled", "continuous"}


def hs_upper_2d(f, k1, m1, k2, m2):
    """2D Hashin–Shtrikman upper bounds (bulk, shear) of two well-ordered isotropic phases
    (k1 ≥ k2, m1 ≥ m2), stiff phase fraction f:
        κ_U = κ1 + (1 − f) / (1/(κ2 − κ1) + f/(κ1 + μ1))
        μ_U = μ1 + (1 − f) / (1/(μ2 − μ1) + f (κ1 + 2μ1) / (2μ1 (κ1 + μ1)))."""
    kU = k1 + (1 - f) / (1 / (k2 - k1) + f / (k1 + m1))
    mU = m1 + (1 - f) / (1 / (m2 - m1) + f * (k1 + 2 * m1) / (2 * m1 * (k1 + m1)))
    return kU, mU


def _bound_ratios(p, materials, nu):
    """(κ/κ_U, trace ratio) per row of p = [ρ, E, ν, G] (2D cubic, plane stress)."""
    rho, E, nu_h, G = np.asarray(p).T
    soft, stiff = materials
    # plane-stress phases: area bulk modulus E/(2(1 − ν)), shear E/(2(1 + ν))
    k1, m1 = stiff / (2 * (1 - nu)), stiff / (2 * (1 + nu))
    k2, m2 = soft / (2 * (1 - nu)), soft / (2 * (1 + nu))
    kU, mU = hs_upper_2d(rho, k1, m1, k2, m2)
    # square symmetry: hydrostatic strain gives hydrostatic stress, κ = (C11 + C12)/2
    kappa = E / (2 * (1 - nu_h))
    # the two shear moduli (C11 − C12)/2 and C33 in the trace form of the shear bound (the
    # shear part of Milton & Kohn's 1988 trace bounds as it reduces to HS for isotropic cells),
    # 1/(μ1 − μa) + 1/(μ1 − μb) ≤ 2/(μ1 − μ_U) (one alone may exceed μ_U: a square grid's)
    mu_a = E / (2 * (1 + nu_h))
    trace = (1 / (m1 - mu_a) + 1 / (m1 - G)) * (m1 - mU) / 2
    return kappa / kU, trace


def test_database_moduli_obey_the_hashin_shtrikman_upper_bounds():
    db = load_database("2d-cubic")
    solid = db.properties[:, 0] == 1
    # the solid cell is the base material (where the bounds are equalities)
    assert solid.sum() == 1
    np.testing.assert_allclose(db.properties[solid][0], [1, 1, db.nu, 1 / (2 * (1 + db.nu))])
    db = db.subset(~solid)
    bulk, trace = _bound_ratios(db.properties, db.materials, db.nu)
    # one bilinear element per voxel is stiffer than the continuum (a conforming FE model
    # overestimates the energy): a 16² cell with a 3 × 3 pore comes out 1.7 % above the trace
    # bound, and 3.4 % below once each voxel is 2 × 2 elements; within 3 % at 16²
    assert bulk.max() < 1.03 and trace.max() < 1.03, (bulk.max(), trace.max())
    # and below the bounds where resolved: nested refinement only lowers those energies, so
    # refining the cells at or above a bound at 16² checks every cell
    near = np.flatnonzero((bulk > 0.999) | (trace > 0.999))
    fine = np.kron(db.voxels[near], np.ones((1, 2, 2), bool))
    bulk2, trace2 = _bound_ratios(cell_properties(fine, db.materials, db.nu), db.materials, db.nu)
    assert (bulk2 < 1).all() and (trace2 < 1).all(), (bulk2.max(), trace2.max())
    # the samples reach towards the bounds: some cell within 5 % of the bulk bound
    assert bulk.max() > 0.95


def test_sampler_grows_the_gamut_and_records_provenance():
    db = build_database(initial=300, samples=150, continuous=6, mma_steps=10, cycles=2,
                        resolution=12, sdf_resolution=12, tol=-1.0, progress=False)  # fmt: skip
    history = db.info["history"]
    volumes = [h["volume"] for h in history]
    # each cycle adds cells beyond the boundary; the volume is not strictly monotone (new
    # interior points pull Zhu & Bridson's local means inwards), so: grown over the cycles
    assert len(volumes) == 3 and volumes[1] > volumes[0] and volumes[2] > 1.02 * volumes[0]
    assert db.voxels.shape[1:] == (12, 12)
    origin = db.provenance["origin"]
    assert {"random", "resampled"} <= set(origin)
    assert (db.cycle[origin == "random"] == 0).all() and (db.cycle[origin != "random"] > 0).all()
    # the two-material case: no connectivity filter, the soft phase carries load
    two = build_database(initial=60, samples=20, continuous=2, mma_steps=3, cycles=1,
                         resolution=8, sdf_resolution=8, materials=(1e-3, 1.0), nu=0.48,
                         tol=-1.0, progress=False)  # fmt: skip
    assert two.materials == (1e-3, 1.0) and two.nu == 0.48 and not two.is_void
    assert (two.provenance["origin"] == "random").sum() == 60
    # every cell at least as stiff as the soft phase and at most the stiff one (Reuss, Voigt)
    rho, E = two.properties[:, 0], two.properties[:, 1]
    assert (E >= 1 / (rho / 1.0 + (1 - rho) / 1e-3) * (1 - 1e-9)).all()
    assert (E <= (rho + (1 - rho) * 1e-3) * (1 + 1e-9)).all()


def test_save_load_round_trip_and_nearest(tmp_path):
    db = load_database("2d-cubic")
    part = db.subset(np.arange(50))
    g = GamutSDF.from_database(part)
    path = part.save(tmp_path / "db.npz", gamut=g)
    back = load_database(path)
    np.testing.assert_array_equal(back.voxels, part.voxels)
    np.testing.assert_array_equal(back.properties, part.properties)
    assert back.materials == part.materials and back.info == part.info
    np.testing.assert_array_equal(back.origin, part.origin)
    g2 = load_gamut(path)  # the stored field (float32 on disk)
    p = torch.tensor(part.properties)
    torch.testing.assert_close(g2.phi(p), g.phi(p), atol=1e-6, rtol=0)
    part.save(tmp_path / "plain.npz")  # no field stored: load_gamut builds it from the points
    torch.testing.assert_close(load_gamut(tmp_path / "plain.npz").phi(p), g.phi(p))
    g.save(tmp_path / "g.npz")
    torch.testing.assert_close(load_gamut(tmp_path / "g.npz").phi(p), g.phi(p), atol=1e-6, rtol=0)
    assert [f.name for f in tmp_path.iterdir()] != [] and not list(tmp_path.glob(".*"))
    idx, dist = part.nearest(part.properties[[3, 9]], k=2, return_distance=True)
    assert idx.shape == (2, 2) and list(idx[:, 0]) == [3, 9] and (dist[:, 0] == 0).all()
    assert part.nearest(torch.tensor(part.properties[:4]), 1).shape == (4, 1)


def test_bad_inputs_raise_clear_errors(tmp_path):
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(TorchFEMError, match="not a database"):
        load_database(tmp_path / "junk.npz")
    with pytest.raises(TorchFEMError, match="neither a shipped"):
        load_database("3d-cubic")
    with pytest.raises(TorchFEMError, match="neither a shipped"):
        load_gamut(tmp_path / "missing.npz")
    with pytest.raises(TorchFEMError, match="properties of shape"):
        Database(np.zeros((2, 4, 4), bool), np.zeros((2, 3)))
    for spec in ("void", "1,void", "2,1", "x,1"):
        with pytest.raises(TorchFEMError):
            parse_materials(spec)
    assert parse_materials("void,2") == (1e-9, 1.0)


# ---------------------------------------------------------------------------- cells
def test_triangle_cells_are_exactly_cubic():
    r = 16
    assert n_triangle(r) == 36 and triangle_index(r).max() == 35
    rng = np.random.default_rng(3)
    tri = rng.random((3, 36)) < 0.6
    cells = expand(tri, r)
    np.testing.assert_array_equal(triangle_of(cells), tri)
    C = homogenize(torch.as_tensor(cells[0], dtype=torch.float64), void_E=1e-3)
    assert fit_symmetry(C, "cubic").error < 1e-12


def test_homogenize_small_matches_homogenize_and_its_gradient():
    gen = torch.Generator().manual_seed(0)
    m = 1e-3 + torch.rand(4, 6, 6, dtype=torch.float64, generator=gen)  # no symmetry at all
    C = homogenize_small(m, nu=0.35, chunk=3)
    ref = homogenize(torch.ones(4, 6, 6), nu=0.35, scale=m, dim=2)
    torch.testing.assert_close(C, ref, rtol=1e-10, atol=1e-14)
    s = (1e-2 + torch.rand(2, 4, 4, dtype=torch.float64, generator=gen)).requires_grad_(True)
    assert torch.autograd.gradcheck(lambda v: homogenize_small(v, nu=0.3), (s,))
    # a D4 cell takes the mirror subspaces: C as the dense path gives it, and its gradient (the
    # finite differences of gradcheck break the symmetry, so they run the dense path)
    d4 = torch.as_tensor(1e-2 + expand(np.random.default_rng(5).random((2, n_triangle(6))), 6))
    noisy = d4 * (1 + 1e-12 * torch.rand(d4.shape, dtype=torch.float64, generator=gen))
    torch.testing.assert_close(homogenize_small(d4), homogenize_small(noisy), rtol=1e-9, atol=1e-13)
    assert torch.autograd.gradcheck(homogenize_small, (d4.clone().requires_grad_(True),))
    E, nu, G = cubic_constants(homogenize_small(torch.ones(1, 4, 4), nu=0.3))[0].tolist()
    assert (round(E, 12), round(nu, 12), round(G, 12)) == (1.0, 0.3, round(1 / 2.6, 12))


def test_connectivity_filters():
    cross = np.zeros((1, 8, 8), bool)
    cross[0, 3:5, :] = cross[0, :, 3:5] = True
    island = np.zeros((1, 8, 8), bool)
    island[0, 2:6, 2:6] = True
    bars = np.zeros((1, 8, 8), bool)
    bars[0, 1, :] = bars[0, 5, :] = True  # two separate bars: two components, one direction
    assert list(connected(np.concatenate([cross, island, bars]))) == [True, False, False]
    diag = np.zeros((1, 4, 4), bool)
    diag[0, 0, 0] = diag[0, 1, 1] = True
    assert list(corner_contacts(np.concatenate([diag, cross[:, :4, :4]]))) == [True, False]


@pytest.mark.parametrize(
    "name",
    ["designs.twoscale.cells", "designs.twoscale.sdf", "designs.twoscale.database",
     "designs.twoscale.sampling", "designs.twoscale.plots"],
)  # fmt: skip
def test_docstring_examples(name):
    result = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0
