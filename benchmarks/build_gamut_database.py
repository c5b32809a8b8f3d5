"""Build the shipped 2D cubic microstructure database, designs/twoscale/data/2d_cubic.npz.

    .venv/bin/python benchmarks/build_gamut_database.py [--out PATH] [--cycles N] ...

16² square-symmetric cells of one material (E = 1, ν = 0.3) and void, by the discrete–continuous
sampling of Zhu et al. 2017 §5 (designs.twoscale.sampling). The same as
``torchfem gamut build --dim 2 --symmetry cubic --materials void,1 ...`` with these settings.
Prints the per-cycle history and the totals (docs/gamut.md quotes them).
"""

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")  # many tiny factorizations: threads only contend

import argparse  # noqa: E402
import json  # noqa: E402
from pathlib import Path  # noqa: E402

SHIPPED = dict(initial=1500, samples=700, continuous=32, mma_steps=40, cycles=20, tol=0.005, seed=0)


def main():
    from designs.twoscale.database import SHIPPED as NAMES
    from designs.twoscale.sampling import build_database

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(NAMES["2d-cubic"]))
    for key, value in SHIPPED.items():
        ap.add_argument(f"--{key.replace('_', '-')}", type=type(value), default=value)
    args = ap.parse_args()
    options = {k: getattr(args, k) for k in SHIPPED}
    db = build_database(**options, progress=True, callback=lambda r: print(json.dumps(r)))
    path = db.save(args.out)
    totals = {
        "cells": len(db),
        "homogenized": db.info["homogenized"],
        "seconds": round(db.info["seconds"], 1),
        "cycles": len(db.info["history"]) - 1,
        "bytes": Path(path).stat().st_size,
        "out": str(path),
    }
    print(json.dumps(totals))


if __name__ == "__main__":
    main()
