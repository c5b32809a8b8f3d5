"""docs/examples/glockenspiel.py runs at reduced size and writes STL, a spectrum plot and WAVs."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import trimesh
from scipy.io import wavfile

EXAMPLE = Path(__file__).parents[2] / "docs" / "examples" / "glockenspiel.py"


@pytest.mark.slow
def test_glockenspiel_example(tmp_path):
    env = {
        **os.environ,
        "TORCHFEM_EXAMPLE_SMALL": "1",
        "OMP_NUM_THREADS": "1",
        "OPENBLAS_NUM_THREADS": "1",
    }
    proc = subprocess.run(
        [sys.executable, str(EXAMPLE), "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    bar = tmp_path / "A4"
    assert trimesh.load_mesh(bar / "A4.stl").is_watertight
    assert (bar / "spectrum.png").stat().st_size > 1000
    for wav in (bar / "sound.wav", tmp_path / "melody.wav"):
        rate, pcm = wavfile.read(wav)
        assert rate == 44100 and len(pcm) > rate
    rep = json.loads((tmp_path / "glockenspiel.json").read_text())
    assert rep["A4"]["max_rel_error"] < 0.005


CAGE_EXAMPLE = EXAMPLE.parent / "fish_cage.py"


@pytest.mark.slow
def test_fish_cage_example(tmp_path):
    env = {**os.environ, "TORCHFEM_EXAMPLE_SMALL": "1", "OMP_NUM_THREADS": "1"}
    proc = subprocess.run(
        [sys.executable, str(CAGE_EXAMPLE), "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert trimesh.load_mesh(tmp_path / "fish.stl").is_watertight
    assert (tmp_path / "cage.png").stat().st_size > 1000
    rep = json.loads((tmp_path / "fish_cage.json").read_text())
    assert rep["max_rel_error"] < 0.005 and rep["converged"]


BELL_EXAMPLE = EXAMPLE.parent / "bell.py"


@pytest.mark.slow
def test_bell_example(tmp_path):
    env = {**os.environ, "TORCHFEM_EXAMPLE_SMALL": "1", "OMP_NUM_THREADS": "1"}
    proc = subprocess.run(
        [sys.executable, str(BELL_EXAMPLE), "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert trimesh.load_mesh(tmp_path / "bell.stl").is_watertight
    for name in ("section.png", "spectrum.png"):
        assert (tmp_path / name).stat().st_size > 1000
    rate, pcm = wavfile.read(tmp_path / "sound.wav")
    assert rate == 44100 and len(pcm) > rate
    rep = json.loads((tmp_path / "bell.json").read_text())
    assert rep["max_rel_error"] < 0.005 and rep["converged"]
