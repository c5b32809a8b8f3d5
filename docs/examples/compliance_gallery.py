"""L-bracket and bridge with ``designs.compliance``: the pictures of docs/compliance.md.

Run ``python docs/examples/compliance_gallery.py [OUT]`` (default ``out/gallery``); each design's
result directory (result.json/npz, design.png, convergence.png) is written under OUT.
``TORCHFEM_EXAMPLE_SMALL=1`` runs small grids for a quick check.
"""

import os
import sys
from pathlib import Path

from designs.compliance import bridge, lbracket, run

small = bool(os.environ.get("TORCHFEM_EXAMPLE_SMALL"))
out = Path(sys.argv[1]) if len(sys.argv) > 1 else Path("out/gallery")
problems = {
    "lbracket": lbracket(20, 20, max_iter=10) if small else lbracket(80, 80),
    # one half of the symmetric bridge is optimized (paper 001 §5.2)
    "bridge": bridge(40, 12, max_iter=10, symmetry=["x"])
    if small
    else bridge(120, 40, symmetry=["x"], filter="density"),
}
for name, problem in problems.items():
    result = run(problem, out=out / name)
    summary = result.summary()
    print(f"{name}: {summary['iterations']} iterations, c = {summary['compliance']:.4f}")
