"""``torchfem run twoscale``: two-scale topology optimization in microstructure property space
(Zhu et al. 2017): the Fig. 8 cantilever, the Fig. 10 S-beam, or a problem TOML file."""

from __future__ import annotations

from .method import DesignCommand


def _report(result, args) -> dict:
    s = result.summary()
    keys = ("objective", "max_phi", "mismatch_before", "mismatch_after", "voxels")
    return {
        "problem": result.problem.name,
        **{k: s[k] for k in keys},
        "time_s": s["time_s"],
        **{k: v for k, v in s.items() if k not in keys and k != "time_s"},
    }


COMMAND = DesignCommand(
    name="twoscale",
    module="designs.twoscale",
    help="two-scale topology optimization with microstructures (cantilever, beam-s)",
    description="Optimize every macro cell's properties p = [density, constants] inside a "
    "microstructure gamut Phi(p) <= 0 (--gamut 2d-cubic: the shipped cubic database; analytic: "
    "E <= rho^q E0; or a database .npz) for the least compliance at a mass (--problem "
    "cantilever, Fig. 8) or for target displacements (beam-s, Fig. 10, a beam that bends into "
    "an S under tension), then map the cells back to the database's microstructures with "
    "boundary-mismatch tiling and write the full-resolution model as one STL per material "
    "(see docs/twoscale.md). Options given here override the problem's values.",
    builtins=("cantilever", "beam-s"),
    problem_files=True,
    default="cantilever",
    sizes=("nelx", "nely"),
    skip=("name", "shape", "loads", "supports", "targets"),
    report=_report,
)
