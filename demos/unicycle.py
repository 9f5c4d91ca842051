"""The paper's unicycle example (section 4): a knife edge (vy = 0) between two disks.

models/unicycle.toml: planner.Unicycle (m = 1, J = 2), σ = 0.5, τ₁ = 1.7, τ₂ = 0.9, with the
nearest admissible data (the printed end velocities have a lateral component, set to 0;
the printed waypoint (1.5, 1.5) lies inside the second disk, moved to (0.9, 0.9); the
file says why). The direct method solves it as SQP with the constraint; multiple shooting
then refines it on the constrained necessary conditions. Prints J by term, clearances,
the largest lateral velocity, the certificate and the solve times; writes animation.html
(a wheel with a heading arrow), plot_*.png and trajectory.npz into --out.

    python demos/unicycle.py [--out DIR] [--fast] [--open]
"""

import argparse
import pathlib
import sys
import webbrowser

import numpy as np

import planner
from planner.viz.results import write_results


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("out/unicycle"))
    parser.add_argument("--fast", action="store_true", help="coarse knots ([solver] fast_dt of the scenario file)")
    parser.add_argument("--open", action="store_true", help="open the animation in a browser")
    args = parser.parse_args(argv)

    scene = planner.bundled("unicycle")
    problem = scene.problem                                       # space: planner.Unicycle
    direct = scene.solve(fast=args.fast)                          # [solver]: direct, its dt
    traj = planner.solve(problem, method="shooting", guess=direct)    # the extremal, refined
    print(traj.summary())
    print(planner.certify(problem, traj))
    vy = traj.sample(1000.0)["v"][:, 1]                            # body twist (vx, vy, ω)
    print(f"largest lateral velocity |vy| = {np.abs(vy).max():.1e} m/s; J = {traj.cost:.6g} "
          f"(direct {direct.cost:.6g}, {direct.info.solve_time:.2f} s)")

    # animation.html (meshcat, self-contained), trajectory.npz (100 Hz samples), plot_*.png
    files = write_results(traj, args.out, title=f"The paper's unicycle: J = {traj.cost:.5g}")
    print("wrote", ", ".join(map(str, files)))
    if args.open:
        webbrowser.open(files[0].resolve().as_uri())
    return 0


if __name__ == "__main__":
    sys.exit(main())
