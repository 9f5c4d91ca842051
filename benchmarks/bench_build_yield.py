"""Does a first use's background build yield the CPU to the user's own work?

Starts the first uses of some examples in an empty numba disk cache (each starts a
background build: detached processes compiling the kernels, :func:`planner.kernels.start_build`),
then, while those processes compile, runs a CPU-bound foreground loop (pure Python, one
thread) and reports its wall time over its CPU time: 1.0 when nothing else takes its
core, about (processes + 1) / cores when the builds get as much CPU as the user's session.
The same loop with no build running is the baseline.

    python benchmarks/bench_build_yield.py [--examples unicycle so3_forbidden se3_two_spheres] [--repeat 2]

Run it from another checkout with ``PYTHONPATH=<checkout>`` to compare two versions.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import textwrap
import time

FIRST_USE = textwrap.dedent("""
    import sys
    import planner
    for name in sys.argv[1:]:
        sc = planner.bundled(name)
        planner.solve(sc.problem, **sc.solver)  # the scenario's own solver settings
""")


def foreground(n: int = 20_000_000) -> tuple[float, float]:
    """(wall, CPU) seconds of a pure-Python loop of ``n`` additions."""
    t0, c0 = time.perf_counter(), time.process_time()
    x = 0
    for i in range(n):
        x += i
    return time.perf_counter() - t0, time.process_time() - c0


def build_processes(cache: str | None = None) -> list[int]:
    """Process ids of the background builds running now (Linux: /proc); with ``cache``,
    only those compiling into that numba cache (this benchmark's own)."""
    out = []
    for pid in os.listdir("/proc") if os.path.isdir("/proc") else []:
        if pid.isdigit():
            try:
                with open(f"/proc/{pid}/cmdline", "rb") as f:
                    if b"_compile_in_child" not in f.read():
                        continue
                if cache is not None:
                    with open(f"/proc/{pid}/environ", "rb") as f:
                        if f"NUMBA_CACHE_DIR={cache}".encode() not in f.read().split(b"\0"):
                            continue
                out.append(int(pid))
            except OSError:
                pass
    return out


def autogroup_nice(pid: int) -> str:
    try:
        with open(f"/proc/{pid}/autogroup") as f:
            return f.read().split()[-1]
    except OSError:
        return "-"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--examples", nargs="*", default=["unicycle", "so3_forbidden", "se3_two_spheres"])
    ap.add_argument("--repeat", type=int, default=2)
    args = ap.parse_args(argv)
    if build_processes():
        print("background builds are running already: wait for them to end", file=sys.stderr)
        return 1
    w, c = foreground()
    print(f"no build running: wall {w:.2f} s, CPU {c:.2f} s, wall/CPU {w / c:.2f}")
    for r in range(args.repeat):
        with tempfile.TemporaryDirectory() as cache:
            env = {k: v for k, v in os.environ.items() if k != "PLANNER_COMPILE"}
            env["NUMBA_CACHE_DIR"] = cache
            try:
                subprocess.run([sys.executable, "-c", FIRST_USE, *args.examples], env=env, check=True,
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=600)
                pids = build_processes(cache)
                w, c = foreground()
                groups = sorted({autogroup_nice(p) for p in pids})
                print(f"run {r + 1}: {len(pids)} build processes (autogroup nice {', '.join(groups) or '-'}): "
                      f"wall {w:.2f} s, CPU {c:.2f} s, wall/CPU {w / c:.2f}")
            finally:
                for p in build_processes(cache):  # the next run starts from an empty cache, no build
                    try:
                        os.kill(p, signal.SIGKILL)
                    except OSError:
                        pass
                time.sleep(1.0)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"load average {load:.1f}, {os.cpu_count()} cores")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
