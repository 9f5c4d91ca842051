"""The paper's SE(3) example: a rigid body through two waypoints between two spheres.

Section 3 of Bloch, Camarinha & Colombo: J = M = I, σ = 0.5, τ₁ = 1.7, τ₂ = 1.1,
waypoints at 0.74 s and 1.43 s, T = 1.87 s. Prints J by term, clearance per obstacle,
waypoint and end-velocity errors and the solve time, and writes the trajectory.

    python demos/se3_two_spheres.py [--out DIR] [--dt DT] [--fast]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import planner
from planner.examples import paper_se3_problem


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("out/se3_two_spheres"), help="output folder")
    parser.add_argument("--dt", type=float, default=0.01, help="knot spacing [s]")
    parser.add_argument("--fast", action="store_true", help="coarse knots (dt = 0.05) for a quick check")
    args = parser.parse_args(argv)
    dt = 0.05 if args.fast else args.dt
    problem = paper_se3_problem()
    traj = planner.solve(problem, method="direct", dt=dt)
    print(traj.summary())
    args.out.mkdir(parents=True, exist_ok=True)
    traj.save_npz(args.out / "trajectory.npz")
    traj.save_csv(args.out / "trajectory.csv")
    print(f"wrote {args.out / 'trajectory.npz'} and {args.out / 'trajectory.csv'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
