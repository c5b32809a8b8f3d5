"""Outline files for frequency bars: the rows users write (header, separators) and clear errors
for everything else (designs.frequency.outline.read_outline)."""

import numpy as np
import pytest

from designs.frequency.outline import read_outline, validate_outline
from torchfem.errors import TorchFEMError

SQUARE_MM = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 5.0], [0.0, 5.0]])


def _write(tmp_path, name, text):
    path = tmp_path / name
    path.write_bytes(text.encode("utf-8") if isinstance(text, str) else text)
    return path


@pytest.mark.parametrize(
    "name, text",
    [
        ("header.csv", "x,y\n0,0\n10,0\n10,5\n0,5\n"),
        ("header_units.csv", "X (mm); Y (mm)\n0;0\n10;0\n10;5\n0;5\n"),
        ("semicolon.csv", "0;0\n10;0\n10;5\n0;5\n"),
        ("spaced.csv", "0, 0\n10, 0\n10, 5\n0, 5\n"),
        ("tabs.txt", "x\ty\n0\t0\n10\t0\n10\t5\n0\t5\n"),
        ("whitespace.txt", "# a comment\n\n0 0\n10   0  # inline comment\n10 5\n0 5\n"),
        ("closed.csv", "x,y\n0,0\n10,0\n10,5\n0,5\n0,0\n"),  # repeats the first point
        ("trailing.csv", "x,y,\n0,0,\n10,0,\n10,5,\n0,5,\n"),  # a spreadsheet's trailing comma
        ("quoted.csv", '"x","y"\n"0","0"\n"10","0"\n"10","5"\n"0","5"\n'),
        ("xyz.csv", "x,y,z\n0,0,1\n10,0,1\n10,5,1\n0,5,1\n"),  # further columns are ignored
        ("bom.csv", b"\xef\xbb\xbfx,y\n0,0\n10,0\n10,5\n0,5\n"),  # a spreadsheet's byte-order mark
        ("clockwise.csv", "x,y\n0,5\n10,5\n10,0\n0,0\n"),
    ],
)
def test_outline_rows_are_read(tmp_path, name, text):
    """Every accepted form gives the same counter-clockwise square, scaled from mm to m."""
    poly = read_outline(_write(tmp_path, name, text), scale=1e-3)
    assert poly.shape == (4, 2)
    # the same polygon up to the starting vertex, counter-clockwise
    start = int(np.argmin(np.abs(poly - SQUARE_MM[0] * 1e-3).sum(1)))
    np.testing.assert_allclose(np.roll(poly, -start, axis=0), SQUARE_MM * 1e-3, atol=1e-15)


@pytest.mark.parametrize(
    "text, match",
    [
        ("x,y\n0,0\n10,0\nabc,5\n0,5\n", r"line 4: expected two numbers x, y .*'abc'"),
        ("0,0\n10,0\n10,5\nx,y\n", r"line 4: expected two numbers"),  # a header only comes first
        ("0,0\n10\n10,5\n0,5\n", r"line 2: expected two numbers"),
        ("0,0\n10,,0\n10,5\n0,5\n", r"line 2: expected two numbers"),
        ("0;0\n10,5;0\n10;5\n", r"line 2: .*decimal comma"),
        ("0,0\n10,nan\n10,5\n0,5\n", r"line 2: coordinates must be finite"),
        ("0,0\n10,0\ninf,5\n0,5\n", r"line 3: coordinates must be finite"),
        ("", r"holds no points"),
        ("x,y\n# only a header\n\n", r"holds no points"),
        ("5,5\n", r"at least 3 points, the file holds 1"),
        ("0,0\n10,5\n", r"at least 3 points, the file holds 2"),
        ("0,0\n10,5\n0,0\n", r"at least 3 points \(n, 2\), got 2 distinct points"),
        ("0,0\n10,0\n20,0\n", r"encloses no area"),
        ("0,0\n10,10\n10,0\n0,10\n", r"intersects itself \(Self-intersection"),
    ],
)
def test_bad_outline_files_name_file_line_and_expectation(tmp_path, text, match):
    path = _write(tmp_path, "outline.csv", text)
    with pytest.raises(TorchFEMError, match=match) as err:
        read_outline(path)
    assert str(path) in str(err.value)


def test_binary_file_and_bad_scale_are_refused(tmp_path):
    path = _write(tmp_path, "outline.csv", b"\xff\xfe\x00\x01\x80")
    with pytest.raises(TorchFEMError, match="not a text file"):
        read_outline(path)
    good = _write(tmp_path, "ok.csv", "0,0\n1,0\n0,1\n")
    for scale in (0.0, -1.0, float("nan"), float("inf"), "mm", None):
        with pytest.raises(TorchFEMError, match="scale must be a positive number"):
            read_outline(good, scale=scale)
    with pytest.raises(TorchFEMError, match="unsupported outline file"):
        read_outline(_write(tmp_path, "outline.dat", "0 0\n1 0\n0 1\n"))


def test_bad_svg_is_refused(tmp_path):
    with pytest.raises(TorchFEMError, match="not a readable SVG"):
        read_outline(_write(tmp_path, "broken.svg", "<svg><path d='M 0 0 L 1"))
    empty = '<svg xmlns="http://www.w3.org/2000/svg"><rect width="1" height="1"/></svg>'
    with pytest.raises(TorchFEMError, match="holds no path"):
        read_outline(_write(tmp_path, "empty.svg", empty))


def test_validate_outline_messages():
    with pytest.raises(TorchFEMError, match="NaN or inf"):
        validate_outline(np.array([[0.0, 0.0], [1.0, np.nan], [0.0, 1.0]]))
    with pytest.raises(TorchFEMError, match=r"at least 3 points"):
        validate_outline(np.zeros((2, 2)))
    with pytest.raises(TorchFEMError, match=r"at least 3 points"):
        validate_outline(np.zeros((4, 3)))
