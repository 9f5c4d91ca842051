"""Robots in clutter: planner vs OMPL RRTConnect (+ simplification + time law) vs Drake
KinematicTrajectoryOptimization, on MotionBenchMaker's Panda scenes (issue 13).

    python -m benchmarks.bench_clutter                 # every scene x its 3 goals, 3 repeats
    python -m benchmarks.bench_clutter --repeat 5 --scenes panda_bookshelf_small
    python -m benchmarks.bench_clutter --no-profile --methods planner ompl

One process, same machine, same queries (models/panda_bookshelf_{tall,small,thin}.toml and
models/panda_table.toml, start = MBM's ready state, goals = the final waypoint and the 2
[[queries]]; T = 3 s), same collision geometry (planner's RobotCollision: convex hulls of
the Panda's collision meshes, finger boxes, the scene's boxes and cylinders).

Methods
    planner   ``planner.solve(problem, dt=0.01, seed=0, plan_time=2.0)`` (direct method,
              seeded from OMPL inside when the straight path collides). Time = the
              solve() call (seeding included) on a freshly loaded problem; numba kernels
              compiled in a warm-up solve before timing.
    ompl      benchmarks/peer_ompl.py (RRTConnect, same validity geometry, 1 cm margin;
              reduceVertices + partialShortcutPath + smoothBSpline; cubic spline in
              chord length with a quintic time law over T). Repeat r uses seed r; the
              table's metrics are seed 0's, its success column counts the seeds whose
              curve is collision-free at 1 kHz. Time = geometry build + plan + simplify
              + time law.
    drake     benchmarks/peer_drake.py (KTO, 16 control points, cubic B-spline,
              MinimumDistanceLowerBoundConstraint at 50 samples, path length + energy
              cost, duration fixed to T, position/velocity limits, straight-line initial
              guess, SNOPT). Time = build + solve.
    drake25   the same with 12 control points and 25 distance samples (the sizes of
              Drake's KTO examples): faster, but it cuts through the thin shelves
              between its samples more often.

Common evaluator (one function for every method, independent of planner's internals:
plain Pinocchio calls on the reduced Panda model)
    J = ∫ ½ τᵀ M(q)⁻¹ τ dt, τ = rnea(q, q̇, q̈) with zero gravity, M = crba(q), trapezoidal
    rule on a 1 kHz sampling of each method's trajectory, with each method's own q̇, q̈
    (planner: traj.sample; OMPL: analytic derivatives of spline ∘ time law; Drake: the
    B-spline's derivatives); :func:`kinetic_energy_J` falls back to second-order finite
    differences of q when only positions are given. Path length: Σ‖Δq‖₂ over the 1 kHz
    samples [rad]. Minimum clearance: min over the 1 kHz samples of
    ``RobotCollision.distances(q)`` (every world and self pair, exact coal signed
    distances) [m]. Max jerk: max over samples and joints of |d q̈/dt| (central
    differences of the method's own q̈ at 1 kHz) [rad/s³]. Peak |q̇|/q̇_max against the
    URDF velocity limits, the smallest joint-limit margin, end-point errors.
    Success = the method returned a trajectory, it reaches the goal (1e-6 rad), and its
    1 kHz clearance is > 0 and it stays inside the joint limits.

Results: benchmarks/results/clutter.md and clutter.json.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import json
import os
import platform
import pstats
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import pinocchio as pin

import planner

from . import peer_ompl

ROOT = Path(__file__).resolve().parents[1]
RESULTS = Path(__file__).resolve().parent / "results"
SCENES = ("panda_bookshelf_tall", "panda_bookshelf_small", "panda_bookshelf_thin", "panda_table")
RATE = 1000.0
METHOD_LABELS = {"planner": "planner", "ompl": "OMPL", "drake": "Drake", "drake25": "Drake-25"}
METHOD_DESCRIPTIONS = {
    "planner": "planner.solve(problem, dt=0.01, seed=0, plan_time=2.0), direct method seeded from OMPL",
    "ompl": "RRTConnect + reduceVertices/partialShortcutPath/smoothBSpline + cubic spline, quintic time law",
    "drake": "KTO, 16 control points, minimum distance at 50 samples, length + energy cost, SNOPT",
    "drake25": "KTO, 12 control points, minimum distance at 25 samples (the KTO tutorial's sizes), SNOPT",
}
DRAKE_VARIANTS = {"drake": {"num_control_points": 16, "collision_samples": 50},
                  "drake25": {"num_control_points": 12, "collision_samples": 25}}
GOAL_TOL = 1e-6


# ---- common evaluator -------------------------------------------------------------------
def _zero_gravity(model: pin.Model) -> pin.Model:
    m = pin.Model(model)
    m.gravity = pin.Motion.Zero()
    return m


def kinetic_energy_J(model: pin.Model, t, q, v=None, a=None) -> float:
    """J = ∫ ½ τᵀ M⁻¹ τ dt, τ = rnea₀(q, q̇, q̈) (zero gravity), trapezoidal rule on the
    samples t (n,), q (n, nq). Without v and a: second-order finite differences of q
    (np.gradient, one-sided second order at the ends). Revolute/prismatic joints only
    (q̇ = dq/dt)."""
    t = np.asarray(t, dtype=float)
    q = np.asarray(q, dtype=float)
    if v is None:
        v = np.gradient(q, t, axis=0, edge_order=2)
    if a is None:
        a = np.gradient(np.asarray(v, dtype=float), t, axis=0, edge_order=2)
    m = _zero_gravity(model)
    d = m.createData()
    f = np.empty(len(t))
    for k in range(len(t)):
        tau = pin.rnea(m, d, q[k], v[k], a[k])
        M = pin.crba(m, d, q[k])
        M = np.triu(M) + np.triu(M, 1).T
        f[k] = 0.5 * tau @ np.linalg.solve(M, tau)
    return float(np.trapezoid(f, t))


def evaluate(sample: dict, problem, q_goal, rc=None) -> dict:
    """Metrics of one method's 1 kHz sampling (see the module docstring)."""
    space = problem.space
    robot = space.robot
    t, q, v, a = sample["t"], sample["q"], sample.get("v"), sample.get("dv")
    rc = space.collision(problem.obstacles) if rc is None else rc
    J = kinetic_energy_J(robot.model, t, q, v, a)
    J_fd = kinetic_energy_J(robot.model, t, q)
    dist = np.array([rc.distances(qk) for qk in q])  # (n, pairs)
    k, p = np.unravel_index(int(np.argmin(dist)), dist.shape)
    acc = a if a is not None else np.gradient(np.gradient(q, t, axis=0), t, axis=0)
    jerk = np.gradient(np.asarray(acc), t, axis=0)
    vel = v if v is not None else np.gradient(q, t, axis=0)
    lower, upper = np.asarray(robot.lower), np.asarray(robot.upper)
    margin = float(min(np.min(q - lower), np.min(upper - q)))
    goal_err = float(np.max(np.abs(q[-1] - q_goal)))
    start_err = float(np.max(np.abs(q[0] - problem.waypoints[0])))
    clear = float(dist[k, p])
    return {
        "J": J,
        "J_fd": J_fd,
        "path_length": float(np.sum(np.linalg.norm(np.diff(q, axis=0), axis=1))),
        "min_clearance": clear,
        "min_pair": " - ".join(rc.pair_names()[p]),
        "min_time": float(t[k]),
        "max_jerk": float(np.max(np.abs(jerk))),
        "peak_v_ratio": float(np.max(np.abs(vel) / np.asarray(robot.model.velocityLimit))),
        "limit_margin": margin,
        "end_error": max(goal_err, start_err),
        "end_speed": float(max(np.max(np.abs(vel[0])), np.max(np.abs(vel[-1])))),
        "valid": bool(clear > 0 and margin > 0 and max(goal_err, start_err) < GOAL_TOL),
    }


# ---- queries ------------------------------------------------------------------------------
def queries(scenes=SCENES):
    """[(label, scene, index)]: every scene's final waypoint (goal 0) and its [[queries]]."""
    out = []
    for name in scenes:
        sc = planner.load_scenario(ROOT / "models" / f"{name}.toml")
        for i in range(1 + len(sc.queries)):
            out.append((f"{name.replace('panda_', '')}/g{i}", name, i))
    return out


def load_problem(scene: str, i: int):
    """A freshly loaded problem (its caches empty) for goal i of ``scene``."""
    sc = planner.load_scenario(ROOT / "models" / f"{scene}.toml")
    return sc.problem if i == 0 else sc.query_problem(i - 1)


# ---- methods --------------------------------------------------------------------------------
def run_planner(scene, i, repeat, plan_time=2.0):
    times, traj, err = [], None, ""
    for r in range(repeat):
        p = load_problem(scene, i)
        t0 = time.perf_counter()
        try:
            traj = planner.solve(p, dt=0.01, seed=0, plan_time=plan_time)
        except planner.SolverError as exc:
            err = str(exc).splitlines()[0]
            traj = None
        times.append(time.perf_counter() - t0)
        if traj is None:
            break
    out = {"time": statistics.median(times), "times": times, "returned": traj is not None, "message": err}
    if traj is not None:
        out["sample"] = traj.sample(RATE)
        out["own_J"] = float(traj.cost_terms["acceleration"])
        out["own_cost"] = float(traj.cost)
        out["iterations"] = int(traj.info.iterations)
        out["problem"] = traj.problem
    return out


def run_ompl(scene, i, repeat, plan_time=2.0):
    runs = []
    for r in range(repeat):
        p = load_problem(scene, i)
        res = peer_ompl.solve_ompl(p, seed=r, plan_time=plan_time)
        runs.append(res)
    res0 = runs[0]
    out = {"time": statistics.median([x.time_total for x in runs]),
           "times": [x.time_total for x in runs],
           "time_parts": {"build": res0.time_build, "plan": res0.time_plan,
                          "simplify": res0.time_simplify, "param": res0.time_param},
           "returned": res0.success, "message": res0.message, "runs": runs,
           "notes": res0.notes, "margin": res0.margin}
    if res0.success:
        out["sample"] = res0.sample(RATE)
    return out


def run_drake(scene, i, repeat, **kw):
    from . import peer_drake

    runs = []
    for r in range(repeat):
        p = load_problem(scene, i)
        rc = p.space.collision(p.obstacles)
        dend = min(float(np.min(rc.distances(q))) for q in (p.waypoints[0], p.waypoints[-1]))
        runs.append(peer_drake.solve_kto(p, end_clearance=dend, **kw))
    r0 = runs[0]
    out = {"time": statistics.median([x.time_total for x in runs]),
           "times": [x.time_total for x in runs],
           "time_parts": {"build": statistics.median([x.time_build for x in runs]),
                          "solve": statistics.median([x.time_solve for x in runs])},
           "returned": r0.success, "message": r0.message, "solver": r0.solver,
           "num_pairs": r0.num_pairs, "notes": r0.notes}
    # a non-converged SNOPT result is still sampled (reported, not counted as success)
    out["sample"] = r0.sample(RATE)
    return out


def profile_planner(scene, i, top=18) -> str:
    p = load_problem(scene, i)
    pr = cProfile.Profile()
    t0 = time.perf_counter()
    pr.enable()
    try:
        planner.solve(p, dt=0.01, seed=0, plan_time=2.0)
    finally:
        pr.disable()
    wall = time.perf_counter() - t0
    s = io.StringIO()
    st = pstats.Stats(pr, stream=s)
    st.sort_stats("tottime").print_stats(top)
    s2 = io.StringIO()
    pstats.Stats(pr, stream=s2).sort_stats("cumulative").print_stats(top)
    return f"wall {wall:.2f} s (under cProfile)\n\n-- by own time --\n" + _trim(s.getvalue()) + \
        "\n-- by cumulative time --\n" + _trim(s2.getvalue())


def _trim(text: str) -> str:
    lines = text.splitlines()
    for k, line in enumerate(lines):
        if line.strip().startswith("ncalls"):
            return "\n".join(lines[k:]).replace(str(ROOT) + "/", "").replace(sys.prefix + "/", "")
    return text


# ---- report ---------------------------------------------------------------------------------
def _fmt(x, spec=".3g"):
    if x is None or (isinstance(x, float) and not np.isfinite(x)):
        return "–"
    return format(x, spec)


def _ratio(a, b):
    return a / b if (a is not None and b not in (None, 0)) else None


def report(rows, meta) -> str:
    methods = meta["methods"]
    L = ["# Robots in clutter: planner vs OMPL RRTConnect vs Drake KTO (Panda, MotionBenchMaker scenes)", ""]
    L.append(f"Generated by `python -m benchmarks.bench_clutter` on {meta['date']}; {meta['machine']}; "
             f"load average before/after: {meta['load_before']} / {meta['load_after']}; "
             f"{meta['repeat']} repeats per method and query (time = median).")
    L.append("")
    L.append("Versions: " + ", ".join(f"{k} {v}" for k, v in meta["versions"].items())
             + f"; planner code: {meta.get('git', 'unknown')}")
    L.append("")
    L.append("Every scene × its 3 goals (goal 0 = the file's final waypoint, goals 1-2 its [[queries]]), "
             "start = MBM ready state, T = 3 s, zero end velocities. J = ∫ ½ τᵀM⁻¹τ dt (common evaluator, "
             "1 kHz), length = Σ‖Δq‖ [rad], clearance = min over 1 kHz samples of coal signed distances of "
             "planner's RobotCollision (convex hulls) [mm], jerk = max |dq̈/dt| [rad/s³], v/vmax = peak joint "
             "speed over the URDF limit. ✓ = returned, reaches the goal, clear at 1 kHz and inside the joint "
             "limits; ✗c = returned but collides (or leaves the limits) at 1 kHz; ✗ = no trajectory. OMPL's "
             "`ok` counts the seeds (of the repeats) whose curve is valid; its metrics are seed 0's.")
    L.append("")
    names = {m: METHOD_LABELS.get(m, m) for m in methods}
    L.append("| query | " + " | ".join(f"ok {names[m]}" for m in methods) + " | "
             + " | ".join(f"t {names[m]} [s]" for m in methods) + " | "
             + " | ".join(f"J {names[m]}" for m in methods) + " |")
    L.append("|---|" + "---|" * len(methods) + "---:|" * (2 * len(methods)))
    for row in rows:
        oks, ts, js = [], [], []
        for m in methods:
            r = row.get(m)
            if r is None:
                oks.append("–"), ts.append("–"), js.append("–")
                continue
            ev = r.get("eval")
            ok = "✓" if r["success"] else ("✗c" if ev is not None else "✗")
            if m == "ompl":
                ok += f" {r['seed_valid']}/{len(r['times'])}"
            oks.append(ok)
            ts.append(_fmt(r["time"]))
            js.append(_fmt(ev["J"]) if ev is not None else "–")
        L.append(f"| {row['query']} | " + " | ".join(oks) + " | " + " | ".join(ts) + " | " + " | ".join(js) + " |")
    for m in methods:
        L.append("")
        L.append(f"### {names[m]}: {METHOD_DESCRIPTIONS.get(m, '')}")
        L.append("")
        L.append("| query | ok | time [s] | times [s] | J | J (FD of q) | length [rad] | clearance [mm] | closest pair | "
                 "max jerk | v/vmax | limit margin [rad] | note |")
        L.append("|---|---|---:|---|---:|---:|---:|---:|---|---:|---:|---:|---|")
        for row in rows:
            r = row.get(m)
            if r is None:
                continue
            ev = r.get("eval")
            ok = "✓" if r["success"] else ("✗c" if ev is not None else "✗")
            note = r.get("message", "") or ""
            if m == "planner" and "iterations" in r:
                note = f"{r['iterations']} iterations" + (f"; {note}" if note else "")
            if m == "ompl":
                tp = r["time_parts"]
                note = (f"seeds valid {r['seed_valid']}/{len(r['times'])}; seed 0: build {tp['build']:.3f}, plan "
                        f"{tp['plan']:.3f}, simplify {tp['simplify']:.3f} s; {r['notes'].get('simplified_vertices', '–')} "
                        f"vertices; margin {1e3 * r['margin']:.1f} mm")
            if m.startswith("drake"):
                tp = r["time_parts"]
                note = f"{r['solver']} {r['message'].replace('SolutionResult.', '')}; build {tp['build']:.3f}, solve {tp['solve']:.3f} s"
            times = ", ".join(f"{x:.3g}" for x in r["times"])
            if ev is None:
                L.append(f"| {row['query']} | {ok} | {_fmt(r['time'])} | {times} | – | – | – | – | – | – | – | – | {note} |")
            else:
                L.append(f"| {row['query']} | {ok} | {_fmt(r['time'])} | {times} | {_fmt(ev['J'])} | {_fmt(ev['J_fd'])} | "
                         f"{_fmt(ev['path_length'])} | {_fmt(1e3 * ev['min_clearance'], '.1f')} | {ev['min_pair']} | "
                         f"{_fmt(ev['max_jerk'])} | {_fmt(ev['peak_v_ratio'], '.2f')} | {_fmt(ev['limit_margin'], '.3f')} | {note} |")
    L.append("")
    s = meta["summary"]
    L.append("## Summary")
    L.append("")
    L.append("| method | success | median time [s] | median J | median length | median clearance [mm] | median max jerk |")
    L.append("|---|---:|---:|---:|---:|---:|---:|")
    for m in methods:
        x = s[m]
        L.append(f"| {m} | {x['success']}/{x['n']} | {_fmt(x['median_time'])} | {_fmt(x['median_J'])} | "
                 f"{_fmt(x['median_length'])} | {_fmt(x['median_clearance_mm'], '.1f')} | {_fmt(x['median_jerk'])} |")
    L.append("")
    if "ratios" in s:
        L.append("Ratios, planner ÷ peer, per query where both succeed (median [min, max]):")
        L.append("")
        for peer, rr in s["ratios"].items():
            L.append(f"- vs {peer}: time {_fmt(rr['time']['median'])} [{_fmt(rr['time']['min'])}, "
                     f"{_fmt(rr['time']['max'])}] (n = {rr['n']}); J {_fmt(rr['J']['median'])} "
                     f"[{_fmt(rr['J']['min'])}, {_fmt(rr['J']['max'])}]; planner J lower on "
                     f"{rr['J_lower']}/{rr['n']}; ratio of median times {_fmt(rr['median_time_ratio'])}")
        L.append("")
    L.append("## Targets (issue 13)")
    L.append("")
    for line in s.get("targets", []):
        L.append(f"- {line}")
    L.append("")
    if meta.get("checks"):
        L.append("## Checks")
        L.append("")
        for line in meta["checks"]:
            L.append(f"- {line}")
        L.append("")
    if meta.get("profile"):
        L.append(f"## Profile of one planner solve ({meta['profile_query']})")
        L.append("")
        L.append("```")
        L.append(meta["profile"].rstrip())
        L.append("```")
        L.append("")
    return "\n".join(L)


def summarise(rows, methods):
    s = {}
    for m in methods:
        rs = [row[m] for row in rows if m in row]
        ok = [r for r in rs if r["success"]]
        ev = [r["eval"] for r in ok]
        s[m] = {
            "n": len(rs), "success": len(ok),
            "median_time": statistics.median([r["time"] for r in rs]) if rs else None,
            "median_time_success": statistics.median([r["time"] for r in ok]) if ok else None,
            "median_J": statistics.median([e["J"] for e in ev]) if ev else None,
            "median_length": statistics.median([e["path_length"] for e in ev]) if ev else None,
            "median_clearance_mm": 1e3 * statistics.median([e["min_clearance"] for e in ev]) if ev else None,
            "median_jerk": statistics.median([e["max_jerk"] for e in ev]) if ev else None,
        }
    ratios = {}
    if "planner" in methods:
        for peer in methods:
            if peer == "planner":
                continue
            both = [row for row in rows if row.get("planner", {}).get("success") and row.get(peer, {}).get("success")]
            tr = [row["planner"]["time"] / row[peer]["time"] for row in both]
            jr = [row["planner"]["eval"]["J"] / row[peer]["eval"]["J"] for row in both]
            st = lambda x: {"median": statistics.median(x), "min": min(x), "max": max(x)} if x else \
                {"median": None, "min": None, "max": None}
            ratios[peer] = {"n": len(both), "time": st(tr), "J": st(jr),
                            "J_lower": sum(j < 1 for j in jr),
                            "median_time_ratio": _ratio(s["planner"]["median_time"], s[peer]["median_time"])}
        s["ratios"] = ratios
        tg = []
        if "ompl" in methods:
            solved = [row["query"] for row in rows if row["ompl"]["success"]]
            missed = [q for q in solved if not next(r for r in rows if r["query"] == q)["planner"]["success"]]
            found = [row["query"] for row in rows if row["ompl"]["returned"]]
            missed_f = [q for q in found if not next(r for r in rows if r["query"] == q)["planner"]["success"]]
            tg.append(f"planner succeeds on every query OMPL solves: {'met' if not missed else 'MISSED'} "
                      f"(OMPL valid at 1 kHz on {len(solved)}, planner misses {missed or 'none'}; OMPL finds a "
                      f"path on {len(found)}, planner misses {missed_f or 'none'} of those)")
        mt = s["planner"]["median_time"]
        tg.append(f"planner median solve ≤ 100 ms: {'met' if mt is not None and mt <= 0.1 else 'MISSED'} "
                  f"(median {_fmt(mt)} s)")
        for peer in [m for m in ratios if m.startswith("drake")]:
            r = ratios[peer]["median_time_ratio"]
            tg.append(f"≥ 10× faster than {METHOD_LABELS[peer]} KTO: {'met' if r is not None and r <= 0.1 else 'MISSED'} "
                      f"(planner ÷ {METHOD_LABELS[peer]} median time {_fmt(r)}; per-query median where both "
                      f"succeed {_fmt(ratios[peer]['time']['median'])})")
        for peer in ratios:
            rr = ratios[peer]
            tg.append(f"J lower than {peer} on every query: "
                      f"{'met' if rr['n'] and rr['J_lower'] == rr['n'] else 'MISSED'} "
                      f"({rr['J_lower']}/{rr['n']} where both succeed; median ratio {_fmt(rr['J']['median'])})")
        s["targets"] = tg
    return s


def _versions():
    out = {"python": platform.python_version(), "pin": pin.__version__, "numpy": np.__version__}
    for mod in ("coal", "ompl", "pydrake", "scipy", "numba"):
        try:
            m = __import__(mod)
            out[mod] = getattr(m, "__version__", "")
        except Exception:
            out[mod] = "not installed"
    try:
        from importlib.metadata import version

        out["pydrake"] = version("drake")
        out["ompl"] = version("ompl")
        out["planner"] = planner.__version__ if hasattr(planner, "__version__") else version("planner")
    except Exception:
        pass
    return out


def _git_state() -> str:
    import subprocess

    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                              text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "planner"], cwd=ROOT,
                               capture_output=True, text=True, check=True).stdout.split("\n")
        dirty = [line[3:] for line in dirty if line.strip()]
    except Exception:
        return "unknown"
    return head + (f" + uncommitted edits in {', '.join(dirty)}" if dirty else "")


def _load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def _strip(row):
    """JSON-able copy of a row (no samples, no result objects)."""
    out = {"query": row["query"], "scene": row["scene"], "goal": row["goal"]}
    for m in METHOD_LABELS:
        if m in row:
            out[m] = {k: v for k, v in row[m].items() if k not in ("sample", "runs", "problem")}
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", nargs="+", default=list(SCENES))
    ap.add_argument("--goals", nargs="+", type=int, default=None, help="goal indices (default all)")
    ap.add_argument("--methods", nargs="+", default=["planner", "ompl", "drake", "drake25"],
                    choices=["planner", "ompl", "drake", "drake25"])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--no-profile", action="store_true")
    ap.add_argument("--drake-cost", default="energy", choices=("energy", "accel"))
    ap.add_argument("--out", default=str(RESULTS))
    args = ap.parse_args(argv)

    methods = list(args.methods)
    if any(m.startswith("drake") for m in methods):
        from . import peer_drake

        ok, why = peer_drake.available()
        if not ok:
            print(f"drake skipped: {why}")
            methods = [m for m in methods if not m.startswith("drake")]
    load_before = _load()
    git_state = _git_state()
    qs = [q for q in queries(args.scenes) if args.goals is None or q[2] in args.goals]
    if "planner" in methods:  # compile / load the numba kernels outside the timings
        t0 = time.perf_counter()
        try:
            planner.solve(load_problem(qs[0][1], qs[0][2]), dt=0.01, seed=0)
        except planner.SolverError:
            pass
        print(f"warm-up solve {time.perf_counter() - t0:.1f} s", flush=True)
    rows, checks = [], []
    for label, scene, i in qs:
        row = {"query": label, "scene": scene, "goal": i}
        p = load_problem(scene, i)
        rc = p.space.collision(p.obstacles)
        q_goal = np.asarray(p.waypoints[-1])
        for m in methods:
            if m == "planner":
                r = run_planner(scene, i, args.repeat)
            elif m == "ompl":
                r = run_ompl(scene, i, args.repeat)
            else:
                r = run_drake(scene, i, args.repeat, cost=args.drake_cost, **DRAKE_VARIANTS[m])
            if r.get("sample") is not None:
                r["eval"] = evaluate(r["sample"], p, q_goal, rc)
                r["success"] = bool(r["returned"] and r["eval"]["valid"])
            else:
                r["eval"] = None
                r["success"] = False
            if m == "ompl":
                valid = 0
                for x in r["runs"]:
                    if x.success:
                        e = x.sample(RATE)
                        d = min(float(np.min(rc.distances(qk))) for qk in e["q"])
                        valid += d > 0
                r["seed_valid"] = valid
            if m == "planner" and r.get("eval") is not None:
                checks.append(f"{label}: planner's own acceleration term {r['own_J']:.6g}, common evaluator "
                              f"{r['eval']['J']:.6g} (own derivatives), {r['eval']['J_fd']:.6g} (finite "
                              f"differences of q)")
            row[m] = r
            ev = r.get("eval") or {}
            print(f"{label:28s} {m:8s} ok={r['success']!s:5s} t={r['time']:.3f}s "
                  f"J={ev.get('J', float('nan')):.4g} clr={1e3 * ev.get('min_clearance', float('nan')):.1f}mm "
                  f"len={ev.get('path_length', float('nan')):.3g} {r.get('message', '')[:80]}", flush=True)
        rows.append(row)
    summary = summarise(rows, methods)
    meta = {"date": time.strftime("%Y-%m-%d %H:%M"), "machine": f"{platform.machine()}, {os.cpu_count()} cores "
            f"(shared with other jobs)", "repeat": args.repeat, "methods": methods, "versions": _versions(),
            "load_before": load_before, "summary": summary, "git": git_state, "checks": checks,
            "drake_options": {"cost": args.drake_cost, **DRAKE_VARIANTS}}
    if "planner" in methods and not args.no_profile:
        # the slowest successful planner query
        cand = [r for r in rows if r["planner"]["returned"]] or rows
        worst = max(cand, key=lambda r: r["planner"]["time"])
        meta["profile_query"] = worst["query"]
        meta["profile"] = profile_planner(worst["scene"], worst["goal"])
    meta["load_after"] = _load()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "clutter.md").write_text(report(rows, meta))
    (out / "clutter.json").write_text(json.dumps({"meta": meta, "rows": [_strip(r) for r in rows]},
                                                 indent=1, default=_json_default))
    print(report(rows, meta))
    return rows, meta


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    return str(o)


if __name__ == "__main__":
    main()
