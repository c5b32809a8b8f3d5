"""Microstructure databases: voxel cells with their homogenized properties (Zhu et al. 2017, §5).

A :class:`Database` holds periodic voxel cells (``voxels``, phase 1 where True), their property
vectors ``p = [density, constants…]`` in a gamut's order
(:data:`~designs.twoscale.gamut.CONSTANTS_2D`), the base materials, and the provenance of every
cell: how it was made (``"random"``, ``"resampled"`` by the stochastic step, ``"continuous"``
by inverse homogenization) and in which sampling cycle.
:func:`~designs.twoscale.sampling.build_database` makes one; :func:`load_database` reads a file
or the shipped ``"2d-cubic"`` database.

Files are ``.npz`` (NumPy, no pickles), written atomically (a temporary file, then a rename):
``voxels`` packed to bits (``voxels_shape`` beside them), ``properties`` float64,
``origin`` int8 codes (:data:`ORIGINS`), ``cycle`` int16, ``materials``, ``nu``, ``symmetry``,
``info`` (JSON: the settings, the cycles' history, timings) and ``format_version``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from torchfem.errors import TorchFEMError

from .gamut import CONSTANTS_2D

__all__ = ["ORIGINS", "SHIPPED", "VOID_E", "Database", "load_database", "parse_materials"]

FORMAT_VERSION = 1
ORIGINS = ("random", "resampled", "continuous")
VOID_E = 1e-9  # the void phase's modulus relative to the stiffest material (as homogenize's)
DATA = Path(__file__).parent / "data"
SHIPPED = {"2d-cubic": DATA / "2d_cubic.npz"}


def parse_materials(spec) -> tuple[float, float]:
    """Moduli (soft, stiff) of two base materials relative to the stiffer one from ``"void,1"``,
    ``"0.001,1"`` or a pair; ``void`` is :data:`VOID_E`.

    Examples
    --------
    >>> parse_materials("void,1"), parse_materials("1e-3,1")
    ((1e-09, 1.0), (0.001, 1.0))
    """
    parts = spec.split(",") if isinstance(spec, str) else list(spec)
    if len(parts) != 2:
        raise TorchFEMError(f"materials are two moduli 'soft,stiff' (e.g. void,1), got {spec!r}")
    values = []
    for v in parts:
        if isinstance(v, str) and v.strip().lower() == "void":
            values.append(None)
            continue
        try:
            values.append(float(v))
        except (TypeError, ValueError):
            raise TorchFEMError(f"material modulus {v!r} is not a number or 'void'") from None
    soft, stiff = values
    if stiff is None or not (np.isfinite(stiff) and stiff > 0):
        raise TorchFEMError(f"the stiff material needs a positive modulus, got {parts[1]!r}")
    soft = VOID_E * stiff if soft is None else soft
    if not (np.isfinite(soft) and 0 < soft < stiff):
        raise TorchFEMError(
            f"the soft material's modulus must lie in (0, {stiff:g}) (or be 'void'), got {soft:g}"
        )
    return soft / stiff, 1.0


def write_npz(path, arrays: dict) -> Path:
    """Write ``arrays`` as a compressed ``.npz`` at ``path`` atomically (temporary, rename)."""
    from torchfem.io import atomic_path

    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez_compressed(f, **arrays)
    return Path(path)


@dataclass(frozen=True, eq=False)
class Database:
    """Periodic voxel microstructures and their homogenized properties.

    Attributes
    ----------
    voxels : (n, r, r) bool, ``[ix, iy]``: True where the stiff material is.
    properties : (n, k) float64, ``p = [density, constants…]`` in the order of ``names``;
        moduli relative to the stiff material (E₀ = 1); density is its volume fraction.
    symmetry : the constants' symmetry class (``"cubic"``: ``E, nu, G``).
    materials : (soft, stiff) moduli relative to the stiff one; soft = :data:`VOID_E` is void.
    nu : the base materials' Poisson ratio (both phases).
    origin : (n,) int8 index into :data:`ORIGINS`, how each cell was made.
    cycle : (n,) int16, the sampling cycle that made it (0: the initial random population).
    info : JSON-able settings, per-cycle history and timings of the run that built it.

    Examples
    --------
    >>> db = load_database("2d-cubic")
    >>> db.names, db.voxels.shape[1:], db.is_void
    (('density', 'E', 'nu', 'G'), (16, 16), True)
    """

    voxels: np.ndarray = field(repr=False)
    properties: np.ndarray = field(repr=False)
    symmetry: str = "cubic"
    materials: tuple[float, float] = (VOID_E, 1.0)
    nu: float = 0.3
    origin: np.ndarray | None = field(default=None, repr=False)
    cycle: np.ndarray | None = field(default=None, repr=False)
    info: dict = field(default_factory=dict, repr=False)

    def __post_init__(self):
        vox = np.asarray(self.voxels)
        if vox.dtype != bool:
            if vox.size and (vox.min() < 0 or vox.max() > 1):
                raise TorchFEMError("voxels must be bool or solid fractions in [0, 1]")
            vox = vox >= 0.5
        if vox.ndim != 3 or vox.shape[1] != vox.shape[2]:
            raise TorchFEMError(f"voxels must be (n, r, r), got shape {vox.shape}")
        if self.symmetry not in CONSTANTS_2D:
            raise TorchFEMError(
                f"symmetry must be one of {sorted(CONSTANTS_2D)}, got {self.symmetry!r}"
            )
        k = 1 + len(CONSTANTS_2D[self.symmetry])
        props = np.asarray(self.properties, dtype=np.float64)
        if props.shape != (len(vox), k):
            raise TorchFEMError(
                f"{len(vox)} cells of a {self.symmetry} database need properties of shape "
                f"({len(vox)}, {k}), got {props.shape}"
            )
        if not np.isfinite(props).all():
            raise TorchFEMError("properties contain NaN or inf")
        n = len(vox)
        origin = np.zeros(n, np.int8) if self.origin is None else np.asarray(self.origin)
        cycle = np.zeros(n, np.int16) if self.cycle is None else np.asarray(self.cycle)
        if origin.shape != (n,) or cycle.shape != (n,):
            raise TorchFEMError(f"origin and cycle need shape ({n},)")
        if n and (origin.min() < 0 or origin.max() >= len(ORIGINS)):
            raise TorchFEMError(f"origin codes index {ORIGINS}")
        soft, stiff = (float(v) for v in self.materials)
        for name, value in (
            ("voxels", vox),
            ("properties", props),
            ("origin", origin.astype(np.int8)),
            ("cycle", cycle.astype(np.int16)),
        ):
            value.setflags(write=False)
            object.__setattr__(self, name, value)
        object.__setattr__(self, "materials", (soft, stiff))
        object.__setattr__(self, "nu", float(self.nu))

    # ------------------------------------------------------------------------- views
    def __len__(self) -> int:
        return len(self.voxels)

    @property
    def names(self) -> tuple[str, ...]:
        return ("density", *CONSTANTS_2D[self.symmetry])

    @property
    def resolution(self) -> int:
        return self.voxels.shape[1]

    @property
    def is_void(self) -> bool:
        """Whether the soft phase is void (one material and void)."""
        return self.materials[0] <= 10 * VOID_E

    @property
    def provenance(self) -> dict:
        """How each cell was made: ``{"origin": (n,) str, "cycle": (n,) int}``."""
        return {"origin": np.asarray(ORIGINS)[self.origin], "cycle": self.cycle}

    @property
    def box(self) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) of the properties: the normalization of :meth:`nearest`."""
        return self.properties.min(0), self.properties.max(0)

    def normalize(self, p) -> np.ndarray:
        lo, hi = self.box
        return (np.asarray(p, dtype=np.float64) - lo) / np.where(hi > lo, hi - lo, 1.0)

    def nearest(self, p, k: int = 1, return_distance: bool = False):
        """Indices (m, k) of the k cells nearest each row of ``p`` (m, n_properties), in the
        normalized distance (each property scaled by the database's range); with
        ``return_distance`` also those distances (m, k).

        Examples
        --------
        >>> db = load_database("2d-cubic")
        >>> int(db.nearest(db.properties[7:8], 1)[0, 0])
        7
        """
        if hasattr(p, "detach"):  # a torch tensor, on any device
            p = p.detach().cpu().numpy()
        q = np.asarray(p, dtype=np.float64)
        q = q.reshape(-1, self.properties.shape[1])
        k = int(k)
        if not 1 <= k <= len(self):
            raise TorchFEMError(f"k must lie in [1, {len(self)}], got {k}")
        d, i = _tree(self).query(self.normalize(q), k=k)
        d, i = np.asarray(d).reshape(len(q), k), np.asarray(i, dtype=np.int64).reshape(len(q), k)
        return (i, d) if return_distance else i

    def subset(self, index) -> Database:
        """The cells ``index`` (an index array or a boolean mask) as a new database."""
        return Database(
            self.voxels[index], self.properties[index], self.symmetry, self.materials, self.nu,
            self.origin[index], self.cycle[index], dict(self.info),
        )  # fmt: skip

    # ------------------------------------------------------------------------- files
    def arrays(self) -> dict:
        n, r = len(self), self.resolution
        return {
            "format_version": np.array(FORMAT_VERSION),
            "voxels": np.packbits(self.voxels.reshape(n, r * r), axis=1),
            "voxels_shape": np.array(self.voxels.shape),
            "properties": self.properties,
            "symmetry": np.array(self.symmetry),
            "materials": np.array(self.materials, dtype=np.float64),
            "nu": np.array(self.nu),
            "origin": self.origin,
            "cycle": self.cycle,
            "info": np.array(json.dumps(self.info)),
        }

    def save(self, path, gamut=None) -> Path:
        """Write the database (and, when given, a :class:`~designs.twoscale.sdf.GamutSDF`
        beside it) as ``.npz``, atomically."""
        arrays = self.arrays()
        if gamut is not None:
            arrays.update(gamut.arrays())
        return write_npz(path, arrays)

    @classmethod
    def load(cls, path) -> Database:
        """Read a file written by :meth:`save`."""
        path = Path(path)
        if not path.is_file():
            raise TorchFEMError(f"{path}: no such database file")
        try:
            with np.load(path, allow_pickle=False) as data:
                version = int(data["format_version"])
                if version > FORMAT_VERSION:
                    raise TorchFEMError(
                        f"{path}: database format {version} is newer than {FORMAT_VERSION}"
                    )
                shape = tuple(int(v) for v in data["voxels_shape"])
                bits = np.unpackbits(data["voxels"], axis=1, count=shape[1] * shape[2])
                return cls(
                    bits.astype(bool).reshape(shape),
                    data["properties"],
                    str(data["symmetry"]),
                    tuple(float(v) for v in data["materials"]),
                    float(data["nu"]),
                    data["origin"],
                    data["cycle"],
                    json.loads(str(data["info"])),
                )
        except TorchFEMError:
            raise
        except (OSError, ValueError, KeyError, IndexError, TypeError) as exc:
            raise TorchFEMError(f"{path}: not a database .npz file ({exc})") from None


def _tree(db: Database):
    """A KD-tree of the database's normalized properties, built once per database object."""
    tree = db.__dict__.get("_tree")
    if tree is None:
        from scipy.spatial import cKDTree

        tree = cKDTree(db.normalize(db.properties))
        object.__setattr__(db, "_tree", tree)
    return tree


@lru_cache(maxsize=4)
def _shipped(name: str) -> Database:
    return Database.load(SHIPPED[name])


def load_database(name_or_path) -> Database:
    """A shipped database by name (``"2d-cubic"``: 16² square-symmetric cells of one material
    and void) or a database ``.npz`` file.

    Examples
    --------
    >>> db = load_database("2d-cubic")
    >>> bool((db.properties[:, 0] == db.voxels.mean(axis=(1, 2))).all())
    True
    """
    name = str(name_or_path)
    if name in SHIPPED:
        return _shipped(name)
    if not Path(name).is_file():
        raise TorchFEMError(
            f"{name!r} is neither a shipped database ({', '.join(SHIPPED)}) nor a file"
        )
    return Database.load(name)
