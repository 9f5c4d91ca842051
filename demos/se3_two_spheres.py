"""The paper's SE(3) example: a rigid body through two waypoints between two spheres.

Section 3 of Bloch, Camarinha & Colombo: J = M = I, σ = 0.5, τ₁ = 1.7 (unit sphere at the
origin), τ₂ = 1.1 (radius √2 at (2, 2, 2)), waypoints at 0.74 s and 1.43 s, T = 1.87 s
(planner.examples.paper_se3_problem). Prints J by term, the clearance to each sphere,
waypoint and end-velocity errors, the optimality certificate and the solve time; writes
animation.html (open it from disk), plot_*.png, trajectory.npz/.csv and report.txt.

    python demos/se3_two_spheres.py [--out DIR] [--fast] [--live] [--open]
"""

from __future__ import annotations

import sys

from planner.cli import demo_main


def main(argv: list[str] | None = None) -> int:
    return demo_main("se3_two_spheres", argv, __doc__)


if __name__ == "__main__":
    sys.exit(main())
