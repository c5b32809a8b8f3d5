"""The paper's two experiments as built-in set-ups, on the procedural parts of
:mod:`designs.shapeedit.shapes` (the paper's meshes are not published).

* ``opener``: the handle's end face clamped, the bottle cap's push (60 N, −z) on the far half of
  the ring's hole; cuts across the neck's two ends (plane domains: handle, neck, head and two
  blends). The neck and its fillets carry the peak (paper: 89.95 MPa → 55 MPa).
* ``bird``: the base plate's bottom clamped, a 5 N push (+x) on the upper part of one leg;
  a skeleton of four bones (base, two legs, body) with the joints blending (paper: 164.86 MPa
  → 55 MPa). Both are smaller than the paper's parts, so that tests run in seconds.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from torchfem import Elasticity
from torchfem.errors import TorchFEMError

from .domains import Domains
from .editor import PLA

__all__ = ["BUILTINS", "Setup", "builtin"]

BUILTINS = ("opener", "bird")
_TOL = 2e-4  # m: node selection tolerance, above fTetWild's envelope (1e-3 of the diagonal)


@dataclass(frozen=True, eq=False)
class Setup:
    """A ready shape-edit problem: the model (mesh, material, supports, loads), its domains and
    the part it was meshed from."""

    name: str
    model: Elasticity
    domains: Domains
    part: object


def builtin(name: str, *, edge_length: float | None = None, material=PLA) -> Setup:
    """The built-in set-up ``name`` (``"opener"``, ``"bird"``) meshed with ``edge_length``
    (metres; defaults: 2.5 mm for the opener, 0.9 mm for the bird) and ``material``
    (PLA by default)."""
    from torchfem.tetmesh import tetrahedralize

    from . import shapes

    if name not in BUILTINS:
        raise TorchFEMError(f"unknown built-in {name!r}; choose one of {', '.join(BUILTINS)}")
    if name == "opener":
        part = shapes.opener()
        h = 0.0025 if edge_length is None else edge_length
        mesh = tetrahedralize(part.surface.vertices, part.surface.faces, edge_length=h)
        return _opener(mesh, part, material)
    part = shapes.bird(
        body_size=(0.016, 0.01, 0.01),
        head_radius=0.003,
        leg_radius=0.0009,
        leg_length=0.014,
        leg_spacing=0.006,
        base_size=(0.016, 0.014, 0.002),
    )
    h = 0.0009 if edge_length is None else edge_length
    mesh = tetrahedralize(part.surface.vertices, part.surface.faces, edge_length=h)
    return _bird(mesh, part, material)


def _opener(mesh, part, material) -> Setup:
    f = part.features
    cx, cy, _ = f["ring_centre"]
    r_in = f["ring_inner_radius"]
    # fTetWild places boundary nodes within its envelope (~0.1 mm here) of the surface
    model = Elasticity(mesh, material).fix(where=lambda x: x[:, 0] < _TOL)

    def hole(x):
        rho = ((x[:, 0] - cx) ** 2 + (x[:, 1] - cy) ** 2).sqrt()
        return (rho < r_in + _TOL) & (x[:, 0] > cx)

    model.add_force(where=hole, force=[0.0, 0.0, -60.0], total=True)
    cuts = [([f["x_handle_neck"], 0, 0], [1, 0, 0]), ([f["x_neck_head"], 0, 0], [1, 0, 0])]
    domains = Domains.from_planes(
        mesh, cuts, blend=2.5 * f["fillet"], names=("handle", "blend0", "neck", "blend1", "head")
    )
    return Setup("opener", model, domains, part)


def _bird(mesh, part, material) -> Setup:
    f = part.features
    (leg0, leg1) = f["leg_axes"]
    base_top = f["base_top"]
    bx, by, _ = f["base_size"]
    cx, cy, cz = f["body_centre"]
    ax = f["body_radii"][0]
    model = Elasticity(mesh, material).fix(where=lambda x: x[:, 2] < _TOL)
    (x0, y0, z0), (_, _, z1) = leg0
    r = f["leg_radius"]
    top = z0 + 0.75 * (z1 - z0), z0 + 0.95 * (z1 - z0)

    def upper_leg(x):
        near = ((x[:, 0] - x0) ** 2 + (x[:, 1] - y0) ** 2).sqrt() < r * 1.05
        return near & (x[:, 2] > top[0]) & (x[:, 2] < top[1])

    model.add_force(where=upper_leg, force=[5.0, 0.0, 0.0], total=True)
    bones = [
        ((-bx / 2 * 0.8, 0.0, base_top / 2), (bx / 2 * 0.8, 0.0, base_top / 2)),
        (tuple(leg0[0]), tuple(leg0[1])),
        (tuple(leg1[0]), tuple(leg1[1])),
        ((cx - 0.7 * ax, cy, cz), (cx + 0.7 * ax, cy, cz)),
    ]
    domains = Domains.from_skeleton(mesh, torch.tensor(bones).numpy(), threshold=0.9)
    names = ("base", "leg0", "leg1", "body") + tuple(
        f"joint{i}" for i in range(domains.n_domains - 4)
    )
    domains = Domains(domains.labels, domains.kinds, names, domains.origins, domains.axes)
    return Setup("bird", model, domains, part)
