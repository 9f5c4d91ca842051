"""The case pipeline of the command line (``demo``, ``solve``) and batch runs: solve a
problem, write its report, certificate, trajectory, plots and animation into a folder.

:func:`run_case` solves and writes; :func:`write_outputs` writes a solved trajectory's
folder; :func:`scenario_settings` turns a scenario file's ``[solver]`` table and the
command-line overrides into ``planner.solve`` arguments.
"""

from __future__ import annotations

import pathlib
import sys
import time
from typing import Any

import numpy as np

def _save_trajectory(traj, out: pathlib.Path, rate: float = 100.0) -> list[pathlib.Path]:
    """trajectory.npz and trajectory.csv (:meth:`planner.Trajectory.save_npz`, ``save_csv``)."""
    return [traj.save_npz(out / "trajectory.npz", rate), traj.save_csv(out / "trajectory.csv", rate)]


def certificate_lines(problem, traj) -> list[str]:
    """A short summary of :func:`planner.certificate.certify`, if it applies."""
    from planner.certificate import certify

    try:
        c = certify(problem, traj)
    except Exception as exc:  # e.g. a trajectory type the certificate does not handle
        return [f"  certificate: not available for this trajectory ({type(exc).__name__}: {exc})"]
    if problem.space.velocity_constraint is not None:  # the constrained conditions' certificate
        return [
            f"  certificate: max residual of the constrained necessary conditions {c.max_residual:.2e} "
            f"(relative {c.max_relative_residual:.2e}), constraint violation {c.constraint_violation:.1e}",
        ]
    return [
        f"  certificate: max residual of the necessary conditions {c.max_residual:.2e} "
        f"(relative {c.max_relative_residual:.2e}, {c.samples} samples), "
        f"max D²x jump at waypoints {c.max_jump:.1e}",
    ]


def _times_text(times) -> str:
    return "[" + ", ".join(f"{t:.4g}" for t in times) + "] s"


def timing_lines(traj) -> list[str]:
    """After ``solve(..., optimize_times=True)``: the given and optimised waypoint times,
    J at both and the optimiser's counts (nothing otherwise)."""
    notes = traj.info.notes.get("timing")
    if not notes:
        return []
    j0, j1 = notes["initial_cost"], traj.cost
    change = f" ({100 * (j1 - j0) / abs(j0):+.1f} %)" if j0 else ""
    return [f"  waypoint times optimised: {_times_text(traj.waypoint_times)} "
            f"(given: {_times_text(notes['initial_times'])})",
            f"  J at the given times {j0:.6g} -> at the optimised times {j1:.6g}{change}; "
            f"{notes['solves']} solves, {notes['iterations']} SLSQP iterations, "
            f"{'converged' if notes['converged'] else 'NOT converged: ' + str(notes.get('message', ''))}"]


def moving_obstacle_lines(traj, rate: float = 1000.0) -> list[str]:
    """One line per moving obstacle: its velocity and the closest approach (checked at
    ``rate`` [Hz] against the moving centre)."""
    obs = traj.problem.obstacles
    moving = [j for j, ob in enumerate(obs) if ob.moving]
    if not moving:
        return []
    t = np.linspace(traj.t0, traj.tf, max(int(np.ceil((traj.tf - traj.t0) * rate)), 1) + 1)
    C = traj.clearance_profile(t)
    lines = []
    for j in moving:
        k = int(np.argmin(C[j]))
        vel = ", ".join(f"{v:.3g}" for v in obs[j].velocity)
        lines.append(f"  obstacle {j} moves at ({vel}) {obs[j].unit}/s: closest approach "
                     f"{C[j][k]:.4g} {obs[j].unit} at t = {t[k]:.4g} s ({rate:g} Hz check)")
    return lines


def report(problem, traj, name: str, wall: float) -> str:
    """The demo report: J by term, clearance per obstacle, errors, certificate, time."""
    lines = [f"== {name} ==", f"  space: {problem.space!r}, T = {traj.tf - traj.t0:.4g} s, "
             f"sigma = {problem.sigma:g}, {len(problem.obstacles)} obstacle(s)"]
    lines += traj.summary().splitlines()
    lines += timing_lines(traj) + moving_obstacle_lines(traj)
    lines += certificate_lines(problem, traj)
    lines.append(f"  wall time (solve): {wall:.2f} s")
    return "\n".join(lines)


def write_outputs(problem, traj, out: str | pathlib.Path, name: str, wall: float, body: str = "auto",
                  html: bool = True, plots: bool = True, keep_scene: bool = False, show: bool = False,
                  fps: float = 30.0, stream=None) -> tuple[str, list[pathlib.Path], Any]:
    """The outputs of a solved case in ``out`` (created): print the report, write
    ``trajectory.npz``, ``trajectory.csv``, ``animation.html``, ``plot_*.png``, ``report.txt``.

    Shared by :func:`run_case` (``demo``, ``solve``) and ``batch`` (on the workers).

    Returns:
        (report text, written files, the animation scene if ``html`` or ``keep_scene``, else None).
    """
    stream = stream or sys.stdout
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    text = report(problem, traj, name, wall)
    print(text, file=stream, flush=True)
    files = _save_trajectory(traj, out)
    sc = None
    if html or keep_scene:
        from planner.viz.animate import animate

        sc = animate(traj, body=body, fps=fps, title=f"{name}: J = {traj.cost:.5g}")
        if html:
            files.append(sc.write_html(out / "animation.html"))
    if plots:
        from planner.viz.plots import save_figures

        files += save_figures(traj, out, prefix="plot_", show=show)
    (out / "report.txt").write_text(text + "\n", encoding="utf-8")
    files.append(out / "report.txt")
    return text, files, sc


def run_case(problem, out: str | pathlib.Path, name: str, body: str = "auto",
             method: str = "direct", dt: float = 0.01, options: dict | None = None,
             html: bool = True, plots: bool = True, live: bool = False, open_browser: bool = False,
             show: bool = False, verbose: bool = False, fps: float = 30.0,
             stream=None) -> tuple[Any, str, list[pathlib.Path]]:
    """Solve ``problem``, print a report and write the outputs into ``out``.

    Writes ``trajectory.npz``, ``trajectory.csv``, ``animation.html`` (self-contained
    meshcat page), ``plot_*.png`` and ``report.txt``.

    Args:
        problem: a :class:`planner.Problem`.
        out: output folder (created).
        name: title of the report and the animation.
        body: the animation's body (see :func:`planner.viz.animate.animate`).
        method, dt, options: passed to :func:`planner.solve`.
        html, plots: write the animation / the figures.
        live: also serve the animation on 127.0.0.1 and wait for Enter (or Ctrl-C).
        open_browser: open the HTML page (or the live viewer) in a web browser.
        show: show the figures on screen.
        verbose: the solver prints one line per iteration.
        stream: where to print (default stdout).

    Returns:
        (trajectory, report text, written files).
    """
    import planner

    stream = stream or sys.stdout
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    opts = dict(options or {})
    if verbose:
        timing = " with optimised waypoint times (one quiet inner solve per evaluation of J)" \
            if opts.get("optimize_times") else ""
        if not timing:  # the inner solves of the time optimisation would print hundreds of lines
            opts["verbose"] = True
        print(f"solving {name} ({method}, dt = {dt:g} s){timing} ...", file=stream, flush=True)
    t0 = time.perf_counter()
    traj = planner.solve(problem, method=method, dt=dt, **opts)
    wall = time.perf_counter() - t0
    text, files, scene = write_outputs(problem, traj, out, name, wall, body=body, html=html,
                                       plots=plots, keep_scene=live, show=show, fps=fps, stream=stream)
    viewer = None
    if live:
        viewer = scene.show_live(open_browser=open_browser)
    print("wrote " + ", ".join(str(f) for f in files), file=stream, flush=True)
    if open_browser and html and not live:
        import webbrowser

        webbrowser.open((out / "animation.html").resolve().as_uri(), new=2)
    if viewer is not None:
        try:
            input(f"live viewer at {viewer.url} — press Enter to stop ")
        except (EOFError, KeyboardInterrupt):
            pass
        finally:
            viewer.close()
    return traj, text, files



def scenario_settings(sc, method: str | None = None, dt: float | None = None, fast: bool = False,
                      options: dict | None = None) -> tuple[str, float, dict]:
    """(method, dt, options) for :func:`planner.solve` of a loaded scenario:
    :meth:`planner.Scenario.settings` (its ``[solver]`` table, ``fast``: its ``fast_dt``),
    then the given overrides (None keeps the file's)."""
    opts = sc.settings(fast, method=method, dt=dt, **(options or {}))
    return opts.pop("method"), opts.pop("dt"), opts
