"""``torchfem verify``: run the verification problems against their references."""

from __future__ import annotations

from .output import emit


def register(sub):
    p = sub.add_parser("verify", help="solve the verification problems and compare to references")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args) -> int:
    from torchfem.verification import run_all

    results = run_all()
    if args.json:
        emit(results, True)
        return 0
    print(f"{'problem':<28}{'value':>14}{'reference':>14}{'rel. error':>12}")
    for group in results.values():
        for name, r in group.items():
            ref = "—" if r["reference"] is None else f"{r['reference']:.6g}"
            err = "—" if r["rel_error"] is None else f"{r['rel_error']:.2%}"
            print(f"{name:<28}{r['value']:>14.6g}{ref:>14}{err:>12}")
    return 0
