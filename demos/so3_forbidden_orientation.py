"""An attitude on SO(3) avoiding a forbidden orientation.

models/so3_forbidden.toml: rotational inertia diag(1, 2, 3) plus off-diagonal terms (so the
metric is not bi-invariant), σ = 0.3, waypoints at 0, 1, 2, 3 s, and a forbidden
orientation Q with an exclusion cone of 0.25 rad (τ = 0.02) placed just off the
obstacle-free path. The script solves with and without the obstacle, prints J by term,
the clearance [rad], the certificate and how far the obstacle deflects the attitude, and
writes animation.html (the body's x axis tracing its path past the cone), plot_*.png and
trajectory.npz into --out.

    python demos/so3_forbidden_orientation.py [--out DIR] [--fast] [--open]
"""

import argparse
import pathlib
import sys
import webbrowser

import numpy as np
import pinocchio as pin

import planner
from planner.viz.results import write_results


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("out/so3_forbidden_orientation"))
    parser.add_argument("--fast", action="store_true", help="coarse knots ([solver] fast_dt of the scenario file)")
    parser.add_argument("--open", action="store_true", help="open the animation in a browser")
    args = parser.parse_args(argv)
    scene = planner.bundled("so3_forbidden")
    problem, opts = scene.problem, scene.settings(fast=args.fast)           # [solver]: method, dt
    space = problem.space
    free = planner.Problem(space, problem.times, [space.to_user_point(w) for w in problem.waypoints],
                           problem.v0, problem.vT, sigma=problem.sigma)       # the same, no obstacle
    traj, free_traj = planner.solve(problem, **opts), planner.solve(free, **opts)
    print(traj.summary())
    print(planner.certify(problem, traj))
    t = np.linspace(traj.t0, traj.tf, 301)
    turn = max(np.linalg.norm(pin.log3(free_traj(s).T @ traj(s))) for s in t)   # attitudes: 3x3
    print(f"the cone deflects the attitude by up to {turn:.3f} rad; J = {traj.cost:.6g} "
          f"(without it {free_traj.cost:.6g})")

    # animation.html (meshcat, self-contained), trajectory.npz (100 Hz samples), plot_*.png
    files = write_results(traj, args.out, title=f"SO(3), forbidden orientation: J = {traj.cost:.5g}")
    print("wrote", ", ".join(map(str, files)))
    if args.open:
        webbrowser.open(files[0].resolve().as_uri())
    return 0


if __name__ == "__main__":
    sys.exit(main())
