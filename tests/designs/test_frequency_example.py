"""The frequency examples in docs/examples run at reduced size and write what they say: result
directories, STL, plots of the documented pixel sizes and WAVs."""

import json

import matplotlib.image
import pytest
import trimesh
from helpers import run_example
from scipy.io import wavfile

ONE_THREAD = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}


def _pixels(path):
    return matplotlib.image.imread(path).shape[:2]


@pytest.mark.slow
def test_glockenspiel_example(tmp_path):
    run_example("plot_glockenspiel.py", tmp_path, **ONE_THREAD)
    bar = tmp_path / "A4"
    stl = trimesh.load_mesh(bar / "bar.stl")
    assert stl.is_watertight and stl.extents[0] == pytest.approx(240.0)  # mm
    assert _pixels(bar / "spectrum.png") == (352, 770)
    rate, pcm = wavfile.read(bar / "sound.wav")
    assert rate == 44100 and len(pcm) == 2 * rate
    rate, pcm = wavfile.read(tmp_path / "melody.wav")  # one bar: one note, 0.35 s + 1.5 s
    assert rate == 44100 and len(pcm) == int((0.35 + 1.5) * rate)
    rep = json.loads((tmp_path / "glockenspiel.json").read_text())
    assert rep["A4"]["max_rel_error"] <= 1e-3
    assert json.loads((bar / "result.json").read_text())["summary"]["converged"]


@pytest.mark.slow
def test_fish_cage_example(tmp_path):
    run_example("fish_cage.py", tmp_path, **ONE_THREAD)
    assert trimesh.load_mesh(tmp_path / "bar.stl").is_watertight
    assert _pixels(tmp_path / "cage.png") == (480, 840)
    rep = json.loads((tmp_path / "fish_cage.json").read_text())
    assert rep["max_rel_error"] <= 1e-3 and rep["converged"] and rep["n_params"] == 15


@pytest.mark.slow
def test_bell_example(tmp_path):
    run_example("plot_bell.py", tmp_path, **ONE_THREAD)
    stl = trimesh.load_mesh(tmp_path / "bell.stl")
    assert stl.is_watertight and stl.extents[0] == pytest.approx(100.0)  # mouth diameter, mm
    assert _pixels(tmp_path / "section.png") == (432, 960)
    assert _pixels(tmp_path / "spectrum.png") == (352, 770)
    rate, pcm = wavfile.read(tmp_path / "sound.wav")
    assert rate == 44100 and len(pcm) == 3 * rate
    rep = json.loads((tmp_path / "bell.json").read_text())
    assert rep["max_rel_error"] <= 1e-3 and rep["converged"]
    assert max(abs(s) for s in rep["locked_splits_hz"]) < 1e-6
