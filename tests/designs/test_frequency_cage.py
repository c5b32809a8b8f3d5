"""The cage parameterization of 2D outlines (Musialski et al. 2016, §5.2, §6.1, Table 3)."""

import numpy as np
import pytest
import torch

from designs.frequency import Problem, Settings, build_model, frequency_properties, run
from designs.frequency.bar import ExtrudedBar
from designs.frequency.cage import CageBar, make_cage, mean_value_coordinates
from designs.frequency.outline import fish, rectangle, rectangle_mesh, star, triangulate
from torchfem.errors import TorchFEMError
from torchfem.harmonics import SoftClamp
from torchfem.materials import Isotropic

ALU = Isotropic(69e9, 0.33, 2700.0)
# the fish of Musialski et al. 2016 (Table 3) in 8 mm plate, every mode, outline moved by a cage
FISH = dict(shape="fish", length=0.2, modes="all", param="cage", thickness=0.008)


def test_mean_value_coordinates_partition_and_linear_precision():
    """On a non-convex cage (a star) the weights sum to one and reproduce every interior point
    exactly (Floater 2003: MVC have linear precision), and they are positive on a convex cage."""
    cage = star(1.0, 0.6, 5)
    inner = star(0.9, 0.5, 5) * 0.6
    pts, _ = triangulate(inner, 0.08)
    W = mean_value_coordinates(pts, cage)
    torch.testing.assert_close(W.sum(1), torch.ones(len(pts)), rtol=0, atol=1e-14)
    torch.testing.assert_close(W @ torch.as_tensor(cage), torch.as_tensor(pts), rtol=0, atol=1e-14)
    Wc = mean_value_coordinates(pts, make_cage(inner, 7))
    assert float(Wc.min()) > 0


def test_mean_value_coordinates_gradcheck():
    """The weights are differentiable in the cage (and the points) — float64 gradcheck."""
    cage = torch.tensor(make_cage(fish(1.0, 8), 6)).requires_grad_(True)
    pts = torch.tensor([[0.1, 0.05], [-0.2, 0.0], [0.3, -0.1]], requires_grad=True)
    assert torch.autograd.gradcheck(mean_value_coordinates, (pts, cage))


def test_cage_map_gradcheck_and_rigid_dofs():
    """α → outline points is differentiable (gradcheck); the design space plus the 3 rigid
    motions span all 2n cage dofs (Musialski et al. 2016: 2n − 3 parameters)."""
    pts, tri = triangulate(fish(0.2), 0.03)
    cage = make_cage(fish(0.2), 9)
    bar = CageBar(pts, tri, ALU, cage, thickness=0.008)
    assert bar.n_params == 2 * 9 - 3
    rigid = np.zeros((18, 3))
    rigid[0::2, 0] = 1.0
    rigid[1::2, 1] = 1.0
    rigid[0::2, 2], rigid[1::2, 2] = -cage[:, 1], cage[:, 0]
    full = np.concatenate([bar.dof_map.numpy(), rigid], axis=1)
    assert np.linalg.matrix_rank(full) == 18
    a = (1e-3 * torch.randn(bar.n_params)).requires_grad_(True)
    assert torch.autograd.gradcheck(bar.outline_points, (a,))


def test_affine_cage_motion_gives_the_stretched_bar():
    """Stretching the cage by s in x (a motion inside the design space) turns the bar into the
    rectangle s L × b exactly (MVC reproduce affine maps), so its spectrum equals that of an
    extruded bar meshed at length s L, to round-off."""
    L, b, h, s = 0.2, 0.03, 0.01, 1.1
    pts, tri = rectangle_mesh(L, b, 10, 2)
    cage = make_cage(rectangle(L, b), 10, symmetric=True)
    bar = CageBar(pts, tri, ALU, cage, thickness=h, bound=0.45, symmetric=True)
    c = torch.as_tensor(cage)
    d = torch.zeros_like(c)
    d[:, 0] = (s - 1) * (c[:, 0] - c[0, 0])  # vertex 0's x is the fixed dof
    P = bar.dof_map
    values = torch.linalg.lstsq(P, d.reshape(-1, 1)).solution[:, 0]
    torch.testing.assert_close(P @ values, d.reshape(-1), rtol=0, atol=1e-14)
    alpha = bar.clamp.inverse(values)
    x = bar.outline_points(alpha)
    torch.testing.assert_close(x[:, 0] - x[:, 0].mean(), s * torch.as_tensor(pts[:, 0]))
    ref = ExtrudedBar(
        pts * np.array([s, 1.0]),
        tri,
        ALU,
        h,
        bounds=(0.002, 0.012),
        n_harmonics=3,
        symmetric=True,
    )
    f = bar.modes(alpha, 6).frequencies
    f_ref = ref.modes(torch.zeros(3), 6).frequencies
    torch.testing.assert_close(f, f_ref, rtol=1e-9, atol=0)
    # and the untouched cage is the plain bar: same spectrum as the extruded bar of length L
    f0 = bar.modes(torch.zeros(bar.n_params), 6).frequencies
    ref0 = ExtrudedBar(pts, tri, ALU, h, (0.002, 0.012), n_harmonics=3, symmetric=True)
    torch.testing.assert_close(f0, ref0.modes(torch.zeros(3), 6).frequencies, rtol=1e-9, atol=0)


def test_cage_frequency_gradient_matches_finite_differences():
    p = Problem(**FISH, cage_points=6, mesh_size=0.03, targets=[1200.0, 2800.0])
    props = frequency_properties(p, Settings(extra_modes=2))
    m = props.bar.n_params
    a = (1e-3 * torch.randn(m)).requires_grad_(True)
    phi = props(a)
    J = torch.stack([torch.autograd.grad(phi[i], a, retain_graph=True)[0] for i in range(2)])
    eps = 1e-7
    for j in (0, m // 2, m - 1):
        e = torch.zeros(m)
        e[j] = eps
        fd = (props(a.detach() + e) - props(a.detach() - e)) / (2 * eps)
        scale = float(phi.detach().abs().max())
        torch.testing.assert_close(J[:, j], fd, rtol=1e-5, atol=1e-5 * scale)


def test_fish_cage_tuned_to_three_frequencies():
    """The setting of Musialski et al. 2016, Table 3: a fish-like bar in a 9-point cage (15
    parameters), its first three modes tuned with subspace projection; every target within the
    tolerance (0.1 %), the outline moved while the thickness stayed, and the result directory's
    record holds both cages."""
    p = Problem(**FISH, cage_points=9, mesh_size=0.02, targets=[1200.0, 2900.0, 3300.0])
    s = Settings(extra_modes=3, max_evals=60, progress=False)
    r = run(p, s)
    assert r.optimizer.converged, r.optimizer.reason
    assert np.abs(r.rel_errors).max() <= s.tol
    assert r.model.n_params == 15 and np.allclose(r.thickness, 0.008)
    moved = r.model.outline_points(r.alpha) - torch.as_tensor(r.model.points)
    assert float(moved.norm(dim=1).max()) > 1e-3  # metres
    assert r.model.is_valid(r.alpha)
    record = r.to_result()  # the result directory holds the rest and the tuned cage
    assert record.fields["cage"].shape == record.fields["deformed_cage"].shape == (9, 2)
    np.testing.assert_array_equal(
        record.fields["deformed_cage"], r.model.deformed_cage(r.alpha).detach().numpy()
    )


def test_symmetric_cage_keeps_the_bar_symmetric():
    p = Problem(param="cage", cage_points=10, mesh_size=0.02, targets=[800.0])
    bar = build_model(p)
    assert bar.n_params == 2 * 4 + 2 - 1  # 4 mirrored pairs (x, y), 2 on-axis x, minus x shift
    a = 1e-3 * torch.randn(bar.n_params)
    x = bar.outline_points(a).numpy()
    mirrored = x[bar.mirror] * np.array([1.0, -1.0])
    np.testing.assert_allclose(x, mirrored, atol=1e-15)


def test_cage_errors():
    with pytest.raises(TorchFEMError, match="param"):
        Problem(param="mesh")
    with pytest.raises(TorchFEMError, match="control points"):
        make_cage(fish(0.2), 2)
    pts, tri = triangulate(fish(0.2), 0.03)
    with pytest.raises(TorchFEMError, match="inside"):
        CageBar(pts, tri, ALU, rectangle(0.05, 0.05), thickness=0.008)
    bar = CageBar(pts, tri, ALU, make_cage(fish(0.2), 9), thickness=0.008)
    assert bar.is_valid(torch.zeros(bar.n_params))
    bar.clamp = SoftClamp(-1.0, 1.0)  # a cage allowed to move far enough to fold the bar
    fold = torch.zeros(bar.n_params)
    fold[1] = -0.25  # vertex 1 (upper front) swept 25 cm down, through the bar
    assert not bar.is_valid(fold)
    props = frequency_properties(
        Problem(shape="fish", modes="all", param="cage", targets=[1000.0]), model=bar
    )
    assert torch.isnan(props(fold)).all()  # the optimizer rejects such a step
