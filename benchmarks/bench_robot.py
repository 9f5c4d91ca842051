"""Robots on the direct method: the Panda bookshelf demo, time per knot, obstacle count.

    python benchmarks/bench_robot.py [--quick] [--json PATH]

1. The Panda from its ready pose into MotionBenchMaker's tall bookshelf
   (models/panda_bookshelf_tall.toml, T = 3 s, dt = 0.01): solve time, iterations, J,
   clearance to the shelf and self-collision distance.
2. Time per knot interval at dt = 0.01, 0.005, 0.002 and 0.001 on the same query.
3. Cost against the number of obstacles: 1, 10 and 100 boxes scattered around (not on)
   the straight path of a reach, each at dt = 0.01.
4. A profile of the bookshelf solve: the share of dynamics (Pinocchio's rnea and its
   derivatives), distances (coal, broad phase, Jacobians) and linear algebra (banded
   Cholesky, numpy) in the total.
5. The UR5's 1.6 rad shoulder pan in 2 s (dt = 0.1) with and without its self pairs,
   with a falling ball, and through a middle waypoint with optimised times.
"""

from __future__ import annotations

import argparse
import cProfile
import json
import pstats
import time
from pathlib import Path

import numpy as np
import pinocchio as pin

import planner

ROOT = Path(__file__).resolve().parents[1]


def _solve(problem, dt, **kw):
    t0 = time.perf_counter()
    traj = planner.solve(problem, dt=dt, **kw)
    return traj, time.perf_counter() - t0


def bookshelf(dts):
    sc = planner.load_scenario(ROOT / "models" / "panda_bookshelf_tall.toml")
    rows = []
    for dt in dts:
        traj, sec = _solve(sc.problem, dt)
        space = sc.problem.space
        rows.append({
            "dt": dt, "intervals": traj.mesh.num_intervals, "seconds": sec,
            "per_interval_ms": 1e3 * sec / traj.mesh.num_intervals,
            "iterations": traj.info.iterations, "J": traj.cost,
            "clearance_m": float(np.min(traj.clearance())),
            "self_m": float(np.min(space.self_clearance(traj.sample(100.0)["q"]))),
        })
        print(f"bookshelf dt={dt:<6} intervals={rows[-1]['intervals']:5d} {sec:8.3f} s "
              f"its={traj.info.iterations:3d} J={traj.cost:.6g} clearance={rows[-1]['clearance_m']:.4f} m")
    return rows


def obstacle_count(counts, seed=0):
    robot = planner.Robot.from_example("panda")
    space = planner.JointSpace(robot)
    q0 = robot.q_reference.copy()
    q1 = q0 + np.array([0.9, 0.3, -0.2, 0.5, 0.1, 0.3, -0.5])
    rng = np.random.default_rng(seed)
    rc = None
    rows = []
    for n in counts:
        boxes = []
        while len(boxes) < n:
            c = rng.uniform([-1.2, -1.2, 0.0], [1.2, 1.2, 1.4])
            b = planner.Box(pin.SE3(np.eye(3), c), rng.uniform(0.05, 0.2, 3), tau=1e-3)
            rc = space.collision([b])
            ok = all(np.min(rc.distances(q)) > 0.05 for q in (q0, q1, 0.5 * (q0 + q1)))
            if ok:
                boxes.append(b)
        problem = planner.Problem(space, [0.0, 3.0], [q0, q1], np.zeros(7), np.zeros(7), obstacles=boxes)
        try:
            traj, sec = _solve(problem, 0.01)
            rows.append({"boxes": n, "seconds": sec, "iterations": traj.info.iterations, "J": traj.cost,
                         "clearance_m": float(np.min(traj.clearance())), "status": "solved"})
        except planner.PlannerError as exc:
            rows.append({"boxes": n, "seconds": float("nan"), "status": str(exc).splitlines()[0][:80]})
        print(f"{n:4d} boxes: {rows[-1]}")
    return rows


def profile_bookshelf():
    sc = planner.load_scenario(ROOT / "models" / "panda_bookshelf_tall.toml")
    prof = cProfile.Profile()
    prof.enable()
    planner.solve(sc.problem, dt=0.01)
    prof.disable()
    st = pstats.Stats(prof)
    total = sum(v[2] for v in st.stats.values())  # tottime

    def share(match):
        return sum(v[2] for k, v in st.stats.items() if any(m in (k[0] + k[2]) for m in match)) / total

    groups = {
        # Pinocchio's C++ calls are not profiled separately: their time is the tottime of
        # the transcription's loops that call them
        "dynamics (pinocchio rnea/crba and derivatives)": ("_dynamics", "_factor_variation", "covariant_acceleration"),
        "distances (planner/robot_collision.py, coal)": ("robot_collision", "coal", "computeDistance", "distance"),
        "linear algebra (numpy linalg, LAPACK banded)": ("linalg", "dpbtrf", "dpbtrs", "einsum", "matmul"),
        "Hermite charts and pin.integrate": ("interpolation", "integrate", "difference", "_batched"),
        "OMPL seed": ("seeding", "ompl"),
    }
    out = {name: round(100 * share(m), 1) for name, m in groups.items()}
    out["total_s"] = total
    print("profile (share of tottime, %):", out)
    return out


def ur5_pan():
    robot = planner.Robot.from_example("ur5")
    q0 = np.array([0.0, -1.2, 1.5, -1.9, -1.57, 0.0])
    q1 = q0 + np.array([1.6, 0, 0, 0, 0, 0])
    z = np.zeros(6)
    ball = planner.Sphere([0.36, 0.52, 0.59], 0.08, 1e-3, velocity=[0, 0, -0.3])
    cases = {
        "no self collision": (planner.Problem(planner.JointSpace(robot, self_collision=False), [0, 2], [q0, q1], z, z), {}),
        "self collision": (planner.Problem(planner.JointSpace(robot), [0, 2], [q0, q1], z, z), {}),
        "self collision + falling ball": (
            planner.Problem(planner.JointSpace(robot), [0, 2], [q0, q1], z, z, obstacles=[ball]), {}),
        "self collision, waypoint at 0.81 s, optimize_times": (
            planner.Problem(planner.JointSpace(robot), [0, 0.81, 2], [q0, 0.5 * (q0 + q1), q1], z, z),
            {"optimize_times": True}),
    }
    rows = []
    for name, (problem, kw) in cases.items():
        t0 = time.perf_counter()
        try:
            traj, sec = _solve(problem, 0.1, **kw)
            rows.append({"case": name, "seconds": sec, "iterations": traj.info.iterations, "J": traj.cost,
                         "status": "solved"})
        except planner.PlannerError as exc:
            rows.append({"case": name, "seconds": time.perf_counter() - t0,
                         "status": str(exc).splitlines()[0][:80]})
        print(f"ur5 {name}: {rows[-1]}")
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="dt = 0.01 and 0.005 only, 1 and 10 boxes")
    ap.add_argument("--json", type=Path, default=ROOT / "benchmarks" / "results" / "robot.json")
    ap.add_argument("--only", choices=["bookshelf", "obstacles", "profile", "ur5"], action="append",
                    help="run only these sections (repeatable)")
    args = ap.parse_args(argv)
    dts = [0.01, 0.005] if args.quick else [0.01, 0.005, 0.002, 0.001]
    counts = [1, 10] if args.quick else [1, 10, 100]
    sections = {"bookshelf": lambda: bookshelf(dts), "obstacles": lambda: obstacle_count(counts),
                "profile": profile_bookshelf, "ur5": ur5_pan}
    res = {k: f() for k, f in sections.items() if not args.only or k in args.only}
    import os

    res["load_average"] = os.getloadavg()
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
