"""The package surface: the version from the distribution's metadata, what torchfem.optim
exports, and the docstring examples of the physics modules (run as doctests)."""

import doctest
import importlib
import importlib.metadata
import tomllib
from pathlib import Path

import pytest

import torchfem

ROOT = Path(__file__).resolve().parents[2]


def test_version_comes_from_the_metadata_or_pyproject(monkeypatch):
    assert torchfem.__version__ == importlib.metadata.version("torchfem-design")

    def missing(name):
        raise importlib.metadata.PackageNotFoundError(name)

    monkeypatch.setattr(importlib.metadata, "version", missing)  # a source tree, not installed
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert torchfem._version() == pyproject["project"]["version"]


def test_optim_exports_what_users_call():
    import torchfem.optim as optim

    assert sorted(optim.__all__) == ["GCMMA", "MMA", "OC", "SubspaceResult", "minimize_properties"]
    for name in ("subsolv", "kkt_residual", "dual_subsolv", "oc_update", "least_norm_basis"):
        assert not hasattr(optim, name)
    # the building blocks stay importable from their modules
    from torchfem.optim.mma import kkt_residual  # noqa: F401
    from torchfem.optim.oc import oc_update  # noqa: F401
    from torchfem.optim.subproblem import dual_subsolv, primal_dual_subsolv, subsolv  # noqa: F401
    from torchfem.optim.subspace import diagonal_dominance, least_norm_basis  # noqa: F401


@pytest.mark.parametrize(
    "module",
    [
        "torchfem.assembly",
        "torchfem.domain_stiffness",
        "torchfem.elasticity",
        "torchfem.filters",
        "torchfem.interpolation",
        "torchfem.mesh",
        "torchfem.mesh_tools",
        "torchfem.optim.mma",
        "torchfem.optim.oc",
        "torchfem.optim.subspace",
        "torchfem.quantities",
        "torchfem.stress",
    ],
)
def test_docstring_examples(module):
    result = doctest.testmod(importlib.import_module(module), optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0
    assert result.failed == 0
