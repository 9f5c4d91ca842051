"""A solved trajectory's files in one call: the animation, the figures and the samples."""

from __future__ import annotations

import pathlib

from planner.viz.animate import animate
from planner.viz.plots import save_figures


def write_results(traj, out: str | pathlib.Path, title: str | None = None, body: str = "auto",
                  fps: float = 30.0) -> list[pathlib.Path]:
    """Write ``animation.html`` (a self-contained meshcat page, :func:`animate`),
    ``plot_*.png`` (:func:`save_figures`) and ``trajectory.npz`` (samples at 100 Hz,
    :meth:`planner.Trajectory.save_npz`) into the folder ``out`` (created).

    Args:
        traj: a solved :class:`planner.Trajectory`.
        out: the output folder.
        title: the page's title (default: the space and J).
        body: the animated body (see :func:`animate`).
        fps: keyframes per second of trajectory time.

    Returns:
        The written paths, the HTML page first.
    """
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    page = animate(traj, body=body, fps=fps, title=title).write_html(out / "animation.html")
    return [page, traj.save_npz(out / "trajectory.npz"), *save_figures(traj, out, prefix="plot_")]
