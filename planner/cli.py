"""The ``planner`` command line: ``python -m planner {demo,solve,batch,list}``.

* ``planner demo [NAME] [--out DIR]`` — run one of the paper's examples (default
  ``se3_two_spheres``): solve, print a report, write the HTML animation, the PNG plots
  and the trajectory (.npz, .csv) into DIR.
* ``planner solve SCENARIO.toml --out DIR`` — the same for a scenario file (format:
  :mod:`planner.scenario`); a bundled scenario may be named without its path.
* ``planner batch SCENARIO.toml... --out DIR [--scheduler tcp://HOST:PORT] [--workers N]`` —
  many scenario files in parallel on Dask (:mod:`planner.batch`): DIR/NAME per scenario as
  ``solve`` writes it, DIR/summary.csv; exit 3 when some failed, re-runs skip finished ones.
* ``planner list`` — the demos and the bundled scenario files.

Exit codes: 0 success, 2 bad input (malformed scenario file, ProblemError, bad command
line), 3 the solver failed (SolverError), 1 anything else (e.g. an output folder that
cannot be written). Errors are one line on stderr, without a traceback.

:func:`planner.app.run_case` is the pipeline of ``demo`` and ``solve``; the scripts in
``demos/`` are short API examples of the same cases.
"""

from __future__ import annotations

import argparse
import math
import pathlib
import sys
import textwrap
import time
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from .app import (  # noqa: F401  (re-exported: scripts and tests call them here)
    certificate_lines, moving_obstacle_lines, report, run_case, scenario_settings, timing_lines,
    write_outputs,
)

EXIT_OK, EXIT_ERROR, EXIT_INPUT, EXIT_SOLVER = 0, 1, 2, 3


# ------------------------------------------------------------------------- demos
@dataclass
class Demo:
    """A demo: a bundled scenario file, run with its problem, ``[solver]`` table (method,
    dt, tol, ...; ``--fast``: its ``fast_dt``, see :meth:`planner.Scenario.settings`) and
    ``[view]`` table."""

    name: str
    #: the bundled scenario file ``models/<scenario>.toml``
    scenario: str
    description: str
    #: scenario -> a collision-free initial trajectory (``guess=`` of planner.solve), for
    #: problems whose straight path collides
    guess: Callable[[Any], Any] | None = None


def ur5_via_guess(sc):
    """A collision-free initial trajectory for the UR5 table scene ``sc``: the straight
    joint path swings the arm through the post, so solve first through a via configuration
    at mid-time that folds the arm in front of it (shoulder lift −1.0 rad, elbow +0.7 rad
    from the midpoint of the two waypoints), on the knots of ``--fast`` (the file's
    ``fast_dt``)."""
    import planner

    problem = sc.problem
    q0, q1 = problem.waypoints[0], problem.waypoints[-1]
    via = 0.5 * (q0 + q1) + np.array([0.0, -1.0, 0.7, 0.0, 0.0, 0.0])
    t0, t1 = problem.times[0], problem.times[-1]
    detour = planner.Problem(problem.space, [t0, 0.5 * (t0 + t1), t1], [q0, via, q1], problem.v0,
                             problem.vT, sigma=problem.sigma, obstacles=problem.obstacles)
    return planner.solve(detour, dt=sc.settings(fast=True)["dt"])


DEMOS: dict[str, Demo] = {d.name: d for d in (
    Demo("se3_two_spheres", "se3_two_spheres",
         "the paper's SE(3) example: J = M = I, two spheres, T = 1.87 s"),
    Demo("se3_hector", "se3_hector",
         "the same data with the hector quadrotor's inertia, drawn with its mesh"),
    Demo("so3_forbidden_orientation", "so3_forbidden",
         "an attitude on SO(3) (non-symmetric inertia) avoiding a forbidden orientation cone"),
    Demo("unicycle", "unicycle", "the paper's unicycle (knife edge, vy = 0) between two disks "
         "(nearest admissible data)"),
    Demo("planar_body", "planar_body",
         "a free rigid body on SE(2) on the unicycle's data (no velocity constraint)"),
    Demo("panda_bookshelf", "panda_bookshelf_tall", "the Panda reaching from its ready pose into "
         "MotionBenchMaker's tall bookshelf (models/panda_bookshelf_tall.toml)"),
    Demo("ur5_table", "ur5_table", "a UR5 over a table, around a post (models/ur5_table.toml; "
         "seeded through a via configuration)", guess=ur5_via_guess),
    Demo("se3_moving_sphere", "se3_moving_sphere", "a rigid body passing behind a sphere that "
         "crosses its path at 2.5 m/s (models/se3_moving_sphere.toml)"),
    Demo("timing", "timing", "optimal waypoint times: the hector quadrotor through four unevenly "
         "spaced gates, J before and after (models/timing.toml)"),
)}
DEFAULT_DEMO = "se3_two_spheres"


def _demo_options(p: argparse.ArgumentParser, default_out: str | None) -> None:
    p.add_argument("--out", type=pathlib.Path, default=None if default_out is None else pathlib.Path(default_out),
                   help="output folder (default: %(default)s)" if default_out else
                   "output folder (default: out/NAME)")
    p.add_argument("--dt", type=float, default=None, help="knot spacing [s] (default: the scenario's [solver].dt)")
    p.add_argument("--method", default=None,
                   help="solver method: direct, shooting, paper (default: the scenario's, direct)")
    p.add_argument("--fast", action="store_true",
                   help="coarse knots for a quick check (the scenario's [solver].fast_dt)")
    _output_options(p)


def _output_options(p: argparse.ArgumentParser) -> None:
    """The output switches shared by the demos and ``planner solve``."""
    p.add_argument("--live", action="store_true", help="also serve the animation on 127.0.0.1 (meshcat)")
    p.add_argument("--open", action="store_true", help="open the animation in a web browser")
    p.add_argument("--show", action="store_true", help="show the figures on screen")
    p.add_argument("--no-html", action="store_true", help="do not write the HTML animation")
    p.add_argument("--no-plots", action="store_true", help="do not write the PNG figures")
    p.add_argument("-q", "--quiet", action="store_true", help="no per-iteration progress")


def _run_demo(demo: Demo, args) -> int:
    from planner.scenario import bundled

    sc = bundled(demo.scenario)
    method, dt, options = scenario_settings(sc, args.method, args.dt, args.fast)
    out = args.out if args.out is not None else pathlib.Path("out") / demo.name
    if demo.guess is not None:
        options["guess"] = demo.guess(sc)
    run_case(sc.problem, out, demo.name, body=sc.view.get("body", "auto"), method=method, dt=dt,
             options=options, html=not args.no_html, plots=not args.no_plots, live=args.live,
             open_browser=args.open, show=args.show, verbose=not args.quiet,
             fps=float(sc.view.get("fps", 30.0)))
    return EXIT_OK


class _Unavailable(Exception):
    pass


def _guard(fn: Callable[[], int]) -> int:
    """Run ``fn`` and turn planner errors into a one-line message and an exit code."""
    from planner.errors import ProblemError, SolverError

    try:
        return fn()
    except ProblemError as exc:  # includes ScenarioError
        print(f"planner: error: {exc}", file=sys.stderr)
        return EXIT_INPUT
    except SolverError as exc:
        print(f"planner: solver failed: {exc}", file=sys.stderr)
        return EXIT_SOLVER
    except _Unavailable as exc:
        print(f"planner: error: {exc}", file=sys.stderr)
        return EXIT_ERROR
    except OSError as exc:
        print(f"planner: error: {exc}", file=sys.stderr)
        return EXIT_ERROR
    except KeyboardInterrupt:
        print("planner: interrupted", file=sys.stderr)
        return 130


# ------------------------------------------------------------------ subcommands
def _cmd_demo(args) -> int:
    if args.name not in DEMOS:
        print(f"planner: error: unknown demo {args.name!r}; demos: {', '.join(DEMOS)}", file=sys.stderr)
        return EXIT_INPUT
    return _run_demo(DEMOS[args.name], args)


def _cmd_solve(args) -> int:
    from planner.scenario import load_scenario, resolve_scenario

    sc = load_scenario(resolve_scenario(args.scenario))
    method, dt, solver = scenario_settings(sc, args.method, args.dt, args.fast,
                                           {k: getattr(args, k) for k in ("tol", "max_iter",
                                                                          "optimize_times")})
    out = args.out if args.out is not None else pathlib.Path("out") / sc.name
    if sc.description:
        print(f"{sc.name}: {sc.description}")
    run_case(sc.problem, out, sc.name, body=args.body or sc.view.get("body", "auto"), method=method,
             dt=dt, options=solver, html=not args.no_html, plots=not args.no_plots, live=args.live,
             open_browser=args.open, show=args.show, verbose=not args.quiet,
             fps=float(sc.view.get("fps", 30.0)))
    return EXIT_OK


def _cmd_list(args) -> int:
    from planner.scenario import ScenarioError, bundled_scenarios, load_scenario

    print("demos (planner demo NAME):")
    for d in DEMOS.values():
        print(f"  {d.name:<28s} {d.description}")
    print("\nbundled scenarios (planner solve NAME or PATH):")
    found = bundled_scenarios()
    if not found:
        print("  (none found)")
    for name, path in found.items():
        try:
            desc = load_scenario(path).description
        except ScenarioError as exc:
            desc = f"(invalid: {exc})"
        print(f"  {name:<28s} {path}")
        if desc:
            print(textwrap.fill(desc, 96, initial_indent=" " * 31, subsequent_indent=" " * 31))
    return EXIT_OK


# ------------------------------------------------------------------------ batch
#: the file that makes an output folder of ``planner batch`` complete (written last)
DONE_MARKER = "done.json"
SUMMARY_FIELDS = ("name", "status", "J", "seconds", "error")


@dataclass
class _BatchEntry:
    folder: str          # DIR/<folder>: the file's stem (made unique)
    path: pathlib.Path   # absolute path of the scenario file
    digest: str          # sha256 of the file's bytes and the batch settings


def _batch_entries(scenarios: list[str], settings_key: str) -> list[_BatchEntry]:
    import hashlib

    from planner.scenario import ScenarioError, resolve_scenario

    used: set[str] = set()
    entries = []
    for a in scenarios:
        try:
            path = resolve_scenario(a)
        except ScenarioError:  # reported by the worker that reads it, as a failed row
            path = pathlib.Path(a)
        path = path.expanduser().absolute()
        base = path.stem or "scenario"
        folder, k = base, 2
        while folder in used:
            folder, k = f"{base}-{k}", k + 1
        used.add(folder)
        h = hashlib.sha256(settings_key.encode())
        try:
            h.update(path.read_bytes())
        except OSError:
            h.update(b"\0unreadable")
        entries.append(_BatchEntry(folder, path, h.hexdigest()))
    return entries


def _batch_complete(folder: pathlib.Path, digest: str) -> dict | None:
    """The marker of a complete output folder made from the same file and settings, else None."""
    import json

    try:
        marker = json.loads((folder / DONE_MARKER).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(marker, dict) or marker.get("digest") != digest or marker.get("status") != "ok":
        return None
    return marker


def _batch_commit(out: pathlib.Path, entry: _BatchEntry, res, files: dict[str, bytes]) -> dict:
    """Write one solved scenario's folder atomically: into DIR/.tmp-NAME, the marker last,
    then renamed to DIR/NAME (a stale or incomplete DIR/NAME is replaced)."""
    import json
    import os
    import shutil

    final, tmp = out / entry.folder, out / f".tmp-{entry.folder}"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    for name, data in files.items():
        (tmp / name).write_bytes(data)
    marker = {"name": res.name, "scenario": str(entry.path), "digest": entry.digest, "status": "ok",
              "J": res.trajectory.cost, "seconds": res.seconds, "worker": res.worker,
              "files": sorted(files), "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    (tmp / DONE_MARKER).write_text(json.dumps(marker, indent=1) + "\n", encoding="utf-8")
    if final.exists():
        shutil.rmtree(final)
    os.replace(tmp, final)
    return marker


def _batch_row(folder: str, ok: bool, cost=None, seconds=None, error=None) -> dict:
    return {"name": folder, "status": "ok" if ok else "failed",
            "J": "" if cost is None else f"{cost:.12g}",
            "seconds": "" if seconds is None or math.isnan(seconds) else f"{seconds:.4f}",
            "error": "" if error is None else " ".join(str(error).split())}


def _batch_summary(out: pathlib.Path, entries: list[_BatchEntry], rows: dict[str, dict]) -> None:
    """DIR/summary.csv, one row per finished scenario in the command line's order (atomic)."""
    import csv
    import os

    tmp = out / ".summary.csv.tmp"
    with tmp.open("w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=SUMMARY_FIELDS)
        w.writeheader()
        for e in entries:
            if e.folder in rows:
                w.writerow(rows[e.folder])
    os.replace(tmp, out / "summary.csv")


def _cmd_batch(args) -> int:
    import json

    from planner import batch

    out: pathlib.Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    render = {"html": not args.no_html, "plots": not args.no_plots, "body": args.body}
    settings = batch.Settings(method=args.method, dt=args.dt, fast=args.fast,
                              options={k: getattr(args, k) for k in ("tol", "max_iter")
                                       if getattr(args, k) is not None}, render=render)
    key = json.dumps({"method": args.method, "dt": args.dt, "fast": args.fast, "tol": args.tol,
                      "max_iter": args.max_iter, **render}, sort_keys=True)
    entries = _batch_entries(args.scenarios, key)
    rows: dict[str, dict] = {}
    todo = []
    for e in entries:
        marker = _batch_complete(out / e.folder, e.digest)
        if marker is None:
            todo.append(e)
        else:
            rows[e.folder] = _batch_row(e.folder, True, marker.get("J"), marker.get("seconds"))
    _batch_summary(out, entries, rows)
    say = (lambda m: None) if args.quiet else batch.echo
    print(f"planner batch: {len(entries)} scenario(s), {len(entries) - len(todo)} already done, "
          f"{len(todo)} to solve -> {out}", file=sys.stderr, flush=True)
    client = None
    if todo and args.scheduler:
        from distributed import Client

        try:
            client = Client(args.scheduler, timeout="30s", set_as_default=False)
        except (OSError, TimeoutError) as exc:
            raise _Unavailable(f"cannot connect to the scheduler {args.scheduler}: {exc}") from None
        if args.workers:
            client.wait_for_workers(args.workers, timeout=300)
    results = batch.iter_results([e.path for e in todo], settings, client=client,
                                 n_workers=args.workers, progress=args.progress)
    try:
        for i, res, files in results:
            e = todo[i]
            if res.ok:
                try:
                    _batch_commit(out, e, res, files or {})
                except OSError as exc:
                    res.ok, res.error = False, f"writing {out / e.folder}: {exc}"
            rows[e.folder] = _batch_row(e.folder, res.ok, res.trajectory.cost if res.ok else None,
                                        res.seconds, res.error)
            _batch_summary(out, entries, rows)
            if res.ok:
                say(f"ok      {e.folder}: J = {res.trajectory.cost:.6g} ({res.seconds:.2f} s)")
            else:
                say(f"failed  {e.folder}: {res.error}")
    except KeyboardInterrupt:
        _batch_summary(out, entries, rows)
        print(f"planner: interrupted: {len(rows)} of {len(entries)} scenario(s) finished and kept "
              f"(summary in {out / 'summary.csv'}); run the same command again to solve the rest",
              file=sys.stderr, flush=True)
        try:
            results.close()
        except KeyboardInterrupt:
            pass
        return 130
    finally:
        results.close()
        if client is not None:
            client.close()
    failed = [r for r in rows.values() if r["status"] != "ok"]
    print(f"planner batch: {len(rows) - len(failed)} solved, {len(failed)} failed; summary in "
          f"{out / 'summary.csv'}", file=sys.stderr, flush=True)
    return EXIT_SOLVER if failed else EXIT_OK


EPILOG = """\
examples:
  python -m planner demo                          # the paper's SE(3) example into out/se3_two_spheres
  python -m planner demo se3_hector --out /tmp/h  # the hector quadrotor, drawn with its mesh
  python -m planner demo unicycle --fast          # coarse knots, quick
  python -m planner solve models/se3_two_spheres.toml --out out/mine
  python -m planner solve so3_forbidden --dt 0.02 # a bundled scenario by name
  python -m planner solve se3_moving_sphere       # a sphere moving across the path
  python -m planner solve timing                  # [solver] optimize_times = true
  python -m planner solve se3_two_spheres --optimize-times   # the paper's example, times optimised
  python -m planner batch models/se3_*.toml so3_forbidden --out out/batch   # in parallel (Dask)
  python -m planner list

outputs (in --out DIR): animation.html (self-contained meshcat page, open it from disk),
plot_path.png / plot_attitude.png, plot_clearance.png, plot_profiles.png,
plot_convergence.png, plot_timing.png (with optimised times: J against the times)
(robots: plot_joints.png, plot_clearance.png, plot_convergence.png; the animation
draws the robot's visual meshes; moving spheres move in it), trajectory.npz, trajectory.csv (t, q in Pinocchio layout, body
velocity, covariant acceleration at 100 Hz), report.txt.

exit codes: 0 ok, 2 bad input (scenario file, problem, command line), 3 solver failed,
1 other errors. Scenario-file format: python -c "import planner.scenario as s; help(s)"
"""


def build_parser() -> argparse.ArgumentParser:
    """The argparse parser of ``python -m planner``."""
    p = argparse.ArgumentParser(
        prog="planner",
        description="Smooth motion planning on Lie groups (SE(3), SO(3), SE(2), unicycle, Rⁿ): "
                    "solve the paper's examples or your own scenario files, and write an "
                    "HTML animation, plots and the trajectory.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", metavar="{demo,solve,batch,list}")
    d = sub.add_parser("demo", help="run one of the paper's examples",
                       description="Run a demo: solve, print J by term, clearances, certificate "
                                   "and solve time, and write the outputs.\n\ndemos:\n" +
                                   "\n".join(f"  {k:<28s} {v.description}" for k, v in DEMOS.items()),
                       epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    d.add_argument("name", nargs="?", default=DEFAULT_DEMO, help="demo name (default: %(default)s)")
    _demo_options(d, default_out=None)
    d.set_defaults(func=_cmd_demo)
    s = sub.add_parser("solve", help="solve a TOML scenario file",
                       description="Solve a scenario file (TOML; see planner.scenario for the format) "
                                   "and write the outputs. Command-line options override the "
                                   "file's [solver] table.",
                       epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    s.add_argument("scenario", help="path of a .toml scenario file, or the name of a bundled one")
    s.add_argument("--out", type=pathlib.Path, default=None, help="output folder (default: out/NAME)")
    s.add_argument("--method", default=None, help="override [solver].method (direct, shooting, paper)")
    s.add_argument("--dt", type=float, default=None, help="override [solver].dt, knot spacing [s]")
    s.add_argument("--tol", type=float, default=None, help="override [solver].tol")
    s.add_argument("--max-iter", dest="max_iter", type=int, default=None, help="override [solver].max_iter")
    s.add_argument("--body", default=None, help="override [view].body: auto, box, hector, wheel or a .urdf")
    s.add_argument("--optimize-times", dest="optimize_times", action=argparse.BooleanOptionalAction,
                   default=None, help="override [solver].optimize_times: choose the interior "
                                      "waypoint times that minimise J")
    s.add_argument("--fast", action="store_true",
                   help="coarse knots for a quick check: [solver].fast_dt (default max(dt, 0.05 s))")
    _output_options(s)
    s.set_defaults(func=_cmd_solve)
    b = sub.add_parser("batch", help="solve many scenario files on Dask (this machine or a cluster)",
                       description=textwrap.fill("Solve many scenario files in parallel on Dask: an embedded "
                                   "cluster of one worker process per core, or the workers of a "
                                   "running `dask scheduler` (--scheduler). Writes DIR/NAME (the "
                                   "outputs of `planner solve`, NAME = the file's stem) as each "
                                   "result arrives, atomically (complete when NAME/done.json is "
                                   "there), and DIR/summary.csv (name, status, J, seconds, error). "
                                   "Re-running skips the complete folders. Exit 0 when every "
                                   "scenario solved, 3 when some failed, 130 on Ctrl-C (finished "
                                   "results kept).", 88),
                       epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    b.add_argument("scenarios", nargs="+", metavar="SCENARIO", help="scenario files (.toml) or bundled names")
    b.add_argument("--out", type=pathlib.Path, required=True, help="output folder")
    b.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="address of a running dask scheduler (default: an embedded cluster on this machine)")
    b.add_argument("--workers", type=int, default=None, metavar="N",
                   help="embedded cluster: N worker processes (default: one per core); with "
                        "--scheduler: wait for N workers before starting")
    b.add_argument("--method", default=None, help="override [solver].method (direct, shooting, paper)")
    b.add_argument("--dt", type=float, default=None, help="override [solver].dt, knot spacing [s]")
    b.add_argument("--tol", type=float, default=None, help="override [solver].tol")
    b.add_argument("--max-iter", dest="max_iter", type=int, default=None, help="override [solver].max_iter")
    b.add_argument("--body", default=None, help="override [view].body: auto, box, hector, wheel or a .urdf")
    b.add_argument("--fast", action="store_true",
                   help="coarse knots for a quick check: [solver].fast_dt (default max(dt, 0.05 s))")
    b.add_argument("--no-html", action="store_true", help="do not write the HTML animations")
    b.add_argument("--no-plots", action="store_true", help="do not write the PNG figures")
    b.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="progress bar on stderr (default: only on a terminal)")
    b.add_argument("-q", "--quiet", action="store_true", help="no line per finished scenario")
    b.set_defaults(func=_cmd_batch)
    ls = sub.add_parser("list", help="list the demos and the bundled scenario files",
                        description="List the demos and the bundled scenario files.")
    ls.set_defaults(func=_cmd_list)
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``python -m planner`` (and of a ``planner`` console script)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "func", None) is None:
        parser.print_help()
        return EXIT_OK
    return _guard(lambda: args.func(args))


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
