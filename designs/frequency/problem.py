"""What a frequency design is (:class:`Problem`) and how it runs (:class:`Settings`).

One problem describes both models of Musialski et al. 2016 §6.1: a *plate* (a bar cut from plate
along an outline — the built-in rectangle ``"bar"``, ``"fish"``, ``"star"`` or an outline file —
tuned by its thickness or by a deformation cage) and the *bell* (``shape="bell"``: a procedural
handbell tuned by its wall). Fields left at None take the model's own default, so switching
``shape`` between them switches material, targets and bounds too: aluminium plates tuned to A4
with marimba overtones, a bronze bell tuned to two locked pairs (D6 and F♯7).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field

from torchfem.errors import TorchFEMError

from ..config import (
    Config,
    Iterations,
    NonNegativeInt,
    PoissonRatio,
    PositiveFloat,
    PositiveInt,
    Seed,
    load_toml,
    resolve_file,
)

#: Aluminium: E = 69 GPa, ν = 0.33, ρ = 2700 kg/m³ (the plates' default).
ALUMINIUM = {"E": 69e9, "nu": 0.33, "density": 2700.0}
#: Bell bronze (80 % Cu, 20 % Sn): E = 105 GPa, ν = 0.34, ρ = 8600 kg/m³ (the bell's default).
BRONZE = {"E": 105e9, "nu": 0.34, "density": 8600.0}
#: Built-in shapes (anything else is an outline file).
SHAPES = ("bar", "fish", "star", "bell")

#: The values of the fields left at None, for plates and for the bell.
PLATE_DEFAULTS = {"targets": [440.0, 1760.0, 4400.0], "thickness": 0.01,
                  "bounds": [0.0015, 0.014], **ALUMINIUM}  # fmt: skip
BELL_DEFAULTS = {"targets": [1174.66, 1174.66, 2959.96, 2959.96], "thickness": 0.003,
                 "bounds": [0.001, 0.008], **BRONZE}  # fmt: skip

#: Two positive lengths (lo, hi) in metres.
Bounds = Annotated[list[PositiveFloat], Field(min_length=2, max_length=2)]


@dataclass(frozen=True)
class Problem(Config):
    """A bar, plate or bell to tune.

    Attributes
    ----------
    shape : ``"bar"`` (the rectangle length × width), ``"fish"``, ``"star"``, an outline file
        (.csv/.txt rows x y, or .svg; see outline_scale), or ``"bell"`` (the procedural handbell
        of height, mouth_radius, n_around, n_profile).
    targets : target frequencies in Hz of the first k counted modes, increasing (a locked pair
        repeats its value); default 440,1760,4400 for plates, 1174.66,1174.66,2959.96,2959.96
        for the bell.
    lock : pairs (i, i+1) of counted modes tuned as one tone (their mean to the target, their
        split to 0); default: every pair of neighbouring equal targets.
    modes : which modes count: ``"vertical"`` (vertical bending only, for outlines symmetric
        about y = 0) or ``"all"`` (every elastic mode in order); default vertical for the bar,
        all otherwise (the bell counts all).
    E : Young's modulus (Pa); default 69e9 (aluminium) for plates, 105e9 (bronze) for the bell.
    nu : Poisson's ratio; default 0.33 for plates, 0.34 for the bell.
    density : mass density (kg/m³); default 2700 for plates, 8600 for the bell.
    thickness : initial plate thickness, or the bell's initial wall (m); default 0.01 plates,
        0.003 bell.
    bounds : lo,hi bounds of the thickness (the bell's wall) in the soft clamp (m); default
        0.0015,0.014 plates, 0.001,0.008 bell.
    n_harmonics : design parameters with param thickness: manifold harmonics of the outline (the
        bell's outer surface).
    param : plates: ``"thickness"`` (the outline stays, the thickness varies) or ``"cage"``
        (constant thickness, the outline follows a cage of cage_points control points).
    length : length of the built-in bar and of the procedural outlines (m).
    width : width of the built-in bar (m).
    mesh_size : target triangle edge of plates (m); the bar uses a structured grid of this size.
    outline_scale : factor from an outline file's units to metres (0.001 for mm).
    cage_points : control points of the cage (2n − 3 parameters, fewer with modes vertical,
        which keeps the cage symmetric).
    cage_bound : largest cage-dof displacement, as a fraction of the mean cage edge.
    purity : with modes vertical, the z share of kinetic energy every counted mode keeps, while
        the other even modes below the last counted one keep at most 1 − purity (0.5 < purity <
        1; 0 turns it off): shortfalls join the residuals and keep the optimizer off veerings of
        bending with the longitudinal mode.
    height : bell: height from the mouth to the crown (m).
    mouth_radius : bell: radius of the mouth (m).
    n_around : bell: vertices per ring (its rotational symmetry order).
    n_profile : bell: rings from the crown to the mouth.
    """

    shape: str = "bar"
    targets: Annotated[list[PositiveFloat], Field(min_length=1)] | None = None
    lock: list[tuple[NonNegativeInt, NonNegativeInt]] | None = None
    modes: Literal["vertical", "all"] | None = None
    E: PositiveFloat | None = None
    nu: PoissonRatio | None = None
    density: PositiveFloat | None = None
    thickness: PositiveFloat | None = None
    bounds: Bounds | None = None
    n_harmonics: PositiveInt = 16
    param: Literal["thickness", "cage"] = "thickness"
    length: PositiveFloat = 0.24
    width: PositiveFloat = 0.04
    mesh_size: PositiveFloat = 0.01
    outline_scale: PositiveFloat = 1.0
    cage_points: Annotated[int, Field(ge=3)] = 9
    cage_bound: Annotated[float, Field(gt=0, lt=0.5)] = 0.3
    purity: Annotated[float, Field(ge=0, lt=1)] = 0.6
    height: PositiveFloat = 0.08
    mouth_radius: PositiveFloat = 0.05
    n_around: Annotated[int, Field(ge=6)] = 24
    n_profile: Annotated[int, Field(ge=2)] = 8

    @property
    def is_bell(self) -> bool:
        return self.shape == "bell"

    def resolved(self) -> Problem:
        """This problem with every None field set to the model's default (see the fields)."""
        return self.replace(**self._defaults())

    def _defaults(self) -> dict:
        """The values of the None fields."""
        base = BELL_DEFAULTS if self.is_bell else PLATE_DEFAULTS
        out = {k: v for k, v in base.items() if getattr(self, k) is None}
        if self.modes is None:
            out["modes"] = "vertical" if self.shape == "bar" else "all"
        if self.lock is None:
            t = self.targets if self.targets is not None else base["targets"]
            out["lock"] = [(i, i + 1) for i in range(len(t) - 1) if t[i] == t[i + 1]]
        return out

    def check(self) -> None:
        """The rules between fields, on the values the None fields stand for."""
        v = {**{k: getattr(self, k) for k in ("targets", "lock", "bounds", "thickness")},
             **self._defaults()}  # fmt: skip
        _check_targets(v["targets"], v["lock"])
        if self.shape not in SHAPES and not _is_file(self.shape):
            raise FileNotFoundError(f"shape file not found: {self.shape}")
        if self.is_bell and (self.param != "thickness" or self.modes == "vertical"):
            raise TorchFEMError(
                "the bell is tuned by its wall thickness with all modes counted: drop param = "
                "'cage' (--param cage) and modes = 'vertical' (--modes vertical)"
            )
        if not (self.purity == 0 or self.purity > 0.5):
            raise TorchFEMError(
                f"purity must lie in (0.5, 1), or be 0 to turn it off, got {self.purity!r}"
            )
        lo, hi = v["bounds"]
        if not lo < hi:
            raise TorchFEMError(f"bounds = {v['bounds']}: need lo < hi")
        if self.param == "thickness" and not lo < v["thickness"] < hi:
            what = "wall" if self.is_bell else "thickness"
            raise TorchFEMError(
                f"the initial {what} {v['thickness']:g} m must lie strictly inside the bounds "
                f"{v['bounds']}"
            )

    @classmethod
    def from_toml(cls, path) -> Problem:
        """Read a problem from a TOML file whose keys are the fields; an outline file named by
        ``shape`` is found relative to the TOML file."""
        data = resolve_file(load_toml(path), "shape", path, keep=SHAPES)
        return cls.from_dict(data, source=str(path))


def _is_file(name: str) -> bool:
    """Whether ``name`` is a file (False for names the file system refuses, e.g. too long)."""
    try:
        return Path(name).is_file()
    except OSError:
        return False


def _check_targets(targets, lock) -> None:
    """Increasing targets; locked pairs are neighbours with equal targets."""
    t = [float(v) for v in targets]
    for i, j in lock:
        if not (j == i + 1 < len(t)):
            raise TorchFEMError(
                f"lock pairs must be neighbouring mode indices below {len(t)}, got {(i, j)}"
            )
        if t[i] != t[j]:
            raise TorchFEMError(f"a locked pair needs equal targets, got {t[i]} and {t[j]}")
    locked = {j for _, j in lock}
    for a in range(1, len(t)):
        if t[a] <= t[a - 1] and a not in locked:
            raise TorchFEMError(
                f"targets must be increasing, got {t[a - 1]:g} then {t[a]:g} Hz "
                "(repeat a value only for a pair given in lock)"
            )


#: Settings that change neither the iterates nor the stopping rule's path: a checkpoint may be
#: resumed with other values of these (a larger evaluation budget included).
RESUMABLE = ("max_evals", "checkpoint_every", "progress", "sound")


@dataclass(frozen=True)
class Settings(Config):
    """How a frequency design runs and what it writes.

    Attributes
    ----------
    method : local optimizer: ``"lm"`` (Levenberg–Marquardt) or ``"qn"`` (BFGS).
    subspace : optimize in local subspaces (Musialski et al. 2016, §4.3); off: all parameters.
    tau : diagonal-dominance threshold below which the subspace is rebuilt (0 < tau < 1).
    tol : convergence: every frequency within this relative error of its target.
    max_evals : evaluation budget (the eigen-solves with their Jacobian).
    start : initial parameters: ``"zero"`` (the uniform start) or ``"random"`` (uniform in
        ±start_amplitude).
    start_amplitude : half-width of the random start (m per parameter).
    seed : random seed of the random start (default 0).
    extra_modes : spare modes computed beyond the counted ones (whole clusters, classification);
        default 8 for plates, 4 for the bell.
    checkpoint_every : save OUT/checkpoint.pt every this many outer iterations (steps in the full
        space); 0: only when stopped by SIGINT/SIGTERM, and at the end. Needs an output directory.
    progress : show a progress bar on stderr.
    sound : write spectrum.png and the struck sound sound.wav beside spectrum.json.
    """

    method: Literal["lm", "qn"] = "lm"
    subspace: bool = True
    tau: Annotated[float, Field(gt=0, lt=1)] = 0.75
    tol: PositiveFloat = 1e-3
    max_evals: Iterations = 200
    start: Literal["zero", "random"] = "zero"
    start_amplitude: PositiveFloat = 0.002
    seed: Seed | None = None
    extra_modes: NonNegativeInt | None = None
    checkpoint_every: NonNegativeInt = 1
    progress: bool = True
    sound: bool = True

    def spare_modes(self, problem: Problem) -> int:
        """``extra_modes``, or the model's default."""
        if self.extra_modes is not None:
            return self.extra_modes
        return 4 if problem.is_bell else 8

    def identity(self) -> dict:
        """The settings a checkpoint must agree on (all but :data:`RESUMABLE`)."""
        return {k: v for k, v in self.to_dict().items() if k not in RESUMABLE}
