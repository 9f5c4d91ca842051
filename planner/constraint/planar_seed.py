"""A collision-free planar seed among disks: shortest grid paths between the waypoints.

The last resort of the relaxed start (:mod:`planner.constraint.solve`) when the shared
push-out repair cannot clear the curve (disks that overlap, or a gap the push-out keeps
crossing): on a grid over the waypoints' bounding box (±1.5 m), cells closer than
``margin`` to a disk (to the segment a moving disk's centre sweeps) are removed, and Dijkstra's shortest path (8-neighbour edges weighted by
length × (1 + κ/clearance), which keeps the path off the disks) joins each pair of
consecutive waypoints. The polylines are smoothed, resampled by arc length at the mesh's
knots (constant speed on each segment), the heading follows the path and blends into each
waypoint's heading near it, and the body velocities come from the points
(:func:`planner.discretisation.nodal_from_points`).
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from ..direct import _wrap
from ..discretisation import nodal_from_points
from ..errors import SolverDiagnostics, SolverError
from ..obstacles import segment_distance


def _grid(problem, res: float, margin: float, pad: float = 1.5):
    P = problem.waypoints[:, :2]
    lo = P.min(axis=0) - pad
    hi = P.max(axis=0) + pad
    nx, ny = (np.ceil((hi - lo) / res).astype(int) + 1)
    xs = lo[0] + res * np.arange(nx)
    ys = lo[1] + res * np.arange(ny)
    G = np.stack(np.meshgrid(xs, ys, indexing="ij"), axis=-1)  # (nx, ny, 2)
    clr = np.full((nx, ny), np.inf)
    span = float(problem.times[-1] - problem.times[0])
    for ob in problem.obstacles:
        clr = np.minimum(clr, _swept_distance(G, ob, span) - ob.radius)
    return G, clr, lo, (nx, ny)


def _swept_distance(G, ob, span: float) -> np.ndarray:
    """Distance of the points G to the centre of the disk ``ob``; for a moving disk, to the
    segment its centre sweeps over the problem's time span (the seed is a path without a
    timing, so a moving disk blocks every place it visits: conservative, and the seed is
    only a last resort)."""
    if not ob.moving:
        return np.linalg.norm(G - ob.center, axis=-1)
    return segment_distance(G, ob.center, ob.velocity * span)


def _graph(clr, res: float, margin: float, kappa: float):
    nx, ny = clr.shape
    ok = clr > margin
    ids = np.arange(nx * ny).reshape(nx, ny)
    rows, cols, w = [], [], []
    cw = 1.0 + kappa / np.maximum(clr, margin)
    for dx, dy in ((1, 0), (0, 1), (1, 1), (1, -1)):
        a = (slice(0, nx - dx), slice(max(0, -dy), ny - max(0, dy)))
        b = (slice(dx, nx), slice(max(0, dy), ny + min(0, dy) if dy < 0 else ny))
        both = ok[a] & ok[b]
        length = res * np.hypot(dx, dy)
        rows.append(ids[a][both])
        cols.append(ids[b][both])
        w.append(length * 0.5 * (cw[a][both] + cw[b][both]))
    r, c, ww = np.concatenate(rows), np.concatenate(cols), np.concatenate(w)
    return coo_matrix((np.concatenate([ww, ww]), (np.concatenate([r, c]), np.concatenate([c, r]))),
                      shape=(nx * ny, nx * ny)).tocsr(), ok


def _smooth(path: np.ndarray, passes: int = 3) -> np.ndarray:
    p = path.copy()
    for _ in range(passes):
        p[1:-1] = 0.25 * p[:-2] + 0.5 * p[1:-1] + 0.25 * p[2:]
    return p


def planar_seed(problem, mesh, W, res: float = 0.02, margin: float = 0.04, kappa: float = 0.05):
    """Nodal data (X, V, A) on ``mesh`` (see the module docstring); W the unwrapped waypoints.

    Raises:
        SolverError: no grid path between two waypoints.
    """
    G, clr, lo, (nx, ny) = _grid(problem, res, margin)
    graph, ok = _graph(clr, res, margin, kappa)
    P = W[:, :2]
    flat = G.reshape(-1, 2)
    okf = ok.reshape(-1)
    cells = []
    for p in P:
        d = np.linalg.norm(flat - p, axis=-1)
        d[~okf] = np.inf
        cells.append(int(np.argmin(d)))
    K = mesh.knots.size
    X = np.zeros((K, 3))
    wk = mesh.waypoint_knots
    for i in range(problem.num_segments):
        dist, pred = dijkstra(graph, indices=cells[i], return_predecessors=True)
        if not np.isfinite(dist[cells[i + 1]]):
            raise SolverError(f"no collision-free planar path from waypoint {i} to waypoint {i + 1}",
                              SolverDiagnostics(method="direct/seed", message="no planar path"))
        chain = [cells[i + 1]]
        while chain[-1] != cells[i]:
            chain.append(pred[chain[-1]])
        path = np.concatenate([P[i][None], flat[np.array(chain[::-1])], P[i + 1][None]])
        path = _smooth(path)
        seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
        s = np.concatenate([[0.0], np.cumsum(seg)])
        ks = np.arange(wk[i], wk[i + 1] + 1)
        frac = (mesh.knots[ks] - mesh.knots[wk[i]]) / (mesh.knots[wk[i + 1]] - mesh.knots[wk[i]])
        st = frac * s[-1]
        X[ks, 0] = np.interp(st, s, path[:, 0])
        X[ks, 1] = np.interp(st, s, path[:, 1])
        tang = np.gradient(path, s, axis=0)
        ang = np.unwrap(np.arctan2(tang[:, 1], tang[:, 0]))
        ang = np.interp(st, s, ang)
        # heading: the path's direction, blended into the waypoint headings near each end
        a0 = ang[0] + _wrap(W[i, 2] - ang[0])
        a1 = ang[-1] + _wrap(W[i + 1, 2] - ang[-1])
        b0 = np.clip(1 - frac / 0.3, 0, 1) ** 2
        b1 = np.clip(1 - (1 - frac) / 0.3, 0, 1) ** 2
        th = ang + b0 * (a0 - ang[0]) + b1 * (a1 - ang[-1])
        th += (W[i, 2] - th[0]) * (1 - frac) + (W[i + 1, 2] - th[-1]) * frac  # exact (unwrapped) ends
        X[ks, 2] = th
    X[wk] = W
    V, A = nodal_from_points(problem.space, mesh.knots, X)
    V[0], V[-1] = problem.v0, problem.vT
    A[0], A[-1] = A[1], A[-2]
    return X, V, A
