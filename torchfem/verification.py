"""Verification problems with published or closed-form references.

Each function builds and solves one classic problem and returns a dict of
``{name: {"value", "reference", "rel_error", ...}}``. The test suite and ``torchfem verify`` run
the same functions, so the numbers in the docs, the CLI and CI are one and the same.
"""

from __future__ import annotations

import torch

from .elasticity import Elasticity
from .errors import TorchFEMError
from .materials import Isotropic
from .mesh import Grid, Mesh


def _entry(value: float, reference: float, **extra) -> dict:
    return {
        "value": value,
        "reference": reference,
        "rel_error": abs(value - reference) / abs(reference),
        **extra,
    }


def cook_mesh(n: int) -> Mesh:
    """Cook's membrane, corners (0,0), (48,44), (48,60), (0,44), as an n × n bilinearly mapped Q4
    mesh (nodes of a unit-square grid mapped through the bilinear map of the four corners)."""
    g = Grid((n, n), cell_size=1.0 / n)
    s, t = g.nodes[:, 0], g.nodes[:, 1]
    x = 48 * s
    y = (1 - s) * (44 * t) + s * (44 + 16 * t)
    return Mesh(torch.stack([x, y], dim=1), g.cells, "quad")


# Fully integrated Q4, vertical displacement at the midpoint (48, 52) of the loaded edge, from
# Pian & Sumihara (1984, IJNME 20, Table 4, "Q4"): meshes of 2, 4, 8, 16 elements per side.
COOK_Q4_PUBLISHED = {2: 11.845, 4: 18.299, 8: 22.079, 16: 23.430}
COOK_REFERENCE = 23.96  # converged value at (48, 52) quoted by the same table


def cook(n: int = 32, backend: str = "auto") -> dict:
    """Cook's membrane: E = 1, ν = 1/3, plane stress, thickness 1, left edge clamped, unit total
    vertical shear as a uniform traction on the right edge (consistent loads), full 2×2
    integration. Reports u_y at (48, 52) and at (48, 60)."""
    mesh = cook_mesh(n)
    model = Elasticity(mesh, Isotropic(E=1.0, nu=1 / 3), plane="stress", backend=backend)
    model.fix(where=lambda x: x[:, 0] < 1e-9)
    right = mesh.select_faces(lambda x: x[:, 0] > 48 - 1e-9)
    model.add_traction(right, [0.0, 1.0 / 16.0])
    u = model.solve().u[0]
    x = mesh.nodes
    mid = int(torch.argmin((x - torch.tensor([48.0, 52.0], dtype=x.dtype)).norm(dim=1)))
    top = int(torch.argmin((x - torch.tensor([48.0, 60.0], dtype=x.dtype)).norm(dim=1)))
    return {
        "cook_uy_48_52": _entry(float(u[mid, 1]), COOK_REFERENCE, mesh=f"{n}x{n} Q4"),
        # No published value at the top corner: reported for codes that measure there.
        "cook_uy_48_60": {
            "value": float(u[top, 1]),
            "reference": None,
            "rel_error": None,
            "mesh": f"{n}x{n} Q4",
        },
    }


def timoshenko_tip_deflection(P, L, E, nu, b, h) -> float:
    """End deflection of a cantilever under an end shear load P: bending + shear
    (PL³/3EI + PL/κGA), with Cowper's shear coefficient κ = 10(1+ν)/(12+11ν) of a rectangle."""
    I = b * h**3 / 12
    G = E / (2 * (1 + nu))
    kappa = 10 * (1 + nu) / (12 + 11 * nu)
    return P * L**3 / (3 * E * I) + P * L / (kappa * G * b * h)


def cantilever(shape=(80, 8, 8), backend: str = "auto") -> dict:
    """H8 cantilever: L = 10 along x, 1 × 1 section, E = 1000, ν = 0.3, clamped at x = 0, total
    downward force 1 as a uniform traction on the end face (consistent nodal loads). Reports the
    mean end-face u_y against Timoshenko's deflection (sign: downward positive)."""
    L, E, nu = 10.0, 1000.0, 0.3
    nx, ny, nz = shape
    grid = Grid(shape, cell_size=(L / nx, 1.0 / ny, 1.0 / nz))
    model = Elasticity(grid, Isotropic(E=E, nu=nu), backend=backend)
    model.fix(where=lambda x: x[:, 0] < 1e-9)
    end = grid.select_faces(lambda x: x[:, 0] > L - 1e-9)
    model.add_traction(end, [0.0, -1.0, 0.0])  # area 1, so total force 1
    u = model.solve().u[0]
    tip = grid.select_nodes(lambda x: x[:, 0] > L - 1e-9)
    value = -float(u[tip, 1].mean())
    ref = timoshenko_tip_deflection(1.0, L, E, nu, 1.0, 1.0)
    return {"cantilever_tip_uy": _entry(value, ref, mesh="x".join(map(str, shape)) + " H8")}


def le1_mesh(n_angle: int, n_radial: int, cell_type: str = "quad") -> Mesh:
    """The NAFEMS LE1 quarter elliptic membrane between the ellipses x²/2² + y² = 1 (inner) and
    x²/3.25² + y²/2.75² = 1 (outer), x, y ≥ 0, as a structured mesh of n_angle × n_radial
    quadrilaterals (or two triangles each for ``"triangle"``/``"triangle6"``).

    A unit-square grid (s, r) maps to x = ((1 − r) (2, 1) + r (3.25, 2.75)) ⊙ (cos t, sin t)
    with t = (1 − s) π/2: straight radial lines between points of equal parameter t on the two
    ellipses. Every node, mid-edge nodes of quadratic cells included, lies on the mapped
    position, so the curved edges of ``"quad8"``/``"triangle6"`` cells follow the ellipses.
    Point D = (2, 0) is the node at s = 1, r = 0.
    """
    from .mesh_tools import quad_to_triangle, to_quadratic

    grid = Grid((n_angle, n_radial), cell_size=(1.0 / n_angle, 1.0 / n_radial))
    builders = {
        "quad": lambda g: g,
        "quad8": to_quadratic,
        "triangle": lambda g: quad_to_triangle(g, order=1),
        "triangle6": lambda g: quad_to_triangle(g, order=2),
    }
    if cell_type not in builders:
        raise TorchFEMError(f"cell_type must be one of {sorted(builders)}, got {cell_type!r}")
    square = builders[cell_type](Mesh(grid.nodes, grid.cells, "quad", validate=False))
    s, r = square.nodes[:, 0], square.nodes[:, 1]
    t = (1 - s) * torch.pi / 2
    a, b = 2 + 1.25 * r, 1 + 1.75 * r
    x = torch.stack([a * torch.cos(t), b * torch.sin(t)], dim=1)
    x[s == 1, 1] = 0.0  # exactly on the symmetry lines
    x[s == 0, 0] = 0.0
    return Mesh(x, square.cells, square.cell_type)


# NAFEMS LE1 (Davies, Fenner & Lewis, NAFEMS benchmark tests for linear elastic analysis,
# 1990): the tangential stress σ_yy at D = (2, 0).
LE1_REFERENCE = 92.7


def le1(n_angle=24, n_radial=16, cell_type="quad", methods=("average", "extrapolate", "spr")):
    """NAFEMS LE1 elliptic membrane: plane stress, E = 210 000 MPa, ν = 0.3, thickness 0.1 mm,
    a uniform outward pressure of 10 MPa on the outer ellipse, u_x = 0 on x = 0 and u_y = 0 on
    y = 0. Reports σ_yy (MPa) at D = (2, 0) for each nodal stress ``method`` against 92.7."""
    mesh = le1_mesh(n_angle, n_radial, cell_type)
    model = Elasticity(mesh, Isotropic(E=210e3, nu=0.3), thickness=0.1, plane="stress")
    model.fix(where=lambda x: x[:, 0] < 1e-9, dofs="x")
    model.fix(where=lambda x: x[:, 1] < 1e-9, dofs="y")
    x = mesh.nodes
    outer = mesh.select_faces(lambda x: (x[:, 0] / 3.25) ** 2 + (x[:, 1] / 2.75) ** 2 > 1 - 1e-9)
    model.add_pressure(outer, -10.0)  # negative: pulls the edge outward
    sol = model.solve()
    d = int(torch.argmin((x - torch.tensor([2.0, 0.0], dtype=x.dtype)).norm(dim=1)))
    label = f"{n_angle}x{n_radial} {cell_type}"
    return {
        f"le1_syy_D_{method}": _entry(
            float(sol.stress("nodes", method=method)[0, d, 1]), LE1_REFERENCE, mesh=label
        )
        for method in methods
    }


def run_all() -> dict:
    """Every verification problem, keyed by problem name."""
    out = {"cook": cook(), "cantilever": cantilever(), "le1": le1(48, 32)}
    try:
        from .modal import verification_frequencies
    except ImportError:
        return out
    out["frequencies"] = verification_frequencies()
    return out
