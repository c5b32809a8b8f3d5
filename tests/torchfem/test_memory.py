"""The memory estimate: held against measured peaks (a subprocess per solve), PARDISO's own
factor size, and the machine's free memory."""

import json
import subprocess
import sys
import textwrap

import pytest

from torchfem import TorchFEMError
from torchfem.linalg import available_backends, estimate_memory, memory
from torchfem.linalg.memory import MemoryEstimate, available_memory, format_bytes

PROBE = textwrap.dedent(
    """
    import json, resource, sys
    import torch
    torch.set_default_dtype(torch.float64)
    from torchfem import Elasticity, Grid, Isotropic

    def peak():
        # VmHWM: this process's own high-water mark. ru_maxrss would also carry the parent's
        # (a large pytest process) across fork and exec.
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) * 1024
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024

    shape = tuple(json.loads(sys.argv[1]))
    base = peak()
    grid = Grid(shape)
    model = Elasticity(grid, Isotropic(1.0, 0.3))
    model.scale_map = "always"  # as design loops run it
    model.fix(where=lambda x: x[:, 0] < 1e-9)
    end = [shape[0], 0] + [0] * (len(shape) - 2)
    model.add_force(box=(end, [shape[0], 0] + list(shape[2:])), force=[0.0, -1.0, 0.0][: grid.dim])
    x = torch.full((grid.n_cells,), 0.3, requires_grad=True)
    sol = model.solve(1e-9 + x**3)
    sol.compliance().backward()
    print(json.dumps({"peak": peak() - base, "backend": sol.diagnostics.backend}))
    """
)


def measured_peak(shape):
    """Peak resident memory of one solve + gradient above the interpreter's, in a fresh
    process (the high-water mark VmHWM), and the backend auto chose."""
    out = subprocess.run(
        [sys.executable, "-c", PROBE, json.dumps(list(shape))],
        capture_output=True,
        text=True,
        check=True,
        timeout=600,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("shape", [(200, 100), (30, 15, 15)], ids=["2d-pardiso", "3d-multigrid"])
def test_estimate_is_within_a_factor_1_5_of_the_measured_peak(shape):
    run = measured_peak(shape)
    est = estimate_memory(shape)
    assert est.backend == run["backend"]
    assert run["peak"] / 1.5 <= est.total <= 1.5 * run["peak"], (format_bytes(run["peak"]), est)


@pytest.mark.parametrize("cells, tolerance", [((200, 100), 0.3), ((20, 10, 10), 0.2)])
def test_nested_dissection_fill_against_pardisos_factor(cells, tolerance):
    """nnz(L) of the calibrated nested-dissection count against PARDISO's own report."""
    if "pardiso" not in available_backends():
        pytest.skip("PARDISO does not load here")
    from torchfem import Elasticity, Grid
    from torchfem.linalg import PardisoCholesky

    model = Elasticity(Grid(cells)).fix(where=lambda x: x[:, 0] < 1e-9)
    chol = PardisoCholesky.from_pattern(model.assembler.pattern)
    chol._iparm[17] = -1  # iparm(18) < 0: report the factor's nonzeros after the analysis
    chol.analyse()
    dim = len(cells)
    nodes = (cells[0],) + tuple(c + 1 for c in cells[1:])  # the clamped face is not solved
    ideal = dim * dim * memory._nested_dissection_fill(nodes, (0,) * dim, (0,) * dim)
    estimate = memory.PARDISO_FILL[dim] * ideal
    assert abs(estimate / int(chol._iparm[17]) - 1) < tolerance


def test_a_problem_far_beyond_the_machine_is_flagged():
    """The CLI's 200000 × 100000 grid: 4e10 unknowns, tens of terabytes; refused by fits()."""
    est = estimate_memory((200_000, 100_000))
    assert est.backend in ("pardiso", "splu") and est.n_dofs == 200_001 * 100_001 * 2
    assert est.total > 50 * 2**40 and est.factor > est.pattern / 10
    assert not est.fits(1024 * 2**30) and not est.fits()
    assert "TiB" in str(est) and est.total == sum(est.breakdown.values())
    big3d = estimate_memory((1000, 500, 500))
    assert big3d.backend == "multigrid" and not big3d.fits(64 * 2**30)


def test_auto_resolves_as_the_solver_does():
    assert estimate_memory((20, 10, 10)).backend in ("pardiso", "splu")  # 7.6k dofs: direct
    assert estimate_memory((30, 15, 15)).backend == "multigrid"  # above 20k 3D dofs
    assert estimate_memory((30, 15, 15), device="cuda").backend == "multigrid"
    assert estimate_memory((400, 200), device="cuda").backend == "multigrid"


def test_parts_grow_with_the_problem():
    small, large = estimate_memory((100, 50)), estimate_memory((400, 200))
    assert all(large.breakdown[k] >= small.breakdown[k] for k in small.breakdown)
    one, three = estimate_memory((40, 20, 20)), estimate_memory((40, 20, 20), n_cases=3)
    assert three.vectors == pytest.approx(3 * one.vectors) and three.multigrid == one.multigrid
    direct = estimate_memory((40, 20, 20), backend="pardiso")
    assert direct.factor > 0 and direct.pattern > 0 and direct.multigrid == 0
    assert one.factor == 0 and one.pattern == 0 and one.multigrid > 0
    assert estimate_memory((30, 15, 15), backend="splu").factor > direct.factor / 4
    assert estimate_memory((30, 15, 15), dofs_per_node=1).n_dofs == 31 * 16 * 16


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(shape=(10,)), "2 or 3 cell counts"),
        (dict(shape=(10, 0)), "positive integers"),
        (dict(shape=(10, 2.5)), "positive integers"),
        (dict(shape=(10, 5), dim=3), "does not match"),
        (dict(shape=(10, 5), backend="mumps"), "unknown solver backend 'mumps'"),
        (dict(shape=(10, 5), n_cases=0), "n_cases"),
    ],
)
def test_bad_arguments(kwargs, match):
    with pytest.raises(TorchFEMError, match=match):
        estimate_memory(**kwargs)


def test_available_memory_sources(monkeypatch):
    free = available_memory()
    assert free is None or 0 < free < 2**50
    monkeypatch.setattr(memory, "_meminfo_available", lambda: None)
    monkeypatch.setattr(memory, "_cgroup_headroom", lambda: None)
    via_sysconf = available_memory()  # os.sysconf's free physical pages
    assert via_sysconf is None or via_sysconf > 0
    monkeypatch.setattr(memory, "_cgroup_headroom", lambda: 123 * 2**20)
    assert (
        available_memory() == 123 * 2**20 if via_sysconf is None else min(via_sysconf, 123 * 2**20)
    )
    est = MemoryEstimate(2**30, "splu", 10, 0, 0, 0, 0, 0, 2**30)
    assert not est.fits() and est.fits(2**31)


def test_format_bytes():
    assert format_bytes(512) == "512 B"
    assert format_bytes(1536) == "1.5 KiB"
    assert format_bytes(3 * 2**40) == "3.0 TiB"
