"""A free rigid body on SE(2) on the unicycle's data (no velocity constraint).

planner.examples_unicycle.paper_planar_body_problem(): SE2(mass=1, inertia=2), the same
waypoints, end velocities and disks as the unicycle demo, so the two can be compared
side by side: without the knife-edge constraint the body may slide sideways, and J is
much lower. The animation shows a flat box with a heading arrow.

    python demos/planar_body.py [--out DIR] [--fast] [--live] [--open]
"""

from __future__ import annotations

import sys

from planner.cli import demo_main


def main(argv: list[str] | None = None) -> int:
    return demo_main("planar_body", argv, __doc__)


if __name__ == "__main__":
    sys.exit(main())
