"""L-bracket and bridge with ``designs.compliance``: the pictures of docs/compliance.md.

Run ``python docs/examples/compliance_gallery.py``; each design's result directory (result.json/npz,
design.png, convergence.png) is written under ``TORCHFEM_EXAMPLE_OUT`` (default ``out/gallery``).
``TORCHFEM_EXAMPLE_SMALL=1`` runs small grids for a quick check.
"""

import os
from pathlib import Path

from designs.compliance import bridge, lbracket, run

SMALL = os.environ.get("TORCHFEM_EXAMPLE_SMALL") == "1"
OUT = Path(os.environ.get("TORCHFEM_EXAMPLE_OUT", "out/gallery"))
problems = {
    "lbracket": lbracket(20, 20, max_iter=10) if SMALL else lbracket(80, 80),
    # one half of the symmetric bridge is optimized (paper 001 §5.2)
    "bridge": bridge(40, 12, max_iter=10, symmetry=["x"])
    if SMALL
    else bridge(120, 40, symmetry=["x"], filter="density"),
}
for name, problem in problems.items():
    result = run(problem, out=OUT / name)
    summary = result.summary()
    print(f"{name}: {summary['iterations']} iterations, c = {summary['compliance']:.4f}")
