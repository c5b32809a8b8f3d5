"""``torchfem info``: the versions it prints are the installed packages', the backends are the
ones that are available here, and the human form shows the same values."""

import json
import os
import platform
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import numpy
import scipy
import torch

import torchfem
from cli.main import main
from torchfem.linalg import available_backends

TORCHFEM = Path(sys.executable).with_name("torchfem")


def _info_json():
    proc = subprocess.run(
        [str(TORCHFEM), "info", "--json"], capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stderr == "" and len(proc.stdout.splitlines()) == 1
    return json.loads(proc.stdout)


def test_versions_are_the_installed_packages():
    info = _info_json()
    assert sorted(info) == sorted(
        ["torchfem", "python", "torch", "numpy", "scipy", "cuda", "threads", "backends"]
    )
    # the distribution's metadata, not a constant that could drift from it
    assert info["torchfem"] == metadata.version("torchfem-design") == torchfem.__version__
    assert info["torch"] == torch.__version__
    assert info["torch"].split("+")[0] == metadata.version("torch").split("+")[0]
    assert info["numpy"] == metadata.version("numpy") == numpy.__version__
    assert info["scipy"] == metadata.version("scipy") == scipy.__version__
    assert info["python"] == platform.python_version()
    assert info["cuda"] is torch.cuda.is_available()
    assert 1 <= info["threads"] <= len(os.sched_getaffinity(0))
    assert info["backends"] == available_backends()
    assert "splu" in info["backends"]  # scipy's, always there


def test_human_output_shows_the_same_values(capsys):
    assert main(["info"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "torchfem info"
    shown = dict(line.split(None, 1) for line in lines[1:])
    assert shown["torchfem"] == torchfem.__version__
    assert shown["torch"] == torch.__version__
    assert shown["numpy"] == numpy.__version__
    assert shown["scipy"] == scipy.__version__
    assert shown["python"] == platform.python_version()
    assert shown["cuda"] == str(torch.cuda.is_available())
    assert shown["backends"] == str(available_backends())
