"""An attitude on SO(3) avoiding a forbidden orientation.

planner.examples_so3.so3_forbidden_problem(): rotational inertia diag(1, 2, 3) plus
off-diagonal terms (a non-bi-invariant metric), σ = 0.3, waypoints at 0, 1, 2, 3 s, and a
ForbiddenOrientation Q with an exclusion cone of 0.25 rad placed on the obstacle-free
path. The animation shows the body (box of its inertia) with its axes, the trace of its
x axis, the forbidden attitude as a red ghost and a cone along Q·e_x; plot_attitude.png
shows the axes on the unit sphere and the angle to Q over time.

    python demos/so3_forbidden_orientation.py [--out DIR] [--fast] [--live] [--open]
"""

from __future__ import annotations

import sys

from planner.cli import demo_main


def main(argv: list[str] | None = None) -> int:
    return demo_main("so3_forbidden_orientation", argv, __doc__)


if __name__ == "__main__":
    sys.exit(main())
