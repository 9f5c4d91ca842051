"""The paper's SE(3) data flown by the hector quadrotor.

The body's spatial inertia is the hector quadrotor's (planner.examples.hector_inertia():
example-robot-data's hector_description/quadrotor_base.urdf read by Pinocchio,
m = 1.477 kg), so the metric, and the optimal path, differ from the paper's J = M = I.
The animation draws the quadrotor's mesh. Prints J by term, clearances, certificate and
solve time; writes animation.html, plot_*.png, trajectory.npz/.csv, report.txt.

    python demos/se3_hector.py [--out DIR] [--fast] [--live] [--open]
"""

from __future__ import annotations

import sys

from planner.cli import demo_main


def main(argv: list[str] | None = None) -> int:
    return demo_main("se3_hector", argv, __doc__)


if __name__ == "__main__":
    sys.exit(main())
