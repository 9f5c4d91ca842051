"""The paper's unicycle example (section 4): a knife edge (vy = 0) between two disks.

planner.examples_unicycle.paper_unicycle_problem() on planner.Unicycle (m = 1, J = 2,
σ = 0.5, τ₁ = 1.7, τ₂ = 0.9), with the nearest admissible data: the printed end
velocities have a lateral component (set to 0) and the printed waypoint (1.5, 1.5) lies
inside the second disk (moved to (0.9, 0.9)). The animation shows a wheel with a heading
arrow; plot_path.png the path among the disks and θ(t). Prints J by term, clearances,
max |vy| and the multiplier range, and the solve time.

    python demos/unicycle.py [--out DIR] [--fast] [--live] [--open]
"""

from __future__ import annotations

import sys

from planner.cli import demo_main


def main(argv: list[str] | None = None) -> int:
    return demo_main("unicycle", argv, __doc__)


if __name__ == "__main__":
    sys.exit(main())
