"""``torchfem run stress``: stress-constrained topology optimization (PolyStress's L-bracket;
compliance with a stress limit, local or aggregated)."""

from __future__ import annotations

from .method import DesignCommand

COMMAND = DesignCommand(
    name="stress",
    module="designs.stress",
    help="stress-constrained topology optimization (L-bracket, L-shape)",
    description="The least volume whose von Mises stress stays under --sigma-allow in every "
    "cell (local constraints by an augmented Lagrangian, PolyStress), the least maximum stress "
    "at --volfrac (--formulation stress, by bisection on the limit), or the least compliance "
    "at --volfrac with a stress limit (--formulation compliance; --method local-al, pnorm or "
    "ks). The final design is thresholded and checked by a fresh solve. Start from "
    "a built-in --problem or a problem TOML file (see docs/stress.md); options given here "
    "override the problem's values.",
    builtins=("lbracket", "lshape"),
    problem_files=True,
    default="lbracket",
    sizes=("nelx", "nelz"),
    skip=("name", "shape", "loads", "supports", "passive", "outside"),
    report=lambda result, args: {"problem": result.problem.name, **result.summary()},
)
