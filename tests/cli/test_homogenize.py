"""``torchfem homogenize``: JSON output for .npy and .png cells (the laminate's closed form),
and one-line errors for files a user gets wrong."""

import json

import numpy as np
import pytest
from helpers import usage_error
from PIL import Image

from cli.main import main


def _json(capsys, argv):
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert len(out.splitlines()) == 1
    return json.loads(out)


def test_npy_laminate_json(tmp_path, capsys):
    x = np.zeros((8, 4))
    x[:4] = 1.0  # layers normal to x, half solid
    np.save(tmp_path / "cell.npy", x)
    r = _json(capsys, ["homogenize", str(tmp_path / "cell.npy"), "--nu", "0", "--void-E", "0.1",
                       "--json"])  # fmt: skip
    assert sorted(r) == ["C", "seconds", "shape", "symmetry", "volume_fraction"]
    C = np.array(r["C"])
    # ν = 0: Reuss mean across the layers, Voigt mean along them, Reuss mean of the shear moduli
    np.testing.assert_allclose(np.diag(C), [2 / (1 + 10), 0.55, 1 / (1 + 10)], rtol=1e-10)
    assert r["volume_fraction"] == 0.5
    assert r["symmetry"]["class"] == "orthotropic"
    assert r["symmetry"]["orthotropic"]["Ey"] == pytest.approx(0.55, rel=1e-10)


def test_png_dark_is_solid_and_3d_npy(tmp_path, capsys):
    img = np.full((6, 10), 255, np.uint8)  # 6 rows (y), 10 columns (x)
    img[:, :5] = 0  # left half dark: solid for ix < 5
    Image.fromarray(img).save(tmp_path / "cell.png")
    r = _json(capsys, ["homogenize", str(tmp_path / "cell.png"), "--json", "--plane", "strain"])
    assert r["shape"] == [10, 6] and r["volume_fraction"] == 0.5
    C = np.array(r["C"])
    assert C[1, 1] > 1e3 * C[0, 0]  # bands along y: stiff along y, void-bridged across
    np.save(tmp_path / "solid.npy", np.ones((3, 3, 3)))
    r = _json(capsys, ["homogenize", str(tmp_path / "solid.npy"), "--E", "2", "--json"])
    iso = r["symmetry"]["isotropic"]
    assert r["symmetry"]["class"] == "isotropic"
    assert iso["E"] == pytest.approx(2.0, rel=1e-12) and iso["nu"] == pytest.approx(0.3, rel=1e-12)


def test_human_output(tmp_path, capsys):
    np.save(tmp_path / "cell.npy", np.ones((4, 4)))
    assert main(["homogenize", str(tmp_path / "cell.npy")]) == 0
    out = capsys.readouterr().out
    assert "symmetry class   isotropic" in out and "volume fraction  1" in out


def test_user_mistakes_end_in_one_line(tmp_path, capsys):
    np.save(tmp_path / "vec.npy", np.ones(5))
    np.save(tmp_path / "big.npy", np.full((4, 4), 2.0))
    (tmp_path / "bad.png").write_bytes(b"not a png")
    (tmp_path / "cell.txt").write_text("1 0")
    cases = {
        str(tmp_path / "missing.npy"): "no such file",
        str(tmp_path / "vec.npy"): "2D or 3D array",
        str(tmp_path / "big.npy"): "[0, 1]",
        str(tmp_path / "bad.png"): "not a readable PNG",
        str(tmp_path / "cell.txt"): ".npy array or a .png image",
    }
    for path, words in cases.items():
        err = usage_error(capsys, ["homogenize", path])
        assert words in err and len(err.strip().splitlines()) == 1, err
    np.save(tmp_path / "ok.npy", np.ones((4, 4)))
    err = usage_error(capsys, ["homogenize", str(tmp_path / "ok.npy"), "--nu", "0.7"])
    assert "Poisson" in err and len(err.strip().splitlines()) == 1
