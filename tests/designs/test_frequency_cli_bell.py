"""``torchfem run frequency --shape bell``: a handbell tuned from the CLI, JSON, files, errors."""

import json

import numpy as np
import pytest
import trimesh
from helpers import usage_error
from scipy.io import wavfile

from cli.main import main

SMALL = ["--around", "12", "--rings", "5", "--harmonics", "8"]


def test_run_frequency_bell_json(tmp_path, capsys):
    """The default bell targets (D6 and F♯7, each a pair locked automatically because the
    targets repeat) reached within the tolerance (0.1 %; measured 0.036 %) with the pairs'
    splits below 1e-6 Hz (the round bell keeps them: measured 1e-8), in 6 evaluations (3 full +
    3 subspace; 9 allowed); the result directory, the STL (mm), the spectrum and the WAV are
    written."""
    out = tmp_path / "bell"
    targets = "1174.66,1174.66,2959.96,2959.96"
    assert main(["run", "frequency", "--shape", "bell", "--targets", targets, *SMALL,
                 "--out", str(out), "--json", "--no-progress"]) == 0  # fmt: skip
    rep = json.loads(capsys.readouterr().out)
    assert rep["shape"] == "bell" and rep["param"] == "wall" and rep["modes"] == "all"
    assert rep["lock"] == [[0, 1], [2, 3]] and rep["n_params"] == 8
    assert rep["converged"] and rep["max_rel_error"] <= 1e-3
    assert max(abs(s) for s in rep["locked_splits_hz"]) < 1e-6
    assert rep["n_full_evaluations"] + rep["n_subspace_evaluations"] <= 9
    for name in ("result.json", "result.npz", "bell.stl", "spectrum.json", "spectrum.png"):
        assert (out / name).exists(), name
    stl = trimesh.load_mesh(out / "bell.stl")
    assert stl.is_watertight and stl.extents[0] == pytest.approx(100.0)  # mouth diameter, mm
    rate, pcm = wavfile.read(out / "sound.wav")
    assert rate == 44100 and pcm.dtype == np.int16 and len(pcm) == 3 * 44100
    meta = json.loads((out / "result.json").read_text())
    assert meta["design"] == "frequency" and meta["problem"]["shape"] == "bell"
    with np.load(out / "result.npz") as z:
        wall = z["wall"]
        assert wall.min() > 0.001 and wall.max() < 0.008  # inside the default bounds (m)
        gap = np.linalg.norm(z["outer_points"] - z["inner_points"], axis=1)
        np.testing.assert_allclose(gap, wall, rtol=1e-12)
    spectrum = json.loads((out / "spectrum.json").read_text())
    np.testing.assert_allclose(spectrum["achieved_hz"], rep["achieved_hz"])


@pytest.mark.parametrize(
    "argv,message",
    [
        (["--targets", "1000,1100"], "degenerate pair"),
        (["--targets", "1200,1200,2900,2900", "--lock", "0-1"], "two mode indices"),
        (["--param", "cage"], "wall thickness"),
        (["--bounds", "0.001"], "bounds = [0.001]: List should have at least 2 items"),
        (["--targets", "1200,1200,2900,2950"], "--lock 2,3"),
        (["--targets", "2900,1200"], "increasing"),
        (["--poisson-ratio", "0.7"], "nu = 0.7: Input should be less than 0.5"),
        (["--thickness", "0.01"], "wall 0.01 m must lie strictly inside the bounds"),
    ],
)
def test_bell_clear_errors(tmp_path, capsys, argv, message):
    err = usage_error(
        capsys, ["run", "frequency", "--shape", "bell", *SMALL, *argv, "--out", str(tmp_path)]
    )
    assert message in err and "Traceback" not in err
