"""Speed of the direct method on the paper's SE(3) example at dt = 0.01, 0.001, 0.0001
(187 to 18,700 knot intervals): median wall time of several solves, peak memory
(tracemalloc, numpy allocations included), iterations, and time per knot.

    python benchmarks/bench_direct.py [--repeat N] [--dts 0.01 0.001 0.0001] [--threads 1|2|auto]

``--threads`` fixes the kernels' threads (planner.kernels.use_threads); the default is
their automatic choice (benchmarks/bench_threads.py compares them).

Cost per knot must stay about constant: the Gauss–Newton matrix is block-banded.
"""

from __future__ import annotations

import argparse
import json
import time
import tracemalloc
from pathlib import Path

import numpy as np

import planner
from planner import kernels


def measure(dt: float, repeat: int) -> dict:
    problem = planner.bundled("se3_two_spheres").problem
    times = []
    traj = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        traj = planner.solve(problem, method="direct", dt=dt)
        times.append(time.perf_counter() - t0)
    planner.compiled._SCRATCH.clear()  # count the reused work arrays too
    tracemalloc.start()
    planner.solve(problem, method="direct", dt=dt)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    knots = traj.mesh.num_intervals
    med = float(np.median(times))
    return {
        "dt": dt, "intervals": knots, "median_s": med, "min_s": float(np.min(times)),
        "per_interval_us": med / knots * 1e6, "peak_MiB": peak / 2**20,
        "iterations": traj.info.iterations, "J": traj.cost,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--dts", type=float, nargs="+", default=[0.01, 0.001, 0.0001])
    ap.add_argument("--json", type=Path, default=None, help="also write the rows as JSON")
    ap.add_argument("--threads", default="auto", help="kernel threads: a number, or auto (default)")
    args = ap.parse_args(argv)
    with kernels.use_threads(None if args.threads == "auto" else int(args.threads)):
        return _run(args)


def _run(args) -> int:
    planner.solve(planner.bundled("se3_two_spheres").problem, dt=0.05)  # warm-up (imports, caches)
    rows = []
    print(f"{'dt':>8} {'intervals':>9} {'median [s]':>11} {'per interval [us]':>18} {'peak [MiB]':>11} {'its':>4} {'J':>14}")
    for dt in args.dts:
        rep = args.repeat if dt >= 0.001 else max(1, args.repeat // 2)
        r = measure(dt, rep)
        rows.append(r)
        print(f"{r['dt']:>8g} {r['intervals']:>9d} {r['median_s']:>11.4f} {r['per_interval_us']:>18.1f} {r['peak_MiB']:>11.1f} {r['iterations']:>4d} {r['J']:>14.9f}")
    base = rows[0]["per_interval_us"]
    for r in rows[1:]:
        print(f"time per interval at {r['intervals']} intervals / at {rows[0]['intervals']}: {r['per_interval_us'] / base:.2f}x")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
