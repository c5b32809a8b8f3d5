"""Reading result directories (docs/results.md, format version 1)."""

import json

import numpy as np
import pytest
from fab_fields import l_shape
from fab_resultdirs import write_result

from fabrication import read_result
from torchfem.errors import TorchFEMError


def test_reads_arrays_and_metadata(tmp_path):
    anchors = np.zeros((40, 40), bool)
    anchors[0, :] = True
    write_result(tmp_path / "r", l_shape(), anchors, cell_size=[0.5, 0.5], length_unit="mm")
    r = read_result(tmp_path / "r")
    assert r.dim == 2 and r.grid_shape == (40, 40)
    np.testing.assert_array_equal(r.density, l_shape())
    np.testing.assert_array_equal(r.anchors, anchors)
    assert r.length_unit == "mm" and r.design == "synthetic"
    np.testing.assert_allclose(r.cell_size, [0.5, 0.5])
    assert r.passive_solid is None and r.nodes is None


def test_missing_anchors_mean_none(tmp_path):
    d = tmp_path / "r"
    write_result(d, l_shape())
    with np.load(d / "result.npz") as z:
        arrays = {k: z[k] for k in z.files if k != "anchors"}
    np.savez(d / "result.npz", **arrays)
    assert not read_result(d).anchors.any()


def _corrupt(d, kind):
    if kind == "no dir":
        return d / "nope"
    if kind == "no json":
        (d / "result.json").unlink()
    elif kind == "no npz":
        (d / "result.npz").unlink()
    elif kind == "bad json":
        (d / "result.json").write_text("{not json")
    elif kind == "bad npz":
        (d / "result.npz").write_bytes(b"PK\x03\x04garbage")
    elif kind == "version":
        meta = json.loads((d / "result.json").read_text())
        meta["format_version"] = 99
        (d / "result.json").write_text(json.dumps(meta))
    elif kind in ("shape", "range", "no density"):
        with np.load(d / "result.npz") as z:
            arrays = {k: z[k] for k in z.files}
        if kind == "shape":
            arrays["grid_shape"] = np.array([10, 10])
        elif kind == "range":
            arrays["density"] = arrays["density"] * 2
        else:
            del arrays["density"]
        np.savez(d / "result.npz", **arrays)
    return d


@pytest.mark.parametrize(
    "kind, match",
    [
        ("no dir", "does not exist"),
        ("no json", "result.json is missing"),
        ("no npz", "result.npz is missing"),
        ("bad json", "corrupt"),
        ("bad npz", "corrupt"),
        ("version", "format_version 99"),
        ("shape", "grid_shape"),
        ("range", r"\[0, 1\]"),
        ("no density", "'density' is missing"),
    ],
)
def test_bad_result_directories(tmp_path, kind, match):
    d = write_result(tmp_path / "r", l_shape())
    with pytest.raises(TorchFEMError, match=match):
        read_result(_corrupt(d, kind))


def test_round_trip_with_the_designs_writer(tmp_path):
    """The seam: what designs.result.write_result writes, fabrication.read_result reads
    unchanged."""
    designs = pytest.importorskip("designs.result")
    anchors = np.zeros((40, 40), bool)
    anchors[:, 0] = True
    res = designs.Result(
        design="compliance",
        density=l_shape() * 0.9,
        cell_size=(0.5, 0.5),
        origin=(1.0, 2.0),
        problem={"name": "L"},
        settings={},
        summary={"compliance": 1.0},
        history={},
        timings={"total_s": 0.1},
        anchors=anchors,
        passive_solid=anchors,
        length_unit="mm",
    )
    designs.write_result(tmp_path / "r", res)
    r = read_result(tmp_path / "r")
    np.testing.assert_array_equal(r.density, res.density)
    np.testing.assert_array_equal(r.anchors, anchors)
    np.testing.assert_array_equal(r.passive_solid, anchors)
    np.testing.assert_allclose(r.origin, [1.0, 2.0])
    assert r.length_unit == "mm" and r.design == "compliance"
    assert r.metadata["summary"]["compliance"] == 1.0


def test_atomic_writes_get_plain_file_permissions(tmp_path):
    """write_atomic goes through mkstemp (mode 0600); the result must be as readable as a file
    opened normally, so other users and web servers can read results and docs images."""
    import os

    from designs.result import write_atomic

    old = os.umask(0o022)
    try:
        path = write_atomic(tmp_path / "a.bin", b"x")
    finally:
        os.umask(old)
    assert os.stat(path).st_mode & 0o777 == 0o644
