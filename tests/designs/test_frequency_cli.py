"""``torchfem run frequency`` and ``torchfem run mass``: JSON output, files, TOML problems, clear
errors."""

import json

import matplotlib.image
import numpy as np
import pytest
import trimesh
from helpers import usage_error
from scipy.io import wavfile

from cli.main import main


def _run(capsys, *argv) -> dict:
    assert main(["run", *argv, "--json", "--no-progress"]) == 0
    return json.loads(capsys.readouterr().out)


def test_run_frequency_bar_json(tmp_path, capsys):
    """The A4 bar from the command line: targets within the tolerance in 7 evaluations (10
    allowed); the result directory, the STL in mm, the spectrum (JSON and a 770 × 352 px plot)
    and 2 s of struck sound at 90 % of full scale."""
    out = tmp_path / "bar"
    rep = _run(capsys, "frequency", "--shape", "bar", "--targets", "440,1760,4400",
               "--mesh-size", "0.012", "--out", str(out))  # fmt: skip
    assert rep["max_rel_error"] <= 1e-3 and rep["converged"] and rep["reason"] == "tolerance"
    assert rep["iterations"] == rep["outer_iterations"] == rep["n_full_evaluations"]
    assert rep["n_full_evaluations"] + rep["n_subspace_evaluations"] <= 10
    assert rep["modes"] == "vertical" and rep["param"] == "thickness" and rep["n_params"] == 16
    assert sorted(rep["files"]) == sorted(
        ["result.json", "result.npz", "bar.stl", "spectrum.json", "spectrum.png", "sound.wav"]
    )
    stl = trimesh.load_mesh(out / "bar.stl")
    assert stl.is_watertight and stl.extents[0] == pytest.approx(240.0)  # mm
    assert stl.extents[2] == pytest.approx(1000 * rep["thickness_max_m"], rel=1e-6)
    rate, pcm = wavfile.read(out / "sound.wav")
    assert rate == 44100 and pcm.dtype == np.int16 and len(pcm) == 2 * 44100
    assert np.abs(pcm).max() == round(0.9 * 32767)  # normalized to 90 % of full scale
    assert matplotlib.image.imread(out / "spectrum.png").shape[:2] == (352, 770)
    meta = json.loads((out / "result.json").read_text())
    assert meta["format_version"] == 1 and meta["design"] == "frequency"
    assert meta["problem"]["E"] == 69e9 and meta["problem"]["targets"] == [440.0, 1760.0, 4400.0]
    assert meta["settings"]["resumed_from"] is None
    spectrum = json.loads((out / "spectrum.json").read_text())
    np.testing.assert_allclose(spectrum["achieved_hz"], rep["achieved_hz"], rtol=1e-15)
    with np.load(out / "result.npz") as z:
        assert z["density"].shape == (40, 7)  # 6 mm cells over 240 × 40 mm
        assert z["density"].max() == pytest.approx(rep["thickness_max_m"] / 0.014, rel=0.05)
        np.testing.assert_allclose(z["thickness"].min(), rep["thickness_min_m"], rtol=1e-15)


def test_run_frequency_cage_json(tmp_path, capsys):
    """``--param cage``: the fish outline moves with a 9-point cage (15 parameters)."""
    out = tmp_path / "fish"
    argv = ["frequency", "--shape", "fish", "--length", "0.2", "--param", "cage"]
    argv += ["--thickness", "0.008", "--targets", "1200,2900,3300", "--mesh-size", "0.02"]
    rep = _run(capsys, *argv, "--no-sound", "--out", str(out))
    assert rep["param"] == "cage" and rep["n_params"] == 15 and rep["modes"] == "all"
    assert rep["max_rel_error"] <= 1e-3 and rep["converged"]
    assert "sound.wav" not in rep["files"] and not (out / "sound.wav").exists()
    with np.load(out / "result.npz") as z:
        assert z["deformed_cage"].shape == z["cage"].shape == (9, 2)
        assert np.abs(z["deformed_cage"] - z["cage"]).max() > 1e-3
    assert trimesh.load_mesh(out / "bar.stl").is_watertight


def test_run_frequency_from_toml(tmp_path, capsys):
    """A TOML problem whose outline file is named relative to it; options override its keys."""
    from designs.frequency import star

    folder = tmp_path / "problem"
    folder.mkdir()
    poly = 1000 * star(0.08, 0.044, 5)
    rows = "\n".join(f"{float(x)!r} {float(y)!r}" for x, y in poly)
    (folder / "star.txt").write_text(rows)
    (folder / "star.toml").write_text(
        'shape = "star.txt"\noutline_scale = 0.001\nmodes = "all"\nmesh_size = 0.02\n'
        "n_harmonics = 4\ntargets = [2800.0]\n"
    )
    out = tmp_path / "out"
    rep = _run(capsys, "frequency", "--config", str(folder / "star.toml"), "--targets", "2850",
               "--no-sound", "--out", str(out))  # fmt: skip
    assert rep["targets_hz"] == [2850.0] and rep["converged"] and rep["max_rel_error"] <= 1e-3
    meta = json.loads((out / "result.json").read_text())
    assert meta["problem"]["shape"] == str((folder / "star.txt").resolve())


def test_run_mass_stand_json(tmp_path, capsys):
    out = tmp_path / "stand"
    rep = _run(capsys, "mass", "--objective", "stand", "--shape", "leaning", "--full",
               "--out", str(out))  # fmt: skip
    assert rep["support_margin"] > 0
    assert trimesh.load_mesh(out / "shape.stl").is_watertight


@pytest.mark.parametrize(
    "argv,message",
    [
        (["frequency", "--targets", "440,400"], "increasing"),
        (["frequency", "--targets", ""], "targets = []: List should have at least 1 item"),
        (["frequency", "--shape", "missing.csv"], "not found"),
        (["frequency", "--targets", "440,abc"], "'abc' is not a number"),
        (["frequency", "--shape", "TEXT.csv", "--modes", "all"], "line 3: expected two numbers"),
        (["frequency", "--resume"], "no checkpoint to resume"),
        (["mass", "--objective", "stand", "--shape", "missing.stl"], "not found"),
        (["mass", "--objective", "float", "--shape", "OPEN"], "watertight"),
    ],
)
def test_clear_errors(tmp_path, capsys, argv, message):
    if "OPEN" in argv:
        box = trimesh.creation.box()
        trimesh.Trimesh(box.vertices, box.faces[:-1], process=False).export(tmp_path / "o.stl")
        argv = [str(tmp_path / "o.stl") if a == "OPEN" else a for a in argv]
    if "TEXT.csv" in argv:
        (tmp_path / "text.csv").write_text("x,y\n0,0\nten,0\n0,10\n")
        argv = [str(tmp_path / "text.csv") if a == "TEXT.csv" else a for a in argv]
    argv = [str(tmp_path / a) if a.startswith("missing") else a for a in argv]
    err = usage_error(capsys, ["run", *argv, "--out", str(tmp_path / "x")])
    assert message in err and "Traceback" not in err
    assert not (tmp_path / "x" / "result.json").exists()


def test_warnings_are_one_line_and_the_run_still_writes_its_files(tmp_path, capsys):
    """A bar of 0.6 kg/m³ rings above 22 kHz: exit 0, the silent sound.wav written, and the
    warning one ``torchfem: warning:`` line (no source line of the library)."""
    argv = ["run", "frequency", "--mesh-size", "0.03", "--harmonics", "8", "--max-evals", "1"]
    argv += ["--density", "0.614", "--sound", "--no-progress", "--out", str(tmp_path)]
    assert main(argv) == 0
    err = capsys.readouterr().err
    warning = "every mode lies above 22050 Hz, half the sample rate: the sound is silent"
    assert err == f"torchfem: warning: {warning}\n"
    rate, pcm = wavfile.read(tmp_path / "sound.wav")
    assert rate == 44100 and not pcm.any()
