"""A UR5 moving its tool over a table from one side of a post to the other.

The scene (a table top, a box, and a post, a cylinder) and the two configurations — tool0
pointing down left and right of the post — are read from models/ur5_table.toml. The
straight joint-space path between them swings the forearm through the post, so the
solver is seeded with a collision-free path: the solution through a via configuration
that folds the arm in front of the post. From there it minimises ∫ ½‖D²q/dt²‖² dt in the
kinetic-energy metric M(q) with barrier potentials in the signed distances to the table
and the post (and between the arm's own links). Writes animation.html (open it from
disk), plot_*.png and trajectory.npz into --out.

    python demos/ur5_table.py [--out DIR] [--fast] [--open]
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import webbrowser

import numpy as np

import planner
from planner.viz.animate import animate
from planner.viz.plots import save_figures

SCENE = pathlib.Path(__file__).resolve().parents[1] / "models" / "ur5_table.toml"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("out/ur5_table"))
    parser.add_argument("--fast", action="store_true", help="coarse knots ([solver] fast_dt of the scenario file)")
    parser.add_argument("--open", action="store_true", help="open the animation in a browser")
    args = parser.parse_args(argv)

    scene = planner.load_scenario(SCENE)
    problem = scene.problem                          # JointSpace('ur5', kinetic), T = 3 s
    q_start, q_goal = problem.waypoints              # (6,) [rad]

    # the seed: through a via configuration at mid-time (shoulder lifted, elbow bent), on
    # the coarse knots of --fast
    t_mid = 0.5 * (problem.times[0] + problem.times[-1])
    via = 0.5 * (q_start + q_goal) + np.array([0.0, -1.0, 0.7, 0.0, 0.0, 0.0])
    detour = planner.Problem(problem.space, [problem.times[0], t_mid, problem.times[-1]], [q_start, via, q_goal],
                             v0=problem.v0, vT=problem.vT, obstacles=problem.obstacles)
    seed = planner.solve(detour, dt=scene.settings(fast=True)["dt"])

    # the file's [solver]: dt, fast_dt and tol (J is settled long before the rounding floor)
    traj = scene.solve(fast=args.fast, guess=seed)
    print(traj.summary())                            # J by term, clearances, peak |v|, time

    args.out.mkdir(parents=True, exist_ok=True)
    page = animate(traj, title=f"UR5 around the post: J = {traj.cost:.4g}").write_html(
        args.out / "animation.html")
    files = [page, *save_figures(traj, args.out, prefix="plot_"), traj.save_npz(args.out / "trajectory.npz")]
    print("wrote", ", ".join(map(str, files)))
    if args.open:
        webbrowser.open(page.as_uri())
    return 0


if __name__ == "__main__":
    sys.exit(main())
