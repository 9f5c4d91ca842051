"""Seeded random admissible problems per space (issue 17's generators): 3–5 waypoints on a
random walk, every waypoint at least 0.2 m (or 0.2 rad) clear, obstacles between the
waypoints that do not touch each other; random inertia for half the SE(3) problems."""

import numpy as np, pinocchio as pin, planner

def random_inertia(rng):
    m = rng.uniform(0.5, 3.0)
    I = np.diag(rng.uniform(0.05, 0.5, 3))
    R = pin.exp3(rng.normal(size=3))
    return m, R @ I @ R.T, rng.normal(scale=0.05, size=3)

def se3_problem(seed, n_spheres=(2, 8)):
    rng = np.random.default_rng(seed)
    N = rng.integers(3, 6)
    if seed % 2:
        m, I, c = random_inertia(rng)
        space = planner.SE3(pin.Inertia(m, c, I))
    else:
        space = planner.SE3()
    P = np.cumsum(rng.uniform(-1.5, 1.5, size=(N, 3)) + np.array([1.0, 0, 0]), axis=0); P[0] = 0
    W = [pin.SE3(pin.exp3(rng.normal(scale=0.8, size=3)), P[i]) for i in range(N)]
    times = np.concatenate([[0], np.cumsum(rng.uniform(0.8, 1.6, N - 1))])
    obs = []
    k = rng.integers(n_spheres[0], n_spheres[1] + 1)
    tries = 0
    while len(obs) < k and tries < 200:
        tries += 1
        i = rng.integers(0, N - 1)
        c = P[i] + rng.uniform(0.25, 0.75) * (P[i + 1] - P[i]) + rng.normal(scale=0.15, size=3)
        r = rng.uniform(0.1, 0.35)
        if np.min(np.linalg.norm(P - c, axis=1)) < r + 0.2:
            continue
        if any(np.linalg.norm(o.center - c) < o.radius + r + 0.1 for o in obs):
            continue
        obs.append(planner.Sphere(c, r, tau=rng.uniform(1e-3, 1e-1)))
    return planner.Problem(space, times, W, np.zeros(6), np.zeros(6), sigma=rng.uniform(0, 1), obstacles=obs)

def rn_problem(seed):
    rng = np.random.default_rng(seed)
    N = rng.integers(3, 6); d = 3
    P = np.cumsum(rng.uniform(-1.5, 1.5, size=(N, d)) + 1.0, axis=0); P[0] = 0
    times = np.concatenate([[0], np.cumsum(rng.uniform(0.8, 1.6, N - 1))])
    obs = []
    for _ in range(200):
        if len(obs) >= rng.integers(2, 7): break
        i = rng.integers(0, N - 1)
        c = P[i] + rng.uniform(0.25, 0.75) * (P[i + 1] - P[i]) + rng.normal(scale=0.15, size=d)
        r = rng.uniform(0.1, 0.35)
        if np.min(np.linalg.norm(P - c, axis=1)) < r + 0.2: continue
        if any(np.linalg.norm(o.center - c) < o.radius + r + 0.1 for o in obs): continue
        obs.append(planner.Sphere(c, r, tau=rng.uniform(1e-3, 1e-1)))
    return planner.Problem(planner.Euclidean(d), times, P, rng.normal(size=d)*0.3, np.zeros(d), sigma=rng.uniform(0, 1), obstacles=obs)

def se2_problem(seed):
    rng = np.random.default_rng(seed)
    N = rng.integers(3, 6)
    P = np.cumsum(rng.uniform(-1.5, 1.5, size=(N, 2)) + 1.0, axis=0); P[0] = 0
    th = rng.uniform(-np.pi, np.pi, N)
    W = np.column_stack([P, th])
    times = np.concatenate([[0], np.cumsum(rng.uniform(0.8, 1.6, N - 1))])
    obs = []
    for _ in range(200):
        if len(obs) >= rng.integers(1, 5): break
        i = rng.integers(0, N - 1)
        c = P[i] + rng.uniform(0.25, 0.75) * (P[i + 1] - P[i]) + rng.normal(scale=0.15, size=2)
        r = rng.uniform(0.1, 0.35)
        if np.min(np.linalg.norm(P - c, axis=1)) < r + 0.2: continue
        if any(np.linalg.norm(o.center - c) < o.radius + r + 0.1 for o in obs): continue
        obs.append(planner.Sphere(c, r, tau=rng.uniform(1e-3, 1e-1)))
    return planner.Problem(planner.SE2(rng.uniform(0.5, 2), rng.uniform(0.1, 1)), times, W, np.zeros(3), np.zeros(3), sigma=rng.uniform(0, 1), obstacles=obs)

def so3_problem(seed):
    rng = np.random.default_rng(seed)
    N = rng.integers(3, 6)
    R = [pin.exp3(rng.normal(scale=1.0, size=3)) for _ in range(N)]
    times = np.concatenate([[0], np.cumsum(rng.uniform(0.8, 1.6, N - 1))])
    obs = []
    for _ in range(200):
        if len(obs) >= rng.integers(1, 4): break
        i = rng.integers(0, N - 1)
        xi = pin.log3(R[i].T @ R[i + 1])
        Q = R[i] @ pin.exp3(rng.uniform(0.3, 0.7) * xi + rng.normal(scale=0.1, size=3))
        rad = rng.uniform(0.0, 0.25)
        if min(np.linalg.norm(pin.log3(Q.T @ Ri)) for Ri in R) < rad + 0.2: continue
        obs.append(planner.ForbiddenOrientation(Q, tau=rng.uniform(1e-3, 1e-1), radius=rad))
    I = np.diag(rng.uniform(0.5, 2, 3))
    return planner.Problem(planner.SO3(I), times, R, np.zeros(3), np.zeros(3), sigma=rng.uniform(0, 1), obstacles=obs)


def _clutter(rng, P, kmin, kmax):
    """Spheres along the waypoints' polyline, denser than the generators above: 0.08–0.35 m,
    0.25 m off the segments (σ), at least 0.05 m apart and 0.15 m off every waypoint."""
    obs, k = [], rng.integers(kmin, kmax + 1)
    for _ in range(600):
        if len(obs) >= k:
            break
        i = rng.integers(0, len(P) - 1)
        c = P[i] + rng.uniform(0.1, 0.9) * (P[i + 1] - P[i]) + rng.normal(scale=0.25, size=P.shape[1])
        r = rng.uniform(0.08, 0.35)
        if np.min(np.linalg.norm(P - c, axis=1)) < r + 0.15:
            continue
        if any(np.linalg.norm(o.center - c) < o.radius + r + 0.05 for o in obs):
            continue
        obs.append(planner.Sphere(c, r, tau=rng.uniform(1e-3, 1e-1)))
    return obs


def se2_clutter_problem(seed):
    """A planar body among 5–10 disks (chains of disks across the path, waypoints in pockets)."""
    rng = np.random.default_rng(20_000 + seed)
    N = rng.integers(3, 6)
    P = np.cumsum(rng.uniform(-1.5, 1.5, size=(N, 2)) + 1.0, axis=0); P[0] = 0
    W = np.column_stack([P, rng.uniform(-np.pi, np.pi, N)])
    times = np.concatenate([[0], np.cumsum(rng.uniform(0.8, 1.6, N - 1))])
    return planner.Problem(planner.SE2(rng.uniform(0.5, 2), rng.uniform(0.1, 1)), times, W, np.zeros(3), np.zeros(3),
                           sigma=rng.uniform(0, 1), obstacles=_clutter(rng, P, 5, 10))


def se3_clutter_problem(seed):
    """A rigid body among 6–14 spheres; random inertia for odd seeds."""
    rng = np.random.default_rng(10_000 + seed)
    N = rng.integers(3, 6)
    if seed % 2:
        m, I, c = random_inertia(rng)
        space = planner.SE3(pin.Inertia(m, c, I))
    else:
        space = planner.SE3()
    P = np.cumsum(rng.uniform(-1.5, 1.5, size=(N, 3)) + np.array([1.0, 0, 0]), axis=0); P[0] = 0
    W = [pin.SE3(pin.exp3(rng.normal(scale=0.8, size=3)), P[i]) for i in range(N)]
    times = np.concatenate([[0], np.cumsum(rng.uniform(0.8, 1.6, N - 1))])
    return planner.Problem(space, times, W, np.zeros(6), np.zeros(6), sigma=rng.uniform(0, 1),
                           obstacles=_clutter(rng, P, 6, 14))
