"""Seeded random robot problems: does ``planner.solve`` give a valid answer?

The robot counterpart of ``benchmarks/stress_random.py``. For each seed a reproducible
random admissible problem (``numpy.random.default_rng(seed)``) on the joint space of the
Panda or the UR5 (example-robot-data, ``planner.Robot.from_example``):

- 2–3 waypoints (start, optional via point, goal): the start uniform inside the joint
  limits less a margin (:data:`MARGIN`; the UR5's ±2π joints are drawn in ±π), each next
  waypoint a random step of at most :data:`STEP` rad per joint from the last (clipped to
  the same range), every waypoint at least :data:`CLEARANCE` clear of the robot's own
  self pairs (the planner's collision model, ``JointSpace.collision``);
- 1–6 boxes (sides 5–30 cm, random yaw, τ = 1e-3): 60 % centred near a link of the
  robot on the straight joint path between two waypoints (so that the straight path
  usually collides and the OMPL seed is exercised), the others anywhere in the
  workspace; each box is kept only if it is clear of the base (:data:`BASE`) and every
  waypoint is at least :data:`CLEARANCE` from it (the planner's own distances), else it
  is redrawn;
- segment times 1–3 s, zero end velocities, σ = 0, the default JointSpace (kinetic
  metric, self collision on).

Each problem is solved by ``planner.solve(problem, dt=DT, seed=0, plan_time=2.0)``
(default method, OMPL seed when needed, as benchmarks/bench_clutter.py does) and the
returned trajectory is checked independently on a 1 kHz grid: waypoint errors
(|q(T_i) − W_i|_∞ < 1e-6), end velocities (|v| < 1e-6), the URDF joint position limits,
and the exact signed distances of every world and self pair (``RobotCollision.clearances``
of the planner's model) > 0.

    python benchmarks/stress_robot.py --robot panda --seeds 0 60 [--dt 0.02] [--out rows.jsonl]
    python benchmarks/stress_robot.py --robot ur5 --seeds 7 8 --verbose     # one seed, solver output

``--seeds A B`` runs seeds A..B-1. Results: benchmarks/results/stress_robot.md.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
import traceback
from pathlib import Path

import numpy as np
import pinocchio as pin

import planner

#: waypoints are drawn this far inside the joint limits [rad]
MARGIN = 0.15
#: largest per-joint step between consecutive waypoints [rad]
STEP = 1.5
#: every waypoint is at least this far from every box and from itself (self pairs) [m]
CLEARANCE = 0.02
#: the UR5's ±2π joints are drawn in ±π (a "reasonable" problem; its elbow is ±π anyway)
DRAW_RANGE = {"ur5": np.pi}
#: base exclusion: (radius [m], z_low, z_high) of a vertical cylinder round the base link
#: that no box may come within 5 cm of (the base is not in the planner's world pairs)
BASE = {"panda": (0.12, -0.05, 0.2), "ur5": (0.1, -0.05, 0.12)}
#: workspace boxes: centre within this distance of the shoulder, z in [0, 1]
REACH = {"panda": 0.85, "ur5": 0.9}
#: checks
WAYPOINT_TOL = 1e-6
VELOCITY_TOL = 1e-6
RATE = 1000.0

_ROBOTS: dict[str, tuple] = {}


def robot_space(name: str):
    """(Robot, JointSpace) loaded once per process."""
    if name not in _ROBOTS:
        robot = planner.Robot.from_example(name)
        _ROBOTS[name] = (robot, planner.JointSpace(robot))
    return _ROBOTS[name]


def _box_point_distance(center, R, half, p):
    """Distance from points p (n, 3) to a box (centre, rotation, half sides), 0 inside."""
    local = (p - center) @ R
    out = np.maximum(np.abs(local) - half, 0.0)
    return np.linalg.norm(out, axis=1)


def _link_positions(model, data, q):
    pin.forwardKinematics(model, data, q)
    return np.array([data.oMi[i].translation for i in range(2, model.njoints)])


def random_problem(name: str, seed: int):
    """The reproducible random problem ``seed`` for robot ``name``, with a dict of its
    generation data (waypoints, boxes, tries)."""
    robot, space = robot_space(name)
    rng = np.random.default_rng(seed)
    lo = np.asarray(robot.lower, float).copy()
    hi = np.asarray(robot.upper, float).copy()
    if name in DRAW_RANGE:
        lo = np.maximum(lo, -DRAW_RANGE[name])
        hi = np.minimum(hi, DRAW_RANGE[name])
    lo, hi = lo + MARGIN, hi - MARGIN
    self_rc = space.collision(())
    model, data = robot.model, robot.model.createData()

    def self_clear(q):
        return self_rc.num_pairs == 0 or float(np.min(self_rc.distances(q))) >= CLEARANCE

    n_wp = int(rng.integers(2, 4))
    n_boxes = int(rng.integers(1, 7))
    times = np.concatenate([[0.0], np.cumsum(rng.uniform(1.0, 3.0, n_wp - 1))])
    tries = {"waypoints": 0, "boxes": 0, "restarts": 0}
    for _restart in range(50):
        W = []
        while len(W) < n_wp:
            tries["waypoints"] += 1
            if not W:
                q = rng.uniform(lo, hi)
            else:
                q = np.clip(W[-1] + rng.uniform(-STEP, STEP, robot.nq), lo, hi)
            if self_clear(q):
                W.append(q)
        boxes = []
        for _ in range(400):
            if len(boxes) >= n_boxes:
                break
            tries["boxes"] += 1
            if rng.uniform() < 0.6:  # near a link on the straight path between two waypoints
                i = int(rng.integers(0, n_wp - 1))
                s = rng.uniform(0.2, 0.8)
                P = _link_positions(model, data, W[i] + s * (W[i + 1] - W[i]))
                c = P[int(rng.integers(0, len(P)))] + rng.normal(scale=0.08, size=3)
            else:  # anywhere in the workspace
                while True:
                    c = rng.uniform([-1, -1, 0.0], [1, 1, 1.0]) * np.array([REACH[name], REACH[name], 1.0])
                    if np.linalg.norm(c - np.array([0, 0, 0.33])) <= REACH[name]:
                        break
            size = rng.uniform(0.05, 0.3, 3)
            R = pin.rpy.rpyToMatrix(0.0, 0.0, rng.uniform(-np.pi, np.pi))
            rb, z0, z1 = BASE[name]
            axis = np.column_stack([np.zeros(20), np.zeros(20), np.linspace(z0, z1, 20)])
            if np.min(_box_point_distance(c, R, 0.5 * size, axis)) < rb + 0.05:
                continue
            box = planner.Box(pin.SE3(R, c), size=size, tau=1e-3)
            rc = space.collision([box])
            nw = rc.num_world_pairs
            if all(float(np.min(rc.distances(q)[:nw])) >= CLEARANCE for q in W):
                boxes.append(box)
        if len(boxes) == n_boxes:
            break
        tries["restarts"] += 1
    else:
        raise RuntimeError(f"seed {seed}: could not place {n_boxes} boxes")
    z = np.zeros(robot.nv)
    problem = planner.Problem(space, times, W, z, z, obstacles=boxes)
    return problem, {"waypoints": len(W), "boxes": len(boxes), "times": times.tolist(), "tries": tries}


def straight_path_clearance(problem, n=200) -> float:
    """Smallest signed distance [m] (world and self pairs) on the straight joint path
    between consecutive waypoints (an indicator of whether the OMPL seed is needed)."""
    rc = problem.space.collision(problem.obstacles)
    W = np.asarray(problem.waypoints)
    s = np.linspace(0.0, 1.0, n)
    Q = np.concatenate([W[i] + s[:, None] * (W[i + 1] - W[i]) for i in range(len(W) - 1)])
    return float(np.min(rc.clearances(Q)))


def validate(problem, traj) -> dict:
    """Independent checks of a returned trajectory on a 1 kHz grid."""
    space = problem.space
    robot = space.robot
    out = {}
    W = np.asarray(problem.waypoints)
    q_at = np.array([traj(t) for t in problem.times])
    out["waypoint_error"] = float(np.max(np.abs(q_at - W)))
    v0 = traj.velocity(problem.times[0])
    vT = traj.velocity(problem.times[-1])
    out["end_velocity_error"] = float(max(np.max(np.abs(v0 - problem.v0)), np.max(np.abs(vT - problem.vT))))
    s = traj.sample(RATE)
    t, Q = s["t"], s["q"]
    if t[-1] < problem.times[-1] - 1e-12:  # make sure the end is in the grid
        t = np.append(t, problem.times[-1])
        Q = np.vstack([Q, traj(problem.times[-1])])
    lo, hi = np.asarray(robot.lower), np.asarray(robot.upper)
    b = np.isfinite(lo) & np.isfinite(hi)
    out["limit_margin"] = float(min(np.min(Q[:, b] - lo[b]), np.min(hi[b] - Q[:, b])))
    rc = space.collision(problem.obstacles)
    C = rc.clearances(Q)  # (P, O + 1): per box, last column the self pairs
    out["min_clearance"] = float(np.min(C))
    out["world_clearance"] = float(np.min(C[:, :-1])) if C.shape[1] > 1 else float("inf")
    out["self_clearance"] = float(np.min(C[:, -1]))
    k, j = np.unravel_index(int(np.argmin(C)), C.shape)
    out["closest"] = ("self" if j == C.shape[1] - 1 else f"box {j}") + f" at t = {t[k]:.3f} s"
    out["peak_v_ratio"] = float(np.max(np.abs(s["v"]) / np.asarray(robot.velocity_limit)))
    why = []
    if out["waypoint_error"] >= WAYPOINT_TOL:
        why.append(f"misses a waypoint by {out['waypoint_error']:.3g}")
    if out["end_velocity_error"] >= VELOCITY_TOL:
        why.append(f"end velocity off by {out['end_velocity_error']:.3g}")
    if out["limit_margin"] <= 0:
        why.append(f"leaves the joint limits by {-out['limit_margin']:.3g} at 1 kHz")
    if out["min_clearance"] <= 0:
        why.append(f"collides at 1 kHz ({out['closest']}, clearance {out['min_clearance']:.3g} m)")
    out["why"] = "; ".join(why)
    return out


def check(name: str, seed: int, dt: float, verbose: bool = False, plan_time: float = 2.0) -> dict:
    row = {"robot": name, "seed": seed, "dt": dt}
    try:
        problem, gen = random_problem(name, seed)
    except Exception as exc:  # a generator failure is reported, not hidden
        row.update(ok=False, outcome="generator", error=f"{type(exc).__name__}: {exc}")
        return row
    row.update(gen)
    row["straight_clearance"] = straight_path_clearance(problem)
    labels: dict[str, int] = {}

    def callback(info):
        labels[info.solver] = labels.get(info.solver, 0) + 1

    t0 = time.perf_counter()
    try:
        traj = planner.solve(problem, dt=dt, seed=0, plan_time=plan_time, callback=callback, verbose=verbose)
    except Exception as exc:
        row.update(ok=False, outcome="error", time=time.perf_counter() - t0, error=f"{type(exc).__name__}: {exc}",
                   solver_loops=labels)
        if not isinstance(exc, planner.PlannerError):
            row["traceback"] = traceback.format_exc()
        return row
    row["time"] = time.perf_counter() - t0
    row.update(J=float(traj.cost), iterations=int(traj.info.iterations), solver_loops=labels,
               intervals=int(traj.mesh.num_intervals))
    try:
        v = validate(problem, traj)
    except Exception as exc:
        row.update(ok=False, outcome="invalid", error=f"validation raised {type(exc).__name__}: {exc}")
        return row
    row.update(v)
    row["ok"] = not v["why"]
    row["outcome"] = "valid" if row["ok"] else "invalid"
    row["error"] = v["why"]
    return row


def _line(r: dict) -> str:
    head = f"{r['robot']} seed {r['seed']:3d}: "
    if r["outcome"] == "generator":
        return head + "GENERATOR " + r["error"]
    gen = f"wp={r['waypoints']} boxes={r['boxes']} T={r['times'][-1]:.2f}s straight={1e3 * r['straight_clearance']:+.0f}mm"
    if r["outcome"] == "error":
        return head + f"FAILED {r['time']:.1f}s {gen} | {r['error'].splitlines()[0][:300]}"
    tag = "valid" if r["ok"] else "INVALID"
    s = (f"{tag} {r['time']:.2f}s its={r['iterations']} J={r['J']:.5g} clr={1e3 * r['min_clearance']:.1f}mm "
         f"(self {1e3 * r['self_clearance']:.1f}) limit={r['limit_margin']:.3f} wp_err={r['waypoint_error']:.1e} | {gen}")
    if not r["ok"]:
        s += " | " + r["error"]
    return head + s


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robot", choices=["panda", "ur5"], default="panda")
    ap.add_argument("--seeds", nargs=2, type=int, default=[0, 20], metavar=("FIRST", "END"))
    ap.add_argument("--dt", type=float, default=0.02)
    ap.add_argument("--plan-time", type=float, default=2.0, help="OMPL time per segment [s]")
    ap.add_argument("--out", type=Path, default=None, help="one JSON line per problem")
    ap.add_argument("--verbose", action="store_true", help="the solver's per-iteration lines")
    ap.add_argument("--no-warmup", action="store_true")
    args = ap.parse_args(argv)
    robot_space(args.robot)
    if not args.no_warmup:  # numba kernels loaded / compiled outside the timings
        t0 = time.perf_counter()
        try:
            problem, _ = random_problem(args.robot, 10_000)
            planner.solve(problem.without_obstacles(), dt=args.dt)
        except planner.PlannerError:
            pass
        print(f"warm-up {time.perf_counter() - t0:.1f} s", flush=True)
    out = args.out.open("w") if args.out else None
    rows = []
    t_all = time.perf_counter()
    for seed in range(*args.seeds):
        r = check(args.robot, seed, args.dt, args.verbose, args.plan_time)
        rows.append(r)
        print(_line(r), flush=True)
        if out:
            out.write(json.dumps(r) + "\n")
            out.flush()
    solved = [r for r in rows if r["outcome"] in ("valid", "invalid")]
    valid = [r for r in rows if r["outcome"] == "valid"]
    failed = [r for r in rows if r["outcome"] != "valid"]
    times = [r["time"] for r in rows if "time" in r]
    print(f"\n{args.robot} seeds {args.seeds[0]}–{args.seeds[1] - 1} at dt = {args.dt}: {len(rows)} problems, "
          f"{len(solved)} solved (a trajectory returned), {len(valid)} valid, {len(failed)} failed or invalid; "
          f"wall {time.perf_counter() - t_all:.0f} s")
    if times:
        print(f"solve time: median {statistics.median(times):.2f} s, max {max(times):.2f} s "
              f"(seed {rows[int(np.argmax([r.get('time', -1) for r in rows]))]['seed']})")
    for r in failed:
        print(f"  seed {r['seed']}: {r['outcome']}: {r['error'].splitlines()[0][:400]}")
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
