"""``torchfem run shape-edit``: the least domain scaling of a tet mesh that brings its von Mises
stress under a threshold (paper 004), checked by a fresh solve of the edited mesh."""

from __future__ import annotations

import numpy as np

from .output import emit

HELP = "stress-reducing shape edits of a tet mesh (domain scaling, paper 004)"
DESCRIPTION = (
    "Mesh a closed surface (STL/OBJ/PLY/OFF) with quadratic tets, or read a tet mesh (.vtu, "
    ".msh), cut it into domains, and find the per-domain cross-section scaling that brings "
    "the maximum vertex von Mises stress under --threshold-mpa while changing the shape as "
    "little as possible (SQP). The result is checked by a fresh assembly and solve of the "
    "edited mesh. PLA by default (E 2.3 GPa, nu 0.35, 1300 kg/m3, gravity on). Units: metres, "
    "newtons. Writes OUT/edited.stl, edited.vtu, stress.png, result.json."
)


def register(sub) -> None:
    p = sub.add_parser("shape-edit", help=HELP, description=DESCRIPTION)
    p.set_defaults(func=run)
    src = p.add_argument_group("shape")
    src.add_argument("--problem", choices=("opener", "bird"), help="a built-in set-up")
    src.add_argument("--mesh", help="a closed surface or a tet mesh file")
    src.add_argument("--edge-length", type=float, metavar="M", help="tet size when meshing (m)")
    src.add_argument(
        "--domains",
        help="PATH (a label per cell: .npy or text) or planes:AXIS=VALUE,...[,blend=M] "
        "(cuts normal to x, y or z), e.g. planes:x=0.05,x=0.08",
    )
    bc = p.add_argument_group("supports and loads (with --mesh)")
    bc.add_argument(
        "--fix",
        action="append",
        metavar="LO:HI",
        help="clamp the nodes in a box, e.g. --fix=-inf,-inf,-inf:0.001,inf,inf (write the = "
        "when the box starts with a minus)",
    )
    bc.add_argument("--load", action="append", metavar="LO:HI:FX,FY,FZ",
                    help="a total force (N) spread over the nodes in a box")  # fmt: skip
    mat = p.add_argument_group("material and optimization")
    mat.add_argument("--threshold-mpa", type=float, default=55.0, help="von Mises limit (MPa)")
    mat.add_argument("--young-gpa", type=float, default=2.3, help="Young's modulus (GPa)")
    mat.add_argument("--poisson", type=float, default=0.35, help="Poisson's ratio")
    mat.add_argument("--density", type=float, default=1300.0, help="kg/m3 (0: no self-weight)")
    mat.add_argument("--max-iter", type=int, default=10, help="SQP iterations")
    run_ = p.add_argument_group("run")
    run_.add_argument("--out", required=True, help="result directory")
    run_.add_argument("--json", action="store_true", help="print one JSON object on stdout")


def _triple(text: str, what: str):
    from torchfem.errors import TorchFEMError

    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise TorchFEMError(f"{what}: {text!r} is not three comma-separated numbers") from None
    if len(values) != 3 or any(np.isnan(values)):
        raise TorchFEMError(f"{what}: {text!r} is not three comma-separated numbers")
    return np.array(values)


def _box(text: str, what: str):
    from torchfem.errors import TorchFEMError

    parts = text.split(":")
    if len(parts) != 2:
        raise TorchFEMError(f"{what}: {text!r} is not LO:HI (two comma triples)")
    lo, hi = _triple(parts[0], what), _triple(parts[1], what)
    if (lo > hi).any():
        raise TorchFEMError(f"{what}: the box {text!r} has LO > HI")
    return lo, hi


def _inside(x, lo, hi):
    """Which of the points ``x`` (n, 3) lie in the box [lo, hi]."""
    import torch

    return ((x >= torch.as_tensor(lo)) & (x <= torch.as_tensor(hi))).all(1)


def _domains(mesh, spec: str):
    from designs.shapeedit import Domains
    from torchfem.errors import TorchFEMError

    if spec.startswith("planes:"):
        planes, blend = [], None
        for item in spec[len("planes:") :].split(","):
            key, _, value = item.partition("=")
            key = key.strip().lower()
            try:
                number = float(value)
            except ValueError:
                raise TorchFEMError(f"--domains: {item!r} is not AXIS=NUMBER") from None
            if key == "blend":
                blend = number
            elif key in ("x", "y", "z"):
                axis = "xyz".index(key)
                point = np.zeros(3)
                point[axis] = number
                planes.append((point, np.eye(3)[axis]))
            else:
                raise TorchFEMError(f"--domains: {item!r}: use x=, y=, z= or blend=")
        return Domains.from_planes(mesh, planes, blend=blend)
    from pathlib import Path

    path = Path(spec)
    if not path.is_file():
        raise TorchFEMError(f"--domains: no such file {spec!r} (or give planes:x=...)")
    try:
        labels = np.load(path) if path.suffix == ".npy" else np.loadtxt(path, dtype=np.int64)
    except (ValueError, OSError) as exc:
        raise TorchFEMError(f"--domains: cannot read labels from {spec!r}: {exc}") from None
    return Domains.from_labels(mesh, np.asarray(labels).astype(np.int64).reshape(-1))


def _setup(args):
    from designs.shapeedit.problems import builtin
    from torchfem import Elasticity
    from torchfem.errors import TorchFEMError
    from torchfem.materials import Isotropic

    if args.problem and args.mesh:
        raise TorchFEMError("give --problem or --mesh, not both")
    if not args.problem and not args.mesh:
        raise TorchFEMError("give --problem opener|bird or --mesh PATH")
    if args.edge_length is not None and not args.edge_length > 0:
        raise TorchFEMError(f"--edge-length must be > 0, got {args.edge_length}")
    if not (args.young_gpa > 0 and -1 < args.poisson < 0.5):
        raise TorchFEMError("--young-gpa must be > 0 and --poisson in (-1, 0.5)")
    material = Isotropic(args.young_gpa * 1e9, args.poisson)
    if args.problem:
        if args.fix or args.load or args.domains:
            raise TorchFEMError(
                "--fix, --load and --domains go with --mesh (a built-in has its own)"
            )
        setup = builtin(args.problem, edge_length=args.edge_length, material=material)
        return setup.model, setup.domains
    from torchfem.io import read_mesh
    from torchfem.mesh_tools import to_quadratic
    from torchfem.tetmesh import tetrahedralize_file

    if not args.fix or not args.load or not args.domains:
        raise TorchFEMError("--mesh needs --fix, --load and --domains")
    surfaces = (".stl", ".obj", ".ply", ".off")
    if args.mesh.lower().endswith(surfaces):
        mesh = tetrahedralize_file(args.mesh, edge_length=args.edge_length)
    else:
        mesh = read_mesh(args.mesh)
        if mesh.cell_type == "tetra":
            mesh = to_quadratic(mesh)
        if mesh.cell_type != "tetra10":
            raise TorchFEMError(f"{args.mesh}: needs tetrahedra, got {mesh.cell_type} cells")
    model = Elasticity(mesh, material)
    for text in args.fix:
        lo, hi = _box(text, "--fix")
        sel = _inside(mesh.nodes, lo, hi)
        if not bool(sel.any()):
            raise TorchFEMError(f"--fix {text}: no node lies in that box")
        model.fix(where=lambda x, lo=lo, hi=hi: _inside(x, lo, hi))
    for text in args.load:
        parts = text.split(":")
        if len(parts) != 3:
            raise TorchFEMError(f"--load: {text!r} is not LO:HI:FX,FY,FZ")
        lo, hi = _box(":".join(parts[:2]), "--load")
        force = _triple(parts[2], "--load")
        if not bool(_inside(mesh.nodes, lo, hi).any()):
            raise TorchFEMError(f"--load {text}: no node lies in that box")
        model.add_force(where=lambda x, lo=lo, hi=hi: _inside(x, lo, hi), force=force.tolist(),
                        total=True)  # fmt: skip
    return model, _domains(mesh, args.domains)


def run(args) -> int:
    from designs.shapeedit import ShapeEditor, run_shape_edit
    from torchfem.errors import TorchFEMError

    if not args.threshold_mpa > 0:
        raise TorchFEMError(f"--threshold-mpa must be > 0, got {args.threshold_mpa}")
    if args.max_iter < 1:
        raise TorchFEMError(f"--max-iter must be >= 1, got {args.max_iter}")
    if args.density < 0:
        raise TorchFEMError(f"--density must be >= 0, got {args.density}")
    model, domains = _setup(args)
    editor = ShapeEditor(model, domains, density=args.density)
    result = run_shape_edit(editor, limit=args.threshold_mpa * 1e6, out=args.out,
                            max_iter=args.max_iter)  # fmt: skip
    report = {**result.summary(), "out": str(args.out), "files": result.files}
    emit(report, args.json, title="torchfem run shape-edit")
    return 0
