"""The paper's SE(3) data flown by the hector quadrotor.

models/se3_hector.toml is the paper's example (models/se3_two_spheres.toml) with the body's
spatial inertia read by Pinocchio from example-robot-data's
hector_description/quadrotor_base.urdf (m = 1.477 kg), so the metric, and the optimal
motion, differ from the paper's J = M = I. The script solves both, prints J by term and
the clearances of the hector's motion and how far it departs from the paper's, and draws the
quadrotor's mesh in animation.html; plot_*.png and trajectory.npz go into --out too.

    python demos/se3_hector.py [--out DIR] [--fast] [--open]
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
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("out/se3_hector"))
    parser.add_argument("--fast", action="store_true", help="coarse knots ([solver] fast_dt of the scenario file)")
    parser.add_argument("--open", action="store_true", help="open the animation in a browser")
    args = parser.parse_args(argv)
    scene = planner.bundled("se3_hector")
    hector = scene.problem
    print("inertia (6x6, linear then angular):\n", np.round(hector.space.metric.inertia, 4))
    traj = scene.solve(fast=args.fast)                    # the file's [solver] dt, tol
    paper = planner.bundled("se3_two_spheres").solve(fast=args.fast)   # J = M = I
    print(traj.summary())
    print(planner.certify(hector, traj))
    t = np.linspace(traj.t0, traj.tf, 400)
    gap = np.linalg.norm(traj.positions(t) - paper.positions(t), axis=1)        # [m]
    turn = [np.linalg.norm(pin.log3(paper(s).rotation.T @ traj(s).rotation)) for s in t]   # [rad]
    print(f"the hector's motion departs from the paper's by up to {gap.max():.2g} m and "
          f"{max(turn):.3f} rad (J = {traj.cost:.6g} against {paper.cost:.6g})")

    # animation.html (meshcat, self-contained), trajectory.npz (100 Hz samples), plot_*.png
    files = write_results(traj, args.out, title=f"hector: J = {traj.cost:.5g}", body="hector")
    print("wrote", ", ".join(map(str, files)))
    if args.open:
        webbrowser.open(files[0].resolve().as_uri())
    return 0


if __name__ == "__main__":
    sys.exit(main())
