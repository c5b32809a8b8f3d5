"""Result directories written directly per docs/results.md (no dependency on designs)."""

import json

import numpy as np


def write_result(path, density, anchors=None, cell_size=None, length_unit="model", **meta):
    path.mkdir(parents=True, exist_ok=True)
    density = np.asarray(density, dtype=np.float64)
    dim = density.ndim
    arrays = {
        "density": density,
        "grid_shape": np.array(density.shape, dtype=np.int64),
        "cell_size": np.ones(dim) if cell_size is None else np.asarray(cell_size, np.float64),
        "origin": np.zeros(dim),
        "anchors": np.zeros(density.shape, bool) if anchors is None else anchors,
    }
    np.savez(path / "result.npz", **arrays)
    doc = {
        "format_version": 1,
        "design": "synthetic",
        "problem": {},
        "settings": {},
        "summary": {},
        "history": {},
        "timings": {"total_s": 0.0},
        "versions": {},
        "seed": None,
        "fields": {k: k for k in arrays},
        "length_unit": length_unit,
        **meta,
    }
    (path / "result.json").write_text(json.dumps(doc))
    return path
