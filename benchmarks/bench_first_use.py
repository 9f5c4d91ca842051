"""The first use after installing: what a new user waits for, in an empty numba disk cache.

For each example, in fresh processes with ``NUMBA_CACHE_DIR`` pointing at an empty
directory:

* **background** (the default): the first solve (the numpy reference while detached
  processes compile the kernels), how long the background build takes to fill the cache
  (from the first solve's start until its processes end), and the first solve of a new
  process afterwards (kernels loaded from the cache);
* **wait** (``PLANNER_COMPILE=wait``, the behaviour before background builds): the first
  solve, which compiles the kernels in the solving process (a share in a helper process);
* **warm**: the median of later solves in one process.

    python benchmarks/bench_first_use.py [--examples se3_two_spheres ...] [--dt 0.01] [--out results/first_use.md]

Times are wall-clock seconds on this machine; the load average is printed with them.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

SOLVE = textwrap.dedent("""
    import json, sys, time
    t0 = time.perf_counter()
    import planner
    t_import = time.perf_counter() - t0
    problem = planner.bundled(sys.argv[1]).problem
    times = []
    for _ in range(int(sys.argv[3])):
        t = time.perf_counter()
        traj = planner.solve(problem, dt=float(sys.argv[2]))
        times.append(time.perf_counter() - t)
    print(json.dumps({"import": t_import, "solves": times, "J": traj.cost,
                      "reference": bool(traj.info.notes.get("kernels_building")),
                      "compiled_here": bool(traj.info.notes.get("includes_compilation"))}))
""")


def _run(name: str, dt: float, repeat: int, cache: str, mode: str | None) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "PLANNER_COMPILE"}
    env["NUMBA_CACHE_DIR"] = cache
    if mode:
        env["PLANNER_COMPILE"] = mode
    r = subprocess.run([sys.executable, "-c", SOLVE, name, str(dt), str(repeat)], env=env, capture_output=True,
                       text=True, timeout=1800)
    if r.returncode != 0:
        raise RuntimeError(r.stderr)
    out = json.loads(r.stdout.strip().splitlines()[-1])
    out["stderr"] = r.stderr.strip()
    return out


def _build_end(cache: str, timeout: float = 1800.0) -> float:
    """Wait until no build holds a lock in ``cache``; the time it ended."""
    from planner.kernels import lock_held

    t0 = time.perf_counter()
    while time.perf_counter() - t0 < timeout:
        if not any(lock_held(str(f)) for f in Path(cache).rglob("planner-build-*.lock")):
            return time.perf_counter()
        time.sleep(0.2)
    raise RuntimeError("the background build did not end")


def measure(name: str, dt: float) -> dict:
    with tempfile.TemporaryDirectory() as bg, tempfile.TemporaryDirectory() as wt:
        t0 = time.perf_counter()
        first = _run(name, dt, 1, bg, None)
        t_first_end = time.perf_counter()
        build = _build_end(bg) - t0
        after = _run(name, dt, 1, bg, None)
        warm = _run(name, dt, 9, bg, None)
        wait = _run(name, dt, 1, wt, "wait")
    return {"example": name, "dt": dt, "load": os.getloadavg()[0],
            "import_s": first["import"], "first_background_s": first["solves"][0],
            "first_process_s": t_first_end - t0, "first_used_reference": first["reference"],
            "build_s": build, "next_process_first_s": after["solves"][0], "next_used_reference": after["reference"],
            "warm_median_s": sorted(warm["solves"][1:])[len(warm["solves"][1:]) // 2],
            "first_wait_s": wait["solves"][0], "wait_compiled_here": wait["compiled_here"],
            "J": [first["J"], after["J"], wait["J"]]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--examples", nargs="*", default=["se3_two_spheres", "so3_forbidden", "planar_body"])
    ap.add_argument("--dt", type=float, default=0.01)
    ap.add_argument("--out", type=Path, default=None, help="write the table (markdown) and a .json beside it")
    a = ap.parse_args(argv)
    rows = []
    for name in a.examples:
        rows.append(measure(name, a.dt))
        print(json.dumps(rows[-1]), flush=True)
    lines = ["| example | first solve, background [s] | first process incl. import [s] | build fills the cache [s] | "
             "next process, first solve [s] | warm solve [s] | first solve, PLANNER_COMPILE=wait [s] | load |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['example']} (dt = {r['dt']}) | {r['first_background_s']:.2f} | {r['first_process_s']:.1f} | "
                     f"{r['build_s']:.1f} | {r['next_process_first_s']:.2f} | {r['warm_median_s']:.3f} | "
                     f"{r['first_wait_s']:.1f} | {r['load']:.1f} |")
    table = "\n".join(lines)
    print(table)
    if a.out:
        a.out.write_text(table + "\n")
        a.out.with_suffix(".json").write_text(json.dumps(rows, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
