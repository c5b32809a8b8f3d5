"""``torchfem info``: versions, devices and the solver backends available here."""

from __future__ import annotations

import platform

from .output import emit


def register(sub):
    p = sub.add_parser("info", help="show versions, devices and available solver backends")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args) -> int:
    import numpy
    import scipy
    import torch

    import torchfem
    from torchfem.linalg import available_backends

    emit(
        {
            "torchfem": torchfem.__version__,
            "python": platform.python_version(),
            "torch": torch.__version__,
            "numpy": numpy.__version__,
            "scipy": scipy.__version__,
            "cuda": torch.cuda.is_available(),
            "threads": torch.get_num_threads(),
            "backends": available_backends(),
        },
        args.json,
        title="torchfem info",
    )
    return 0
