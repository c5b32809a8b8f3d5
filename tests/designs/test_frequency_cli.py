"""``torchfem run frequency`` and ``torchfem run mass``: JSON output, files, clear errors."""

import json

import numpy as np
import pytest
import trimesh
from scipy.io import wavfile

from cli.main import main

pytestmark = pytest.mark.usefixtures("one_thread")


def test_run_frequency_bar_json(tmp_path, capsys):
    out = tmp_path / "bar"
    code = main(
        [
            "run",
            "frequency",
            "--shape",
            "bar",
            "--targets",
            "440,1760,4400",
            "--mesh-size",
            "0.012",
            "--out",
            str(out),
            "--json",
        ]
    )
    assert code == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["max_rel_error"] < 0.005 and rep["converged"]
    assert rep["n_full_evaluations"] >= 1 and rep["n_subspace_evaluations"] >= 1
    for name in (
        "result.json",
        "result.npz",
        "bar.stl",
        "spectrum.json",
        "spectrum.png",
        "sound.wav",
    ):
        assert (out / name).exists(), name
    stl = trimesh.load_mesh(out / "bar.stl")
    assert stl.is_watertight and stl.extents[0] == pytest.approx(240.0)  # mm
    rate, pcm = wavfile.read(out / "sound.wav")
    assert rate == 44100 and pcm.dtype == np.int16 and np.abs(pcm).max() > 10000
    meta = json.loads((out / "result.json").read_text())
    assert meta["format_version"] == 1 and meta["design"] == "frequency"


def test_run_frequency_cage_json(tmp_path, capsys):
    """``--param cage``: the fish outline moves with a 9-point cage (15 parameters)."""
    out = tmp_path / "fish"
    argv = ["run", "frequency", "--shape", "fish", "--length", "0.2", "--param", "cage"]
    argv += ["--thickness", "0.008", "--targets", "1200,2900,3300", "--mesh-size", "0.02"]
    assert main([*argv, "--no-sound", "--out", str(out), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["param"] == "cage" and rep["n_params"] == 15 and rep["modes"] == "all"
    assert rep["max_rel_error"] < 0.005 and rep["converged"]
    with np.load(out / "result.npz") as z:
        assert z["deformed_cage"].shape == z["cage"].shape == (9, 2)
        assert np.abs(z["deformed_cage"] - z["cage"]).max() > 1e-3
    assert trimesh.load_mesh(out / "bar.stl").is_watertight


def test_run_mass_stand_json(tmp_path, capsys):
    out = tmp_path / "stand"
    code = main(
        [
            "run",
            "mass",
            "--objective",
            "stand",
            "--shape",
            "leaning",
            "--full",
            "--out",
            str(out),
            "--json",
        ]
    )
    assert code == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["support_margin"] > 0
    assert trimesh.load_mesh(out / "shape.stl").is_watertight


@pytest.mark.parametrize(
    "argv,message",
    [
        (["frequency", "--targets", "440,400"], "increasing"),
        (["frequency", "--shape", "missing.csv"], "not found"),
        (["frequency", "--targets", "440,abc"], "comma-separated"),
        (["frequency", "--shape", "TEXT.csv", "--modes", "all"], "line 3: expected two numbers"),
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
    with pytest.raises(SystemExit) as exc:
        main(["run", *argv, "--out", str(tmp_path / "x")])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
