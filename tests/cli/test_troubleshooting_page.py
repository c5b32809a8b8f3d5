"""docs/troubleshooting.md quotes real messages: each example on the page is what the code says.

Every case makes the error (or warning) for real and checks that its message is on the page, so
the page cannot drift from the code.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import pytest
import torch

PAGE = (Path(__file__).resolve().parents[2] / "docs" / "troubleshooting.md").read_text()


def _under_constrained():
    from torchfem import Elasticity, Grid, Isotropic

    m = Elasticity(Grid((4, 2)), Isotropic())
    m.fix(box=([0, 0], [0, 0]))
    m.add_force(box=([4, 0], [4, 0]), force=[0, -1])
    m.solve()


def _pcg_short():
    from torchfem import Elasticity, Grid, Isotropic

    m = Elasticity(Grid((40, 20)), Isotropic(), backend="pcg")
    m.fix(where=lambda x: x[:, 0] == 0)
    m.add_force(box=([40, 0], [40, 0]), force=[0, -1])
    m.solver_options = {"max_iter": 2}
    m.solve()


def _square_pair():
    from torchfem import Elasticity, Grid, Isotropic, Modal

    grid = Grid((4, 4, 4))
    m = Elasticity(grid, Isotropic(E=1.0, nu=0.3, density=1.0))
    m.fix(where=lambda x: x[:, 2] == 0)
    x = torch.ones(grid.n_cells, requires_grad=True)
    return Modal(m).modes(2, x, x)


def _memory():
    from designs.resources import check_memory

    check_memory((200_000, 100_000), limit=int(22.4 * 2**30))


def _config(**change):
    from designs.compliance import mbb

    mbb(20, 10, **change)


def _resume():
    from designs.checkpoint import Checkpoints

    Checkpoints(Path("out/mbb"), resume=True).load()


CASES = {
    "validation": (lambda: _config(volfrac="half"), "volfrac = 'half': Input should be a valid"),
    "rule": (lambda: _config(vmin=0.1), "OC handles one volume bound: use optimizer 'mma' or"),
    "under-constrained": (_under_constrained, "structure is under-constrained: 1 rigid-body"),
    "convergence": (_pcg_short, "pcg did not converge: true relative residual 8.26e-01 after 2"),
    "cluster": (lambda: _square_pair().eigenvalues[0].backward(), "the gradient reaches the"),
    "memory": (_memory, "a 200000 x 100000 grid needs about 182.1 TiB with the pardiso solver"),
    "resume": (_resume, "no checkpoint to resume in 'out/mbb' (checkpoint.pt is missing)"),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_error_messages_on_the_page_are_real(name, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    make, quoted = CASES[name]
    with pytest.raises(ValueError) as exc:
        make()
    assert quoted in str(exc.value), str(exc.value)
    assert quoted in PAGE, f"the page no longer quotes {quoted!r}"
    assert str(exc.value)[:60] in PAGE  # the message as the page shows it


def test_warnings_on_the_page_are_real():
    from torchfem import Elasticity, Grid, Isotropic, Modal
    from torchfem.interpolation import simp
    from torchfem.linalg import ClusterCutWarning
    from torchfem.modal import LocalModeWarning

    grid = Grid((4, 4, 4))
    m = Elasticity(grid, Isotropic(E=1.0, nu=0.3, density=1.0))
    m.fix(where=lambda x: x[:, 2] == 0)
    x = torch.ones(grid.n_cells)
    with pytest.warns(ClusterCutWarning) as cut:
        Modal(m).modes(1, x, x)
    grid = Grid((30, 10))
    m = Elasticity(grid, Isotropic(E=1.0, nu=0.3, density=1.0))
    m.fix(where=lambda p: p[:, 0] == 0)
    c = grid.centroids()
    x = torch.full((grid.n_cells,), 1e-3)
    x[(c[:, 1] > 3) & (c[:, 1] < 7)] = 1.0
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        Modal(m).modes(3, simp(x), x)
    local = [w for w in seen if issubclass(w.category, LocalModeWarning)]
    assert local, [str(w.message) for w in seen]
    for message in (str(cut[0].message), str(local[0].message)):
        assert message[:120] in PAGE, message
