"""How a material-design problem is solved and what the run writes."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

from pydantic import Field

from torchfem.errors import TorchFEMError

from ..config import (
    Config,
    Iterations,
    IterationsOrZero,
    NonNegativeFloat,
    NonNegativeInt,
    PositiveFloat,
)

#: Settings that change neither the iterates nor the stopping rule's path: a checkpoint may be
#: resumed with other values of these (a larger iteration cap included).
RESUMABLE = (
    "max_iterations",
    "l2_iterations",
    "region_tol",
    "palette",
    "checkpoint_every",
    "progress",
    "vtu",
    "stl",
)


@dataclass(frozen=True)
class Settings(Config):
    """Optimizer, solver, checkpoint and output settings.

    Attributes
    ----------
    max_iterations : ADMM iterations (L0).
    inner_iterations : L-BFGS-B iterations per E-step (L0), warm-started from the last E.
    l2_iterations : L-BFGS-B iterations of the L2 problem.
    eps_abs, eps_rel : Boyd et al.'s absolute and relative residual tolerances (the paper's
        1e-2 and 1e-3), on the scaled variable.
    stationarity : beyond Boyd's residuals, ADMM stops only when the projected gradient of the
        Lagrangian in x is below this fraction of the fidelity's projected gradient at the start
        (the E-step is inexact, so small residuals alone can stop ADMM before the data are fit).
    patience : stop after this many ADMM iterations without a new best of
        max(‖r‖/ε_pri, ‖s‖/ε_dual, stationarity ratio) (the paper's "long plateau").
    min_iterations : ADMM iterations before the residual test may stop the run.
    penalty_growth : L0 only: r_p is multiplied by this after an ADMM iteration whose primal
        residual ratio ‖r‖/ε_pri exceeds ``penalty_balance`` times the dual one ‖s‖/ε_dual
        (residual balancing, Boyd et al. 2011 §3.4.1); 1 keeps the paper's fixed r_p. None
        (default): 2 when the problem states its noise level (``Problem.noise``), else 1.
        Without it noisy data keep the ties D x = P unenforced and ADMM runs to its iteration
        cap; on noise-free data the fixed r_p converges as well and to fewer regions (the
        growing r_p lowers the threshold 2μ/r_p: on the 812-hex figure 38 regions at ε_u
        2.4 % against 21 at 1.35 %).
    penalty_balance : the residual ratio above which r_p grows.
    penalty_max : r_p grows to at most this multiple of the problem's r_p.
    gtol : L-BFGS-B projected-gradient tolerance.
    refit_iterations : L0 only, beyond the paper: after ADMM, fix the regions (the components of
        the pairs with P_ij = 0) and refit one modulus per region to the data alone with this many
        L-BFGS-B iterations (0: off). It removes the bias of the penalty terms (like refitting a
        sparse support) and makes E exactly piecewise constant.
    min_region : L0 only, beyond the paper: before the refit, regions with fewer cells than this
        fraction of all cells are merged, smallest first, into the face-adjacent region of the
        closest mean modulus (0: off). Ill-posed data leave many specks of a few cells next to
        the observed vertices; a printer cannot make them, and merging them costs little fit.
    region_tol : equality tolerance of the quantization report, relative to E_ref.
    palette : printable moduli (Pa) to snap to after the run (none: no snapping).
    backend : linear solver: ``"default"`` (the direct PARDISO path on the CPU, see
        designs.material.direct) or a torchfem.linalg backend name for every evaluation.
    checkpoint_every : save OUT/checkpoint.pt every this many ADMM iterations (L2: L-BFGS-B
        iterations); 0: only when stopped by SIGINT/SIGTERM, and at the end. Needs an output
        directory.
    progress : show a progress bar on stderr.
    vtu : write material.vtu (E, regions and displacements for ParaView) into the output
        directory.
    stl : also write region_<k>.stl, one closed surface per material region (mm for meshes in m
        or cm).
    """

    max_iterations: Iterations = 300
    inner_iterations: Iterations = 30
    l2_iterations: Iterations = 1000
    eps_abs: PositiveFloat = 1e-2
    eps_rel: NonNegativeFloat = 1e-3
    stationarity: PositiveFloat = 0.05
    patience: Iterations = 30
    min_iterations: IterationsOrZero = 2
    penalty_growth: Annotated[float, Field(ge=1, le=10)] | None = None
    penalty_balance: PositiveFloat = 10.0
    penalty_max: Annotated[float, Field(ge=1)] = 1e4
    gtol: NonNegativeFloat = 1e-12
    refit_iterations: IterationsOrZero = 30
    min_region: Annotated[float, Field(ge=0, lt=1)] = 0.01
    region_tol: PositiveFloat = 1e-2
    palette: tuple[PositiveFloat, ...] | None = None
    backend: str = "default"
    checkpoint_every: NonNegativeInt = 1
    progress: bool = True
    vtu: bool = True
    stl: bool = False

    def check(self) -> None:
        from torchfem.linalg import backend_names

        names = ["default", *backend_names()]  # whether it loads here is checked when it runs
        if self.backend not in names:
            raise TorchFEMError(f"backend = {self.backend!r}: choose one of {', '.join(names)}")
        if self.palette is not None and len(self.palette) == 0:
            raise TorchFEMError("palette = []: give at least one modulus, or leave it out")

    def identity(self) -> dict:
        """The settings a checkpoint must agree on (all but :data:`RESUMABLE`)."""
        return {k: v for k, v in self.to_dict().items() if k not in RESUMABLE}
