"""``torchfem homogenize CELL``: the homogenized stiffness of a periodic voxel unit cell."""

from __future__ import annotations

from pathlib import Path

from .output import emit, fail


def register(sub):
    p = sub.add_parser(
        "homogenize",
        help="homogenized stiffness C_H of a periodic unit cell (.npy or .png)",
        description="Periodic homogenization of a voxel unit cell: CELL.npy holds solid "
        "fractions in [0, 1] indexed [ix, iy(, iz)]; in CELL.png dark pixels are solid "
        "(x = 1 - gray/255, rows from the top are y downwards).",
    )
    p.add_argument("cell", metavar="CELL", help="a .npy array (2D or 3D) or a .png image")
    p.add_argument("--E", type=float, default=1.0, help="Young's modulus of the solid")
    p.add_argument("--nu", type=float, default=0.3, help="Poisson's ratio of the solid")
    p.add_argument("--void-E", type=float, default=1e-9, help="Young's modulus of the void")
    p.add_argument("--plane", choices=("stress", "strain"), default="stress", help="2D cells")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def read_cell(path: str):
    """Solid fractions (n_x, n_y[, n_z]) float64 from a .npy file or a .png image."""
    import numpy as np

    file = Path(path)
    suffix = file.suffix.lower()
    if suffix not in (".npy", ".png"):
        fail(f"{path}: a cell is a .npy array or a .png image, not {suffix or 'no suffix'!r}")
    if not file.is_file():
        fail(f"{path}: no such file")
    if suffix == ".npy":
        try:
            x = np.load(file, allow_pickle=False)
        except ValueError as exc:
            fail(f"{path}: not a numeric .npy array ({exc})")
        if not np.issubdtype(x.dtype, np.number) or np.iscomplexobj(x):
            fail(f"{path}: the array must be real numbers, got dtype {x.dtype}")
        x = x.astype(np.float64)
    else:
        from PIL import Image, UnidentifiedImageError

        try:
            with Image.open(file) as img:
                gray = np.asarray(img.convert("L"), dtype=np.float64)
        except (UnidentifiedImageError, OSError) as exc:
            fail(f"{path}: not a readable PNG image ({exc})")
        x = (1.0 - gray / 255.0)[::-1].T.copy()  # image rows top-down -> [ix, iy] with y up
    if x.ndim not in (2, 3) or min(x.shape) < 2:
        fail(f"{path}: a cell must be a 2D or 3D array with at least 2 voxels per axis, got "
             f"shape {x.shape}")  # fmt: skip
    if not np.isfinite(x).all():
        fail(f"{path}: the cell contains NaN or inf")
    if x.min() < 0 or x.max() > 1:
        fail(f"{path}: solid fractions must lie in [0, 1], got values in "
             f"[{x.min():g}, {x.max():g}]")  # fmt: skip
    return x


def run(args) -> int:
    import time

    import torch

    from torchfem.homogenization import homogenize, symmetry_fits

    x = read_cell(args.cell)
    start = time.perf_counter()
    C = homogenize(torch.from_numpy(x), E=args.E, nu=args.nu, void_E=args.void_E, plane=args.plane)
    seconds = time.perf_counter() - start
    result = {
        "C": C.tolist(),
        "volume_fraction": float(x.mean()),
        "symmetry": symmetry_fits(C),
        "shape": list(x.shape),
        "seconds": seconds,
    }
    if not args.json:
        rows = ["  C (Voigt " + ("xx, yy, xy" if x.ndim == 2 else "xx, yy, zz, yz, xz, xy") + "):"]
        rows += ["    " + " ".join(f"{v:11.5g}" for v in row) for row in result["C"]]
        sym = result["symmetry"]
        rows += [f"  symmetry class   {sym['class']} (relative distance to each class below)"]
        for kind in ("isotropic", "cubic", "orthotropic"):
            rows.append(
                f"    {kind:<12} " + ", ".join(f"{k}={v:.5g}" for k, v in sym[kind].items())
            )
        rows += [
            f"  volume fraction  {result['volume_fraction']:.6g}",
            f"  seconds          {seconds:.3g}",
        ]
        print(f"homogenized {args.cell} {tuple(x.shape)}")
        print("\n".join(rows))
        return 0
    emit(result, True)
    return 0
