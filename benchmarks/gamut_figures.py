"""The picture of docs/gamut.md: the shipped 2D cubic database's gamut (the paper's Figs. 3, 6, 7).

python benchmarks/gamut_figures.py [--database 2d-cubic] [--out docs/images]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from designs.twoscale.database import load_database  # noqa: E402
from designs.twoscale.plots import gamut_png  # noqa: E402
from designs.twoscale.sdf import load_gamut  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--database", default="2d-cubic")
    ap.add_argument("--out", default="docs/images")
    args = ap.parse_args()
    db, gamut = load_database(args.database), load_gamut(args.database)
    print(gamut_png(db, Path(args.out) / "gamut_2d_cubic.png", gamut))


if __name__ == "__main__":
    main()
