"""Helpers shared by the test modules (``from helpers import ...``; tests/conftest.py puts this
folder on sys.path)."""

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from cli.main import main
from torchfem.mesh_tools import hex_to_tetra, hex_to_wedge, quad_to_triangle, to_quadratic

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "docs" / "examples"


def run_example(name, out, *, timeout=600, **env):
    """Run docs/examples/NAME as a script from the repository root at reduced size
    (``TORCHFEM_EXAMPLE_SMALL=1``) with its output folder ``out`` (``TORCHFEM_EXAMPLE_OUT``) and
    the extra environment ``env``; assert that it exits 0 and return the finished process."""
    env = {**os.environ, "TORCHFEM_EXAMPLE_SMALL": "1", "TORCHFEM_EXAMPLE_OUT": str(out), **env}
    proc = subprocess.run(
        [sys.executable, str(EXAMPLES / name)],
        capture_output=True, text=True, env=env, cwd=ROOT, timeout=timeout,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    return proc


def usage_error(capsys, argv):
    """``torchfem ARGV`` ends in a usage error: SystemExit with status 2. Returns stderr."""
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    return capsys.readouterr().err


def as_cell_type(mesh, cell_type: str):
    """A quad or hex ``mesh`` split or raised to ``cell_type`` (quad, quad8, triangle, triangle6,
    hexahedron, tetra, tetra10, wedge, wedge15), on the same corner nodes."""
    builders = {
        "quad": lambda m: m,
        "quad8": to_quadratic,
        "triangle": lambda m: quad_to_triangle(m, 1),
        "triangle6": lambda m: quad_to_triangle(m, 2),
        "hexahedron": lambda m: m,
        "tetra": lambda m: hex_to_tetra(m, 1),
        "tetra10": lambda m: hex_to_tetra(m, 2),
        "wedge": lambda m: hex_to_wedge(m, 1),
        "wedge15": lambda m: hex_to_wedge(m, 2),
    }
    return builders[cell_type](mesh)


def volume_meshes(grid):
    """The 3D ``grid`` as H8, T4, T10, W6 and W15 meshes (the same nodes at the corners)."""
    return {
        "hexahedron": grid,
        "tetra": hex_to_tetra(grid),
        "tetra10": hex_to_tetra(grid, order=2),
        "wedge": hex_to_wedge(grid),
        "wedge15": hex_to_wedge(grid, order=2),
    }


def check_mirrored_x(domain, shape):
    """A design domain mirrored about its vertical mid-line (two copies): the full field of random
    design variables is symmetric, ``design`` inverts ``full``, and (Kosaka & Swan) the gradient
    of f / copies is the mean of the copies' gradients of the full problem. Returns the full
    field, reshaped to the grid's ``shape``."""
    xd = torch.rand(domain.n_vars, dtype=torch.float64)
    x = domain.full(xd).reshape(shape)
    torch.testing.assert_close(x, x.flip(0))
    torch.testing.assert_close(domain.design(domain.full(xd)), xd)
    xg = xd.clone().requires_grad_(True)
    (g_star,) = torch.autograd.grad(domain.compliance(xg) / domain.copies, xg)
    xf = domain.full(xd).clone().requires_grad_(True)
    sol = domain.elasticity.solve(domain.stiffness(xf), forces=domain.forces(xf))
    (g_full,) = torch.autograd.grad(sol.compliance(), xf)
    gf = g_full.reshape(shape)
    mean = (0.5 * (gf + gf.flip(0))).reshape(-1)[domain.representatives]
    torch.testing.assert_close(g_star, mean)
    return x
