"""One SIMP-style forward + backward, ours against PyPI's ``torch-fem``, on the same 3D cantilever.

Both packages import as ``torchfem``, so each side runs in its own virtual environment: run this
script with the peer's interpreter (``.bench/venv``, made by ``make bench-peer``); it times the
peer in-process and ours in a subprocess with the project's ``.venv``, alternating the two so a
shared machine's load falls on both alike, and prints one table row per grid with the ratio.

The step timed on both sides: per-cell Young's modulus E_e = E_min + ρ_e^p (E0 − E_min) from a
density tensor ρ (uniform ``volfrac``, as a SIMP run's first iteration), assembly, the solve,
compliance c = fᵀu and dc/dρ by autograd. Mesh, supports and loads are built once, outside the
timing (our side: the model and its pattern; the peer: its model, which builds its own).

The cantilever: the face x = 0 clamped, a downward unit force on every node of the free end's
bottom edge (x = nelx, y = 0), E0 = 1, E_min = 1e-9, ν = 0.3, p = 3 (top3d's setup).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
OURS = """
import json, sys, time, torch
torch.set_default_dtype(torch.float64)
torch.set_num_threads({threads})
sys.path.insert(0, {root!r})
from torchfem import Elasticity, Grid, Isotropic
nelx, nely, nelz = {shape}
grid = Grid((nelx, nely, nelz))
model = Elasticity(grid, Isotropic(1.0, 0.3))
model.fix(where=lambda x: x[:, 0] < 1e-9)
model.add_force(box=([nelx, 0, 0], [nelx, 0, nelz]), force=[0.0, -1.0, 0.0])
def step():
    rho = torch.full((grid.n_cells,), {volfrac}, requires_grad=True)
    E = 1e-9 + rho**3 * (1.0 - 1e-9)
    c = model.solve(E).compliance()
    c.backward()
    return float(c), rho.grad
step()  # warm-up: the pattern/constraint checks and caches, as after a SIMP run's first step
t = time.perf_counter(); c, g = step(); dt = time.perf_counter() - t
print(json.dumps({{"time": dt, "compliance": c, "grad_sum": float(g.sum()), "dofs": grid.n_dofs}}))
"""


def ours(shape, volfrac, threads):
    code = OURS.format(shape=tuple(shape), volfrac=volfrac, threads=threads, root=str(ROOT))
    py = os.environ.get("TORCHFEM_PYTHON", str(ROOT / ".venv" / "bin" / "python"))
    out = subprocess.run([py, "-c", code], capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def peer_model(shape):
    import torch

    from torchfem import Solid
    from torchfem.materials import IsotropicElasticity3D
    from torchfem.mesh import cube_hexa

    nelx, nely, nelz = shape
    nodes, elements = cube_hexa(nelx + 1, nely + 1, nelz + 1, nelx, nely, nelz)
    model = Solid(nodes, elements, IsotropicElasticity3D(1.0, 0.3))
    x = nodes
    model.constraints[x[:, 0] < 1e-9, :] = True
    tip = (x[:, 0] > nelx - 1e-9) & (x[:, 1] < 1e-9)
    model.forces[tip, 1] = -1.0
    return model, torch


def peer_step(model, torch, volfrac):
    from torchfem.materials import IsotropicElasticity3D

    rho = torch.full((model.n_elem,), volfrac, requires_grad=True)
    E = 1e-9 + rho**3 * (1.0 - 1e-9)
    model.material = IsotropicElasticity3D(E, 0.3 * torch.ones_like(E))
    model.material.is_vectorized = True
    model.K = torch.empty(0)
    u, f, *_ = model.solve(differentiable_parameters=rho)
    c = (model.forces * u).sum()
    c.backward()
    return float(c), rho.grad


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--shapes", nargs="+", default=["40x20x20", "60x30x30"], help="grids nelx x nely x nelz"
    )
    ap.add_argument("--volfrac", type=float, default=0.3)
    ap.add_argument("--repeat", type=int, default=2, help="alternating runs per side (min taken)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--json", action="store_true", help="one JSON object on stdout")
    args = ap.parse_args(argv)
    import torch

    torch.set_default_dtype(torch.float64)
    torch.set_num_threads(args.threads)
    import importlib.metadata as md

    rows = []
    for text in args.shapes:
        shape = tuple(int(v) for v in text.split("x"))
        model, _ = peer_model(shape)
        peer_step(model, torch, args.volfrac)  # warm-up (its caches, like ours)
        t_ours, t_peer = [], []
        for _ in range(args.repeat):
            o = ours(shape, args.volfrac, args.threads)
            t_ours.append(o["time"])
            t = time.perf_counter()
            c_peer, g_peer = peer_step(model, torch, args.volfrac)
            t_peer.append(time.perf_counter() - t)
        rows.append(
            {
                "grid": text,
                "cells": shape[0] * shape[1] * shape[2],
                "dofs": o["dofs"],
                "ours_s": min(t_ours),
                "peer_s": min(t_peer),
                "ratio": min(t_peer) / min(t_ours),
                "compliance_ours": o["compliance"],
                "compliance_peer": c_peer,
                "grad_sum_ours": o["grad_sum"],
                "grad_sum_peer": float(g_peer.sum()),
            }
        )
        if not args.json:
            r = rows[-1]
            print(
                f"{text:>10} {r['cells']:>8} cells {r['dofs']:>8} dofs  ours {r['ours_s']:7.2f} s"
                f"  torch-fem {r['peer_s']:7.2f} s  ratio {r['ratio']:5.1f}x  "
                f"compliance {r['compliance_ours']:.6g} vs {r['compliance_peer']:.6g}",
                flush=True,
            )
    if args.json:
        print(json.dumps({"torch_fem_version": md.version("torch-fem"), "rows": rows}))


if __name__ == "__main__":
    sys.exit(main())
