"""Backend availability is decided by loading the backend's library, once."""

import importlib.util

import pytest

from torchfem import Elasticity, Grid, Isotropic, TorchFEMError
from torchfem.linalg import available_backends, backends, factorize


@pytest.fixture
def broken_mkl(monkeypatch):
    """PARDISO's library 'installed' but failing to load, as with a pypardiso whose MKL is
    missing or of the wrong architecture; counts the load attempts."""
    calls = []

    def fail():
        calls.append(1)
        raise OSError("libmkl_rt.so.2: cannot open shared object file")

    monkeypatch.setitem(backends._REQUIRES, "pardiso", fail)
    backends._load_error.cache_clear()
    yield calls
    backends._load_error.cache_clear()  # monkeypatch restores the loader; forget the failure


def model2d():
    model = Elasticity(Grid((6, 3)), Isotropic(1.0, 0.3)).fix(where=lambda x: x[:, 0] < 1e-9)
    return model.add_force(box=([6, 0], [6, 0]), force=[0.0, -1.0])


def test_a_backend_whose_library_does_not_load_is_not_available(broken_mkl):
    assert "pardiso" not in available_backends()
    assert "splu" in available_backends()
    assert backends.default_backend(10_000, dim=2, device="cpu") == "splu"
    sol = model2d().solve()  # auto falls back to SuperLU instead of failing to load MKL
    assert sol.diagnostics.backend == "splu"
    available_backends()
    assert len(broken_mkl) == 1  # loaded once per process, then cached


def test_asking_for_it_by_name_names_the_missing_piece(broken_mkl):
    model = model2d()
    with pytest.raises(TorchFEMError, match=r"'pardiso' is not available: .*cannot open shared"):
        model.solve(backend="pardiso")
    asm = model.assembler
    values = asm.values(model.element_stiffness())
    with pytest.raises(TorchFEMError, match="pip install pypardiso"):
        factorize(asm.pattern, values, "pardiso")


def test_unknown_backend_lists_the_choices():
    with pytest.raises(TorchFEMError, match=r"unknown solver backend 'mumps'; choose 'auto' or"):
        model2d().solve(backend="mumps")


def test_a_missing_module_is_reported_with_its_install_hint(monkeypatch):
    monkeypatch.setitem(backends._REQUIRES, "amg", "pyamg_not_installed_here")
    backends._load_error.cache_clear()
    try:
        assert "amg" not in available_backends()
        with pytest.raises(TorchFEMError, match=r"'pyamg_not_installed_here' does not load.*pip"):
            backends.check_backend("amg")
        assert backends.default_backend(10**6, dim=3, device="cpu") != "amg"
    finally:
        monkeypatch.undo()
        backends._load_error.cache_clear()


@pytest.mark.parametrize("backend, package", [("pardiso", "pypardiso"), ("amg", "pyamg")])
def test_an_installed_solver_package_loads(backend, package):
    """Where the ``solvers`` extra is installed its backends must load: a broken install would
    otherwise pass unnoticed, ``auto`` quietly falling back to SuperLU."""
    if importlib.util.find_spec(package) is None:
        pytest.skip(f"{package} is not installed")
    assert backend in available_backends(), backends._load_error(backend)


def test_the_mkl_loader_names_the_library_it_could_not_open(monkeypatch, tmp_path):
    """A PYPARDISO_MKL_RT pointing at a missing file: PARDISO does not load, and both the
    availability check and a by-name request say which path failed."""
    from torchfem.linalg import pardiso

    monkeypatch.setenv("PYPARDISO_MKL_RT", str(tmp_path / "libmkl_rt.so.2"))
    monkeypatch.setattr(pardiso, "_LIB", None)
    backends._load_error.cache_clear()
    try:
        with pytest.raises(TorchFEMError, match=r"MKL PARDISO does not load \(.*libmkl_rt.so.2"):
            pardiso._mkl()
        assert "pardiso" not in available_backends()
        with pytest.raises(TorchFEMError, match="'pardiso' is not available: .*PYPARDISO_MKL_RT"):
            backends.check_backend("pardiso")
    finally:
        monkeypatch.undo()
        backends._load_error.cache_clear()
