"""The pictures of docs/stress.md, from runs of the stress design.

* ``stress_lbracket.png``: PolyStress's L-bracket at 280 cells per side (50,176 in the L): the
  relaxed design's von Mises stress, and by fresh solves the thresholded voxels' and the smooth
  outline's.
* ``stress_corner.png``: the stiffest L-bracket at 35 % volume against the lightest one within
  σ_lim = 100 MPa (100 cells per side): von Mises stress of the thresholded designs.

Usage::

    python benchmarks/stress_figures.py [--out docs/images] [--nelx 280]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from designs.stress import Settings, lbracket, run, stress_png  # noqa: E402


def corner_png(stiff, limited) -> bytes:
    import io

    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 4.8), layout="constrained")
    axes = fig.subplots(1, 2)
    vmax = stiff.max_von_mises_thresholded
    titles = ("stiffest", "lightest within 100 MPa")
    for ax, r, title in zip(axes, (stiff, limited), titles, strict=True):
        image = ax.imshow(r.thresholded_von_mises.T, origin="lower", cmap="turbo", vmin=0,
                          vmax=vmax, interpolation="nearest")  # fmt: skip
        peak = r.max_von_mises_thresholded
        ax.set_title(f"{title}: V = {r.volume_fraction_thresholded:.3f}, max {peak:.0f} MPa")
        ax.set_axis_off()
    fig.colorbar(image, ax=axes, label="von Mises, thresholded design (MPa)", shrink=0.85)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    return buf.getvalue()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="docs/images")
    parser.add_argument("--nelx", type=int, default=280)
    parser.add_argument("--only", choices=["lbracket", "corner"])
    args = parser.parse_args()
    out = Path(args.out)
    quiet = Settings(progress=True, plot=False)
    if args.only != "corner":
        bracket = run(lbracket(args.nelx), quiet)
        (out / "stress_lbracket.png").write_bytes(stress_png(bracket))
        print("lbracket", bracket.summary())
    if args.only != "lbracket":
        common = dict(formulation="compliance", volfrac=0.35, method="pnorm")
        stiff = run(lbracket(100, sigma_allow=1e6, **common), quiet)
        strong = run(lbracket(100), quiet)
        (out / "stress_corner.png").write_bytes(corner_png(stiff, strong))
        for name, r in (("stiffest", stiff), ("lightest within the limit", strong)):
            print(name, r.summary())


if __name__ == "__main__":
    main()
