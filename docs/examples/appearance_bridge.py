"""A bridge that looks like an exemplar pattern (Martínez et al. 2015, Figs. 1 and 3).

Minimize the appearance energy of the "cells" exemplar under C <= 1.2 C_opt and V <= 35 %,
then write the result directory, the panel PNG (exemplar | C_opt shape | result) and the laser-cut
SVG/DXF. Run it as ``python docs/examples/appearance_bridge.py``; with
``TORCHFEM_EXAMPLE_SMALL=1`` it runs a reduced problem in well under a minute, and
``TORCHFEM_EXAMPLE_OUT=DIR`` picks the output folder (default ``out/appearance_bridge``).
"""

import os
from pathlib import Path

from designs import appearance

SMALL = os.environ.get("TORCHFEM_EXAMPLE_SMALL") == "1"
OUT = Path(os.environ.get("TORCHFEM_EXAMPLE_OUT", "out/appearance_bridge"))
EXEMPLAR = "cells"  # or grid, sponge, web, or the path of an image

if SMALL:  # 48x24 cells, N = 5 neighbourhoods, short iteration caps
    problem = appearance.builtin(
        "bridge", nelx=48, nely=24, exemplar=EXEMPLAR, exemplar_size=64, exemplar_feature=10
    )
    settings = appearance.Settings(
        alpha=1.2, delta=2, iterations=[12, 6, 3], copt_iterations=[30, 15, 8]
    )
else:  # 160x80 cells, N = 15, the paper's caps 40/20/10
    problem = appearance.builtin("bridge", exemplar=EXEMPLAR, exemplar_feature=24)
    settings = appearance.Settings(alpha=1.2)

result = appearance.run(problem, settings, out=OUT)
print(
    f"C/C_opt = {result.compliance_ratio:.4f} (alpha {settings.alpha}), "
    f"A = {result.appearance_energy:.5g} (C_opt shape: {result.appearance_energy_c_opt:.5g}), "
    f"V = {result.volume_fraction:.3f}, iterations {result.iterations_per_level}, "
    f"{result.timings['total_s']:.1f} s"
)
print("wrote", ", ".join(sorted(result.files)))
