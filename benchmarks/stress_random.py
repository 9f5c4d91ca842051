"""Seeded random problems in the thousands, beyond the suite's seeds: every problem of each
space solved by the default direct method and checked (through the waypoints, with the end
velocities, clear of every obstacle on a 1 kHz grid). Prints, per space, how many were
solved and valid, every failure with its seed and reason, and the total wall time; with
``--out`` also one JSON line per problem (seed, outcome, J, the last level's iterations,
time), so that two commits can be compared seed by seed.

    python benchmarks/stress_random.py [--spaces rn so3 se2 se3 unicycle se2_clutter se3_clutter]
                                       [--seeds 400 2000] [--out rows.jsonl]

The generators are the suite's (``tests/random_problems.py``, dt = 0.02;
``tests/twins/unicycle_problems.py``, dt = 0.05), which test seeds 0–99 (0–49 for the
unicycle); ``se2_clutter`` and ``se3_clutter`` are denser scenes of the same kind
(5–10 disks, 6–14 spheres, 0.05 m apart, waypoints 0.15 m clear: chains of obstacles
across the path, waypoints in pockets). The results are in ``benchmarks/results/stress.md``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

import planner  # noqa: E402
import random_problems as gen  # noqa: E402
from twins.unicycle_problems import random_problem as unicycle_problem  # noqa: E402

DT = {"rn": 0.02, "so3": 0.02, "se2": 0.02, "se3": 0.02, "unicycle": 0.05, "se2_clutter": 0.02, "se3_clutter": 0.02}


def problem(space: str, seed: int):
    return unicycle_problem(seed) if space == "unicycle" else getattr(gen, f"{space}_problem")(seed)


def check(space: str, seed: int) -> dict:
    """Solve problem ``seed`` of ``space``; the outcome ("valid", "invalid: …" or the
    solver's error) with J, the total iterations and the wall time [s]."""
    pb = problem(space, seed)
    t0 = time.perf_counter()
    row = {"space": space, "seed": seed}
    try:
        traj = planner.solve(pb, method="direct", dt=DT[space])
    except planner.SolverError as exc:
        row.update(outcome=f"error: {exc}", time=time.perf_counter() - t0)
        return row
    row["time"] = time.perf_counter() - t0
    why = []
    if np.max(traj.waypoint_errors()) >= 1e-9:
        why.append(f"misses a waypoint by {np.max(traj.waypoint_errors()):.3g}")
    if max(traj.end_velocity_errors()) >= 1e-9:
        why.append(f"end velocity off by {max(traj.end_velocity_errors()):.3g}")
    if pb.obstacles:
        t = np.arange(traj.t0, traj.tf, 1e-3)
        clr = float(np.min(traj.clearance_profile(t)))
        row["clearance"] = clr
        if clr <= 0:
            why.append(f"touches an obstacle at 1 kHz (clearance {clr:.3g})")
    row.update(outcome="invalid: " + "; ".join(why) if why else "valid", J=traj.cost,
               iterations=traj.info.iterations)
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--spaces", nargs="+", default=["rn", "so3", "se2", "se3", "unicycle"], choices=list(DT))
    ap.add_argument("--seeds", nargs=2, type=int, default=[400, 1000], metavar=("FIRST", "END"))
    ap.add_argument("--out", type=Path, default=None, help="one JSON line per problem")
    args = ap.parse_args(argv)
    out = args.out.open("w") if args.out else None
    bad = 0
    for space in args.spaces:
        rows = []
        for seed in range(*args.seeds):
            rows.append(check(space, seed))
            if out:
                out.write(json.dumps(rows[-1]) + "\n")
                out.flush()
        fails = [r for r in rows if r["outcome"] != "valid"]
        bad += len(fails)
        print(f"{space}: {len(rows) - len(fails)} of {len(rows)} valid (seeds {args.seeds[0]}–{args.seeds[1] - 1}), "
              f"{sum(r['time'] for r in rows):.1f} s")
        for r in fails:
            print(f"  seed {r['seed']}: {r['outcome']}")
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
