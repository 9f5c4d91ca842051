"""The Panda reaching from its ready pose into MotionBenchMaker's tall bookshelf.

The scene — 4 shelf boards, 2 side walls and 9 cans, as boxes and cylinders — and the goal
configuration (a pre-grasp in front of a can) are read from models/panda_bookshelf_tall.toml,
made from KavrakiLab/motion_bench_maker's configs/scenes/bookshelf/scene_tall.yaml (its
header cites the files). The planner moves the 7 arm joints (fingers locked) from the ready
pose to the goal in T = 3 s, minimising ∫ ½‖D²q/dt²‖² dt in the kinetic-energy metric M(q),
with barrier potentials in the signed distance between every collision geometry of the arm
and each obstacle. Writes animation.html (open it from disk), plot_*.png and
trajectory.npz into --out.

    python demos/panda_bookshelf.py [--out DIR] [--fast] [--open]
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import webbrowser

import planner
from planner.viz.animate import animate
from planner.viz.plots import save_figures

SCENE = pathlib.Path(__file__).resolve().parents[1] / "models" / "panda_bookshelf_tall.toml"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("out/panda_bookshelf"))
    parser.add_argument("--fast", action="store_true", help="coarse knots ([solver] fast_dt of the scenario file)")
    parser.add_argument("--open", action="store_true", help="open the animation in a browser")
    args = parser.parse_args(argv)

    scene = planner.load_scenario(SCENE)            # obstacles: planner.shapes.Box / Cylinder
    # scene.problem: from the ready pose to the goal, q (7,) [rad], in T = 3 s, on
    # planner.JointSpace(planner.Robot.from_example("panda"), metric="kinetic") (fingers locked)
    traj = scene.solve(fast=args.fast)              # the file's [solver]: direct, dt (--fast: fast_dt)
    print(traj.summary())                           # J by term, clearances, peak |v|, time

    args.out.mkdir(parents=True, exist_ok=True)
    page = animate(traj, title=f"Panda into the bookshelf: J = {traj.cost:.4g}").write_html(
        args.out / "animation.html")
    files = [page, *save_figures(traj, args.out, prefix="plot_"), traj.save_npz(args.out / "trajectory.npz")]
    print("wrote", ", ".join(map(str, files)))
    if args.open:
        webbrowser.open(page.as_uri())
    return 0


if __name__ == "__main__":
    sys.exit(main())
