"""Seeded random admissible unicycle problems (the kind a new user writes).

3–5 waypoints a metre or two apart on a random walk, headings near the direction of
travel, end velocities (u, 0, ω) with u > 0, one to four disks near the path (some in
the way, some as pairs with a tight gap the path runs through), every waypoint at least
``min_clear`` metres clear of every disk.
"""

from __future__ import annotations

import numpy as np

import planner


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def random_problem(seed: int, min_clear: float = 0.3) -> planner.Problem:
    """The random admissible problem number ``seed`` (deterministic)."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(3, 6))  # waypoints
    phi = rng.uniform(-np.pi, np.pi)
    P = [np.zeros(2)]
    dirs = []
    for _ in range(n - 1):
        phi = phi + rng.normal(0.0, 0.6)
        dirs.append(phi)
        P.append(P[-1] + rng.uniform(1.0, 2.0) * np.array([np.cos(phi), np.sin(phi)]))
    P = np.array(P)
    dirs = np.array(dirs)
    th = np.empty(n)
    th[0], th[-1] = dirs[0], dirs[-1]
    for i in range(1, n - 1):
        th[i] = dirs[i - 1] + 0.5 * _wrap(dirs[i] - dirs[i - 1])
    th = th + rng.normal(0.0, 0.2, n)
    lengths = np.linalg.norm(np.diff(P, axis=0), axis=1)
    times = np.concatenate([[0.0], np.cumsum(lengths / rng.uniform(0.8, 1.5, n - 1))])
    times = np.round(times, 2)
    v0 = np.array([rng.uniform(0.5, 1.5), 0.0, rng.normal(0.0, 0.5)])
    vT = np.array([rng.uniform(0.5, 1.5), 0.0, rng.normal(0.0, 0.5)])
    space = planner.Unicycle(mass=float(rng.uniform(0.5, 2.0)), inertia=float(rng.uniform(0.3, 2.0)))
    k = int(rng.integers(1, 5))
    disks = []
    tight = rng.uniform() < 0.4  # a pair of disks with a tight gap across the path
    tries = 0
    while len(disks) < k and tries < 500:
        tries += 1
        i = int(rng.integers(0, n - 1))
        s = rng.uniform(0.25, 0.75)
        c0 = P[i] + s * (P[i + 1] - P[i])
        d = (P[i + 1] - P[i]) / lengths[i]
        nrm = np.array([-d[1], d[0]])
        if tight and len(disks) + 2 <= k + 1 and not any(t == "pair" for _, _, t in disks):
            gap = rng.uniform(0.3, 0.6)
            r = rng.uniform(0.2, 0.5)
            off = rng.uniform(-0.1, 0.1)
            cand = [(c0 + (off + gap / 2 + r) * nrm, r, "pair"), (c0 + (off - gap / 2 - r) * nrm, r, "pair")]
        else:
            r = rng.uniform(0.15, 0.5)
            cand = [(c0 + rng.uniform(-0.4, 0.4) * nrm, r, "one")]
        ok = all(np.min(np.linalg.norm(P - c, axis=1)) - r >= min_clear for c, r, _ in cand)
        if ok:
            disks.extend(cand)
    obstacles = [planner.Sphere(c, r, float(rng.uniform(0.05, 0.5))) for c, r, _ in disks]
    waypoints = [np.array([P[i, 0], P[i, 1], th[i]]) for i in range(n)]
    return planner.Problem(space, times, waypoints, v0, vT, sigma=float(rng.uniform(0.1, 1.0)), obstacles=obstacles)


def random_problems(seeds) -> list[tuple[int, planner.Problem]]:
    return [(int(s), random_problem(int(s))) for s in seeds]


def small_layout(obstacles, dt: float = 0.2, seed: int = 0):
    """A small unicycle problem (three waypoints over 1.2 s, m = 1.3, J = 0.7, σ = 0.7,
    the given disks) with its constrained transcription's layout on a mesh of step ``dt``
    and seeded random nodal unknowns near the straight path (vy ≠ 0: a relaxed curve of
    the continuation) and defect multipliers: (problem, layout, z, mu)."""
    from planner.constraint.transcription import Layout
    from planner.discretisation import Mesh

    sp = planner.Unicycle(1.3, 0.7)
    pr = planner.Problem(sp, [0.0, 0.6, 1.2], [np.array([0.0, 0.0, 0.2]), np.array([1.0, 0.3, 0.5]),
                                               np.array([2.0, 1.0, 0.9])],
                         [1.5, 0, 0.3], [1.2, 0, -0.4], sigma=0.7, obstacles=obstacles)
    lay = Layout(pr, Mesh.build(pr.times, dt))
    rng = np.random.default_rng(seed)
    K = lay.K
    X = np.linspace(pr.waypoints[0], pr.waypoints[-1], K) + 0.05 * rng.normal(size=(K, 3))
    V = np.array([1.5, 0.1, 0.3]) + 0.2 * rng.normal(size=(K, 3))
    A, S = 0.3 * rng.normal(size=(K, 3)), 0.3 * rng.normal(size=(K, 3))
    z = lay.pack(X, V, A, S, S + 0.1)
    mu = rng.normal(size=(lay.M, 3))
    return pr, lay, z, mu
