"""Exemplar patterns: binary images that define the desired appearance (Martínez et al. 2015,
§3.2).

An exemplar is a 2D tensor with values 0 (void) and 1 (solid), indexed ``[ix, iy]`` like a grid
field (x to the right, y up), so that it compares directly with a density field reshaped to
``grid.shape``. Images are read with OpenCV and binarized with Otsu's threshold; procedural
exemplars (``"cells"``, ``"grid"``, ``"sponge"``, ``"web"``) are generated from a seed so that tests
and demos need no image files.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from torchfem.errors import TorchFEMError

PROCEDURAL = ("cells", "grid", "sponge", "web")

__all__ = [
    "PROCEDURAL",
    "downsample_exemplar",
    "exemplar_from_image",
    "exemplar_to_image",
    "load_exemplar",
    "make_exemplar",
    "procedural_exemplar",
]


def exemplar_from_image(image: np.ndarray, *, invert: bool = False) -> torch.Tensor:
    """Binarize an image (rows top to bottom) with Otsu's threshold into an exemplar.

    Parameters
    ----------
    image : (rows, cols) or (rows, cols, 3|4) uint8/float array; bright pixels become solid.
    invert : make dark pixels solid instead.

    Returns
    -------
    (cols, rows) float64 tensor of 0/1 indexed ``[ix, iy]`` with y up.
    """
    import cv2

    img = np.asarray(image)
    if img.ndim == 3:
        code = cv2.COLOR_BGRA2GRAY if img.shape[2] == 4 else cv2.COLOR_BGR2GRAY
        img = cv2.cvtColor(img, code)
    if img.ndim != 2 or img.size == 0:
        raise TorchFEMError(f"exemplar image must be 2D (gray) or 3D (color), got {img.shape}")
    if img.dtype != np.uint8:
        lo, hi = float(np.min(img)), float(np.max(img))
        img = np.zeros(img.shape, np.uint8) if hi <= lo else ((img - lo) / (hi - lo) * 255)
        img = img.astype(np.uint8)
    if img.min() == img.max():
        raise TorchFEMError("exemplar image is uniform (one gray level): it has no pattern")
    _, binary = cv2.threshold(img, 0, 1, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    if invert:
        binary = 1 - binary
    # rows go down in images, y goes up in grids: flip, then put x first
    return torch.from_numpy(np.ascontiguousarray(binary[::-1].T).astype(np.float64))


def exemplar_to_image(exemplar: torch.Tensor) -> np.ndarray:
    """The inverse of :func:`exemplar_from_image`: a (rows, cols) uint8 image, solid = 255."""
    a = exemplar.detach().cpu().numpy()
    return np.ascontiguousarray((np.clip(a, 0, 1) * 255).astype(np.uint8).T[::-1])


def load_exemplar(path, *, invert: bool = False) -> torch.Tensor:
    """Read a PNG/JPEG (or any format OpenCV reads) and binarize it with Otsu's threshold.

    Raises
    ------
    FileNotFoundError : the file does not exist.
    TorchFEMError : the file is not a readable image, or it is uniform.
    """
    import cv2

    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"exemplar image not found: {str(p)!r}")
    data = np.fromfile(str(p), dtype=np.uint8)
    img = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
    if img is None:
        raise TorchFEMError(f"cannot read exemplar image {str(p)!r}: not a PNG/JPEG image")
    return exemplar_from_image(img, invert=invert)


def procedural_exemplar(
    kind: str, size=(200, 200), *, seed: int = 0, feature: float = 20.0
) -> torch.Tensor:
    """A built-in binary pattern generated from a seed.

    Parameters
    ----------
    kind : ``"cells"`` (Voronoi walls), ``"grid"`` (square lattice of bars), ``"sponge"``
        (blobs of smoothed noise), ``"web"`` (thin curved strands: a band around the zero level
        of smoothed noise).
    size : (width, height) in pixels.
    seed : random seed (the same seed gives the same pattern).
    feature : typical feature size in pixels (cell diameter, lattice period, blob size); the
        paper recommends features about the neighbourhood size.

    Returns
    -------
    (width, height) float64 tensor of 0/1, indexed ``[ix, iy]``.
    """
    w, h = (int(s) for s in size)
    if w < 4 or h < 4:
        raise TorchFEMError(f"procedural exemplar size must be at least 4x4, got {w}x{h}")
    if feature <= 1:
        raise TorchFEMError(f"feature size must be > 1 pixel, got {feature}")
    rng = np.random.default_rng(seed)
    ix, iy = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5, indexing="ij")
    if kind == "cells":
        out = _voronoi_walls(ix, iy, w, h, feature, rng)
    elif kind == "grid":
        period = feature
        bar = max(2.0, 0.25 * period)
        ox, oy = rng.uniform(0, period, size=2)
        out = (np.mod(ix + ox, period) < bar) | (np.mod(iy + oy, period) < bar)
    elif kind == "sponge":
        g = _smooth_noise(w, h, feature / 4.0, rng)
        out = g > np.quantile(g, 0.55)
    elif kind == "web":
        g = _smooth_noise(w, h, feature / 3.0, rng)
        out = np.abs(g) < 0.22 * np.std(g)
    else:
        raise TorchFEMError(f"unknown procedural exemplar {kind!r}; choose one of {PROCEDURAL}")
    return torch.from_numpy(out.astype(np.float64))


def _voronoi_walls(ix, iy, w, h, feature, rng):
    from scipy.spatial import cKDTree

    # jittered lattice of seeds: cells of even size, like a foam
    nx, ny = max(2, int(round(w / feature))), max(2, int(round(h / feature)))
    gx, gy = np.meshgrid((np.arange(nx) + 0.5) * w / nx, (np.arange(ny) + 0.5) * h / ny)
    jitter = rng.uniform(-0.4, 0.4, size=(gx.size, 2)) * [w / nx, h / ny]
    seeds = np.stack([gx.ravel(), gy.ravel()], 1) + jitter
    # periodic copies so the walls continue across the image border (a tileable pattern)
    shifts = np.array([[dx, dy] for dx in (-w, 0, w) for dy in (-h, 0, h)], dtype=float)
    tree = cKDTree((seeds[None] + shifts[:, None]).reshape(-1, 2))
    d, _ = tree.query(np.stack([ix.ravel(), iy.ravel()], 1), k=2)
    wall = max(1.5, 0.12 * feature)
    return ((d[:, 1] - d[:, 0]) < wall).reshape(ix.shape)


def _smooth_noise(w, h, sigma, rng):
    from scipy.ndimage import gaussian_filter

    return gaussian_filter(rng.standard_normal((w, h)), sigma, mode="wrap")


def make_exemplar(
    spec, *, size=(200, 200), seed: int = 0, invert: bool = False, feature: float = 20.0
) -> torch.Tensor:
    """An exemplar from a procedural name, an image path or an array.

    ``spec`` is one of :data:`PROCEDURAL`, a path to an image, or a 2D array/tensor of values in
    [0, 1] indexed ``[ix, iy]`` (binarized at 0.5). ``size``/``seed``/``feature`` apply to
    procedural patterns, ``invert`` to all.
    """
    if isinstance(spec, str) and spec in PROCEDURAL:
        ex = procedural_exemplar(spec, size, seed=seed, feature=feature)
    elif isinstance(spec, str | Path):
        if not Path(spec).is_file():
            raise FileNotFoundError(
                f"exemplar {str(spec)!r} is neither a built-in pattern {PROCEDURAL} nor an "
                "existing image file"
            )
        return load_exemplar(spec, invert=invert)
    else:
        arr = torch.as_tensor(spec, dtype=torch.float64)
        if arr.dim() != 2:
            raise TorchFEMError(f"an exemplar array must be 2D, got shape {tuple(arr.shape)}")
        if not torch.isfinite(arr).all() or arr.min() < 0 or arr.max() > 1:
            raise TorchFEMError("an exemplar array must hold values in [0, 1]")
        ex = (arr >= 0.5).double()
    return 1.0 - ex if invert else ex


def downsample_exemplar(exemplar: torch.Tensor, factor: int) -> torch.Tensor:
    """Downsample a binary exemplar by an integer factor (area average, then threshold 0.5) so
    that it stays black and white, as the paper's I is, at every resolution level."""
    if factor == 1:
        return exemplar
    import cv2

    a = exemplar.detach().cpu().numpy().astype(np.float32)
    w, h = a.shape
    nw, nh = max(1, w // factor), max(1, h // factor)
    small = cv2.resize(a, (nh, nw), interpolation=cv2.INTER_AREA)  # cv2 sizes are (cols, rows)
    return torch.from_numpy((small >= 0.5).astype(np.float64)).to(exemplar.device)
