"""``torchfem run compliance``: classic minimum-compliance topology optimization (SIMP)."""

from __future__ import annotations

from .method import DesignCommand

COMMAND = DesignCommand(
    name="compliance",
    module="designs.compliance",
    help="minimum-compliance topology optimization (MBB, cantilever, L-bracket, bridge)",
    description="Optimize densities for minimum compliance under a volume bound (SIMP, density "
    "or sensitivity filter, OC / MMA / GCMMA). Start from a built-in --problem or --config "
    "FILE.toml (see docs/compliance.md); options given here override the problem's values.",
    builtins=("mbb", "cantilever", "lbracket", "bridge"),
    default="mbb",
    sizes=("nelx", "nely", "nelz"),
    skip=("name", "shape", "loads", "supports", "passive", "case_weights"),
    report=lambda result, args: {
        "problem": result.problem.name,
        "shape": result.problem.shape,
        **result.summary(),
        "history": result.history["compliance"],
    },
)
