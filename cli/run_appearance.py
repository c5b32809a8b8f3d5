"""``torchfem run appearance``: structure and appearance optimization by exemplar (Martínez et
al. 2015)."""

from __future__ import annotations

from .method import DesignCommand

COMMAND = DesignCommand(
    name="appearance",
    module="designs.appearance",
    help="a rigid shape that resembles an exemplar pattern (C <= alpha * C_opt)",
    description="Minimize the appearance energy of an exemplar (--exemplar cells, grid, sponge, "
    "web or an image file) under C <= alpha * C_opt and volume bounds (Martinez et al. 2015). "
    "Start from a built-in --problem or --config FILE.toml (see docs/appearance.md); options "
    "given here override the problem's values. Writes a result directory with panel.png, "
    "shape.svg and shape.dxf.",
    builtins=("bridge", "bridge_symmetric", "shelf", "phone_stand", "arch_selfweight"),
    default="bridge",
    sizes=("nelx", "nely"),
    skip=("name", "shape", "supports", "loads", "passive"),
    report=lambda result, args: {
        "problem": result.problem.name,
        "shape": result.problem.shape,
        **result.summary(),
    },
)
