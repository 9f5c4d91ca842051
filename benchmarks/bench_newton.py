"""Iterations of the direct solver per ladder level on the paper's examples, with |g|
per iteration (the convergence order near the minimum).

    python benchmarks/bench_newton.py [--dt 0.01] [--json out.json] [--correct]

``--correct``: with the Newton steps' defect correction (``PLANNER_NEWTON=corrected``).
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path


import planner
from planner import direct


def examples() -> dict:
    return {
        "paper_se3 (two spheres)": planner.bundled("se3_two_spheres").problem,
        "paper_se3_hector": planner.bundled("se3_hector").problem,
        "so3_forbidden": planner.bundled("so3_forbidden").problem,
        "planar_body (SE(2))": planner.bundled("planar_body").problem,
    }


def levels(problem, dt: float) -> list[dict]:
    """One row per Gauss–Newton / Newton call of a solve: label, intervals, iterations, |g|
    history, and the curve evaluations it made ("newton" / "gauss-newton": with that
    matrix, "gradient", "energy"; the level's first evaluation, made before the call by
    the ladder's transfer, is counted with it)."""
    rows = []
    orig = direct._gauss_newton
    orig_eval = direct._evaluate
    counts: dict = {}

    def counted(pb, mesh, X, V, A, gradient, hessian, *a, **k):
        kind = (hessian if isinstance(hessian, str) else "newton") if hessian else ("gradient" if gradient else "energy")
        key = (mesh.num_intervals, kind)
        counts[key] = counts.get(key, 0) + 1
        return orig_eval(pb, mesh, X, V, A, gradient, hessian, *a, **k)

    def rec(pb, mesh, *a, **k):
        out = orig(pb, mesh, *a, **k)
        info = out[3]
        m = int(mesh.num_intervals)
        evals = {kind: counts.pop((mm, kind)) for mm, kind in list(counts) if mm == m}
        rows.append({"label": info.method, "intervals": m, "iterations": int(info.iterations),
                     "gnorms": [float(g) for g in info.notes.get("gnorms", [])], "converged": bool(info.converged),
                     "evaluations": evals})
        return out

    direct._gauss_newton = rec
    direct._evaluate = counted
    try:
        planner.solve(problem, method="direct", dt=dt)
    finally:
        direct._gauss_newton = orig
        direct._evaluate = orig_eval
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dt", type=float, default=0.01)
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--correct", action="store_true", help="the Newton steps' defect correction")
    args = ap.parse_args(argv)
    if args.correct:
        os.environ["PLANNER_NEWTON"] = "corrected"
    out = {}
    for name, pb in examples().items():
        rows = levels(pb, args.dt)
        out[name] = rows
        for r in rows:
            g = " ".join(f"{x:.1e}" for x in r["gnorms"])
            ev = " ".join(f"{k}:{v}" for k, v in sorted(r["evaluations"].items()))
            print(f"{name:26s} {r['label']:14s} M={r['intervals']:5d} its={r['iterations']:3d}  evals [{ev}]  |g|: {g}")
    if args.json:
        args.json.write_text(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
