"""Benchmark of the subspace projection optimizer against Musialski et al. 2016, Tables 1–4.

Runs each problem from several starts with and without subspace projection (SP), with
Levenberg–Marquardt (LM) and/or quasi-Newton (QN), and prints markdown tables with the paper's
columns: converged runs, mean time of the converged runs, mean evaluations in the full space
(#ffe) and in subspaces (#spfe). Times are wall and process CPU seconds (CPU time is the fair
number on a shared machine). BLAS and torch run single-threaded.

    python benchmarks/bench_frequency.py             # all tables
    python benchmarks/bench_frequency.py --quick     # fewer starts
    python benchmarks/bench_frequency.py --json out.json
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

torch.set_default_dtype(torch.float64)
torch.set_num_threads(1)

from designs.frequency import Problem, Settings  # noqa: E402
from designs.frequency import run as run_frequency  # noqa: E402
from designs.mass import Problem as MassProblem  # noqa: E402
from designs.mass import Settings as MassSettings  # noqa: E402
from designs.mass import egg, leaning_shape, top  # noqa: E402
from designs.mass import run as run_mass  # noqa: E402


def _timed(fn):
    w, c = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - w, time.process_time() - c


def _row(model, algo, variant, runs):
    ok = [r for r in runs if r["converged"]]
    mean = lambda key: float(np.mean([r[key] for r in ok])) if ok else float("nan")
    conv = f"{len(ok)}/{len(runs)}"
    failed = sorted({r["reason"] for r in runs if not r["converged"] and "reason" in r})
    if failed:
        conv += f" ({', '.join(failed)})"
    return {
        "model": model,
        "algo": algo,
        "variant": variant,
        "conv": conv,
        "wall_s": mean("wall_s"),
        "cpu_s": mean("cpu_s"),
        "ffe": mean("ffe"),
        "spfe": mean("spfe") if variant.startswith("SP") else None,
        **({"f": float(np.mean([r["objective"] for r in runs]))} if "objective" in runs[0] else {}),
    }


def frequency_table(model, base: dict, starts: int, algos=("lm", "qn")):
    """Rows of a frequency table: ``base`` holds the :class:`~designs.frequency.Problem`'s
    fields and ``max_evals``/``start_amplitude`` of its settings; each row runs ``starts``
    random starts (seeds 0, 1, …; the zero start when ``starts`` is 1)."""
    base = dict(base)
    run_keys = {k: base.pop(k) for k in ("max_evals", "start_amplitude") if k in base}
    problem = Problem(**base)
    rows = []
    for method in algos:
        for subspace in (False, True):
            runs = []
            for seed in range(starts):
                settings = Settings(
                    **run_keys,
                    method=method,
                    subspace=subspace,
                    start="random" if starts > 1 else "zero",
                    seed=seed,
                    progress=False,
                )
                r, wall, cpu = _timed(lambda s=settings: run_frequency(problem, s))
                ok = bool(r.optimizer.converged and np.abs(r.rel_errors).max() < 5e-3)
                runs.append(
                    {
                        "converged": ok,
                        "reason": r.optimizer.reason if not r.optimizer.converged else "error",
                        "wall_s": wall,
                        "cpu_s": cpu,
                        "ffe": r.optimizer.n_full,
                        "spfe": r.optimizer.n_sub,
                    }
                )
            if base.get("param", "thickness") == "cage":
                n = 2 * base["cage_points"] - 3
            else:
                n = base["n_harmonics"]
            rows.append(
                _row(model, f"{method.upper()} ({n})", ("SP" if subspace else "Full") + "+CM", runs)
            )
    return rows


def mass_table(repeats: int = 1):
    """Table 4 with the three mass objectives, 72 parameters, at the defaults of
    :class:`~designs.mass.Problem` and :class:`~designs.mass.Settings`. A run converged when
    the optimizer met its tolerance (not its budget, not stalled) and the result does what it
    should: the centre of mass over the support (stand), neutral buoyancy within 1e-4 (float),
    the centre of mass closer to the spin axis than at the start (spin). Times are the median
    of ``repeats`` runs."""
    rows = []
    cases = [
        ("Egg, 100 mm, PLA (float)", "float", egg()),
        ("Leaning egg (stand)", "stand", leaning_shape(lean=0.5)),
        ("Squat top (spin)", "spin", top()),
    ]
    for model, objective, shape in cases:
        for subspace in (False, True):
            p = MassProblem(objective, shape, n_harmonics=72)
            settings = MassSettings(subspace=subspace, progress=False)
            timed = [_timed(lambda p=p, s=settings: run_mass(p, s)) for _ in range(repeats)]
            r = timed[0][0]
            wall = float(np.median([t[1] for t in timed]))
            cpu = float(np.median([t[2] for t in timed]))
            s = r.summary()
            if objective == "spin":
                q0 = s["initial_properties"]
                good = s["axis_offset"] < float(np.hypot(q0[0], q0[1]))
            else:
                good = (
                    s.get("support_margin", 1.0) > 0 and abs(s.get("buoyancy_rel_error", 0)) < 1e-4
                )
            row = _row(
                model,
                "QN (72)",
                ("SP" if subspace else "Full") + "+CM",
                [
                    {
                        "converged": bool(r.optimizer.converged and good),
                        "reason": r.optimizer.reason,
                        "objective": float(r.optimizer.objective),
                        "wall_s": wall,
                        "cpu_s": cpu,
                        "ffe": r.optimizer.n_full,
                        "spfe": r.optimizer.n_sub,
                    }
                ],
            )
            rows.append(row)
    return rows


def markdown(rows) -> str:
    with_f = any("f" in r for r in rows)
    head = "| model | algo. | variant | conv. | wall (s) | CPU (s) | #ffe | #spfe |"
    head += " f |\n" if with_f else "\n"
    head += "| --- | --- | --- | --- | --- | --- | --- | --- |" + (" --- |\n" if with_f else "\n")
    fmt = lambda v: (
        "n/a"
        if v is None or (isinstance(v, float) and np.isnan(v))
        else (f"{v:.3g}" if isinstance(v, float) else str(v))
    )
    return head + "".join(
        f"| {r['model']} | {r['algo']} | {r['variant']} | {r['conv']} | {fmt(r['wall_s'])} | "
        f"{fmt(r['cpu_s'])} | {fmt(r['ffe'])} | {fmt(r['spfe'])} |"
        + (f" {r['f']:.5g} |\n" if with_f else "\n")
        for r in rows
    )


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer random starts")
    ap.add_argument("--tables", default="1,2,3,4", help="which tables to run")
    ap.add_argument("--algos", default="lm,qn", help="Table 1 local methods (lm, qn)")
    ap.add_argument("--json", help="also write the rows as JSON")
    args = ap.parse_args(argv)
    tables = {t.strip() for t in args.tables.split(",")}
    out = {}
    if "1" in tables:
        bar = dict(
            shape="bar",
            targets=[440.0, 1760.0, 4400.0, 8000.0],
            n_harmonics=64,
            mesh_size=0.006,
            max_evals=120,
            start_amplitude=0.001,
        )
        algos = tuple(a.strip() for a in args.algos.split(","))
        rows = frequency_table("Bar A4 1:4:10:18.2", bar, 2 if args.quick else 5, algos)
        out["table1"] = rows
        print("Table 1 (4-frequency bar, 64 parameters)\n\n" + markdown(rows), flush=True)
    if "2" in tables:
        fishp = dict(
            shape="fish",
            length=0.2,
            thickness=0.008,
            modes="all",
            targets=[1200.0, 2700.0, 3300.0, 4800.0],
            n_harmonics=18,
            mesh_size=0.01,
            max_evals=150,
            start_amplitude=0.002,
        )
        rows = frequency_table("Fish", fishp, 3 if args.quick else 10, algos=("qn",))
        out["table2"] = rows
        print(
            "Table 2 (fish, fundamental + 3 overtones, 18 parameters)\n\n" + markdown(rows),
            flush=True,
        )
    if "3" in tables:
        cagep = dict(
            shape="fish",
            length=0.2,
            thickness=0.008,
            modes="all",
            param="cage",
            cage_points=9,
            targets=[1200.0, 2900.0, 3300.0],
            mesh_size=0.01,
            max_evals=150,
            start_amplitude=0.002,
        )
        rows = frequency_table("Fish (cage)", cagep, 3 if args.quick else 10, algos=("lm",))
        out["table3"] = rows
        print(
            "Table 3 (fish in a 9-point cage, 3 frequencies, 15 parameters)\n\n" + markdown(rows),
            flush=True,
        )
    if "4" in tables:
        rows = mass_table(repeats=1 if args.quick else 3)
        out["table4"] = rows
        print("Table 4 (mass properties, 72 parameters)\n\n" + markdown(rows), flush=True)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=2)


if __name__ == "__main__":
    main()
