"""``torchfem run material``: per-element Young's moduli from force–displacement pairs (L0/L2)."""

from __future__ import annotations

from .method import DesignCommand

COMMAND = DesignCommand(
    name="material",
    module="designs.material",
    help="material design from force-displacement pairs (L0 or L2 regularization)",
    description="Find per-element Young's moduli of a hex mesh so that the simulated "
    "displacements match the targets (Li & Zheng 2022). Start from a built-in --problem (the "
    "paper's bar, or a figure --height cells high) or --config FILE.toml (see "
    "docs/material.md); options given here override the problem's values.",
    builtins=("bar", "figure"),
    default="bar",
    sizes=("extra_sets", "height"),
    skip=("name", "length_unit"),
)
