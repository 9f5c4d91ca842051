"""Iterations of the direct solver per ladder level on the paper's examples, with |g|
per iteration (the convergence order near the minimum).

    python benchmarks/bench_newton.py [--dt 0.01] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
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
    """One row per Gauss–Newton / Newton call of a solve: label, intervals, iterations, |g| history."""
    rows = []
    orig = direct._gauss_newton

    def rec(pb, mesh, *a, **k):
        out = orig(pb, mesh, *a, **k)
        info = out[3]
        rows.append({"label": info.method, "intervals": int(mesh.num_intervals), "iterations": int(info.iterations),
                     "gnorms": [float(g) for g in info.notes.get("gnorms", [])], "converged": bool(info.converged)})
        return out

    direct._gauss_newton = rec
    try:
        planner.solve(problem, method="direct", dt=dt)
    finally:
        direct._gauss_newton = orig
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dt", type=float, default=0.01)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    out = {}
    for name, pb in examples().items():
        rows = levels(pb, args.dt)
        out[name] = rows
        for r in rows:
            g = " ".join(f"{x:.1e}" for x in r["gnorms"])
            print(f"{name:26s} {r['label']:14s} M={r['intervals']:5d} its={r['iterations']:3d}  |g|: {g}")
    if args.json:
        args.json.write_text(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
