"""Verification problems with published or closed-form references.

Each function builds and solves one classic problem and returns a dict of
``{name: {"value", "reference", "rel_error", ...}}``. The test suite and ``torchfem verify`` run
the same functions, so the numbers in the docs, the CLI and CI are one and the same.
"""

from __future__ import annotations

import torch

from .elasticity import Elasticity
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


def run_all() -> dict:
    """Every verification problem, keyed by problem name."""
    out = {"cook": cook(), "cantilever": cantilever()}
    try:
        from .modal import verification_frequencies
    except ImportError:
        return out
    out["frequencies"] = verification_frequencies()
    return out
