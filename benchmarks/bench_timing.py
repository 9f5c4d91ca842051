"""J before and after optimising the interior waypoint times on the paper's bundled examples.

    python -m benchmarks.bench_timing [--out benchmarks/results/timing.md]

Each example at dt = 0.01: ``planner.solve`` at the scenario's times, then
``planner.solve(..., optimize_times=True)`` (SLSQP over the interior times, finite
differences of the solved J, warm-started inner solves); wall times after a warm-up solve,
the minimum clearance of the optimised curve on a 1 kHz grid.
"""
import argparse
import os
import time
from pathlib import Path

import numpy as np

import planner

ap = argparse.ArgumentParser()
ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "results" / "timing.md")
args = ap.parse_args()

rows = []
for name in ["se3_two_spheres", "se3_hector", "so3_forbidden", "planar_body", "unicycle"]:
    pb = planner.bundled(name).problem
    planner.solve(pb, dt=0.05)  # warm (compile/caches)
    t0 = time.perf_counter(); given = planner.solve(pb, dt=0.01); t1 = time.perf_counter()
    best = planner.solve(pb, dt=0.01, optimize_times=True); t2 = time.perf_counter()
    T = np.arange(best.t0, best.tf, 1e-3)
    clr = float(np.min(best.clearance_profile(T))) if pb.obstacles else float("nan")
    rows.append((name, given.cost, best.cost, list(pb.times), list(np.round(best.waypoint_times, 4)), t1 - t0, t2 - t1, clr))
    print(rows[-1], flush=True)
lines = [f"# Optimal waypoint times on the paper's examples\n\n`python -m benchmarks.bench_timing`, {time.strftime('%Y-%m-%d %H:%M')}, 2-core VM, load average {os.getloadavg()[0]:.2f} (1 min) at the end.\n", "| example | given times [s] | J given | optimised times [s] | J optimised | change | solve given | solve optimised | min clearance (1 kHz) |"]
lines.append("|---|---|---:|---|---:|---:|---:|---:|---:|")
for name, j0, j1, tg, to, s0, s1, c in rows:
    lines.append(f"| {name} | {', '.join(f'{x:g}' for x in tg)} | {j0:.6g} | {', '.join(f'{x:g}' for x in to)} | {j1:.6g} | {100*(j1-j0)/j0:+.1f} % | {s0*1e3:.0f} ms | {s1:.2f} s | {c:.3g} |")
text = "\n".join(lines) + "\n"
print(text)
args.out.write_text(text)
