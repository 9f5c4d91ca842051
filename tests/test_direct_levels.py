"""The direct method's coarse-to-fine ladder, its stopping rules and its work arrays."""

import numpy as np

import planner
from planner import compiled
from planner.direct import _coarse_meshes, solve_direct
from paper_data import paper_se3_problem


def test_ladder_levels_are_ten_times_apart_down_to_the_requested_step():
    p = paper_se3_problem()
    steps = lambda dt: [m.num_intervals for m in _coarse_meshes(p, dt)]  # noqa: E731
    assert steps(0.1) == []  # not much finer than the coarse level: solved directly
    assert steps(0.05) == [18]
    assert steps(0.01) == [18]
    assert steps(0.001) == [18, 180]
    assert steps(0.0001) == [18, 180, 1800]
    for dt in (0.01, 0.001):
        for m in _coarse_meshes(p, dt):  # every level keeps the waypoint times as knots
            np.testing.assert_array_equal(m.knots[m.waypoint_knots], p.times)


def test_fine_level_converges_in_few_iterations_and_matches_a_direct_fine_solve():
    """Starting the fine level from the coarse solution changes where the iteration starts,
    not where it ends: the same J and path as a fine solve from the geodesic guess."""
    p = paper_se3_problem()
    a = planner.solve(p, dt=0.01)
    assert a.info.converged and a.info.iterations <= 3
    ref = solve_direct(p, dt=0.01, guess=planner.solve(p, dt=0.05), tol=1e-11)
    assert abs(a.cost - ref.cost) < 1e-10 * ref.cost
    t = np.linspace(p.times[0], p.times[-1], 500)
    assert np.max(np.linalg.norm(a.positions(t) - ref.positions(t), axis=-1)) < 1e-9


def test_rounding_floor_stops_a_stagnating_iteration():
    """A step tolerance below what rounding allows (here 1e-18; at dt = 1e-4 from a 0.1 s
    start the gradient's floor was ~3e-2): once neither |g| nor J move for three
    iterations the solver stops, says so in its notes, and returns the converged
    trajectory instead of running to max_iter."""
    p = paper_se3_problem()
    traj = solve_direct(p, dt=0.05, tol=1e-18)
    assert traj.info.converged and traj.info.iterations < 30
    assert traj.info.notes["stopped"] == "rounding floor of the gradient"
    assert abs(traj.cost - planner.solve(p, dt=0.05).cost) < 1e-12 * traj.cost


def test_very_fine_step_converges_in_two_fine_iterations():
    traj = planner.solve(paper_se3_problem(), dt=0.0002)  # 9,350 intervals, 4 levels
    assert traj.info.converged and traj.info.iterations <= 3
    assert abs(traj.cost - 682.3218241) < 1e-6


def test_work_arrays_are_reused_and_large_ones_released():
    p = paper_se3_problem()
    compiled._SCRATCH.clear()
    planner.solve(p, dt=0.01)
    kept = {k: id(a) for k, a in compiled._SCRATCH.items()}
    # both levels of the ladder (18 and 187 intervals) keep their matrices
    assert {k[:2] for k in kept} >= {("hessian", (18, 36, 36)), ("hessian", (187, 36, 36)),
                                     ("banded", (36, 19 * 18)), ("banded", (36, 188 * 18))}
    planner.solve(p, dt=0.01)
    assert {k: id(a) for k, a in compiled._SCRATCH.items()} == kept  # the same buffers
    n = compiled._SCRATCH_MAX_BYTES // 8 + 1
    compiled._SCRATCH[("huge", (n,), "C")] = np.empty(n)
    planner.solve(p, dt=0.05)
    assert not any(k[0] == "huge" for k in compiled._SCRATCH)


def test_public_evaluation_owns_its_matrix():
    """evaluate_curve's Gauss–Newton matrix is a copy: later solves do not change it."""
    from planner.discretisation import evaluate_curve

    p = paper_se3_problem()
    traj = planner.solve(p, dt=0.05)
    ev = evaluate_curve(p, traj.mesh, traj.X, traj.V, traj.A, derivatives=True)
    H = ev.hessian.copy()
    planner.solve(p, dt=0.05)
    np.testing.assert_array_equal(ev.hessian, H)


def test_first_use_compilation_is_noted(monkeypatch):
    """The solve that compiled the kernels says so (its time is not the solver's)."""
    monkeypatch.setattr(compiled, "COMPILING", False)

    def cache_miss():  # what _announce_compilation does when numba's cache is empty
        compiled.COMPILING = True

    monkeypatch.setattr(compiled, "_announce_compilation", cache_miss)
    p = paper_se3_problem()
    first = planner.solve(p, dt=0.05)
    assert first.info.notes["includes_compilation"] is True
    assert "one-time compilation" in first.summary()
    second = planner.solve(p, dt=0.05)
    assert "includes_compilation" not in second.info.notes


def test_derived_arrays_follow_the_problem():
    """The kernels' obstacle arrays are rebuilt for a problem without obstacles (which
    starts from a copy of the original's attributes) and when obstacles are replaced."""
    p = paper_se3_problem()
    assert compiled.obstacle_arrays(p).count == 2
    free = p.without_obstacles()
    assert compiled.obstacle_arrays(free).count == 0 and compiled.obstacle_arrays(p).count == 2
    p.obstacles = p.obstacles[:1]
    assert compiled.obstacle_arrays(p).count == 1


def test_levenberg_marquardt_shift_dropped_when_the_model_holds(monkeypatch):
    """The shift μ raised by shortened steps in the global phase is dropped after a full
    step whose decrease the model predicted (ratio near 1), so the local phase takes
    unshifted Newton / Gauss–Newton steps: on the SO(3) example's coarse level (30
    intervals) the last factorisations have μ = MU_MIN (the one after a step shortened late,
    at its 6th iteration, is shifted, the next ones not) and the level takes 10 iterations
    (before this rule, with μ decaying ×10 per full step: 12, from the radial push-out's
    start, the tail's factorisations at μ = 1e-3 … 1e-6)."""
    from planner import direct

    shifts, its = [], {}
    orig_asm, orig_gn = direct._assemble, direct._gauss_newton

    def asm(ev, layout, damping, keep=False):
        shifts.append((layout.M, damping))
        return orig_asm(ev, layout, damping, keep)

    def gn(*a, **k):
        out = orig_gn(*a, **k)
        its[out[3].method] = out[3].iterations
        return out

    monkeypatch.setattr(direct, "_assemble", asm)
    monkeypatch.setattr(direct, "_gauss_newton", gn)
    traj = planner.solve(planner.bundled("so3_forbidden").problem, dt=0.01)
    assert traj.info.converged and abs(traj.cost - 23.339578292) < 1e-8
    assert its["direct/coarse"] <= 10, its
    coarse = [d for m, d in shifts if m == 30]
    assert max(coarse) >= direct.MU_FIRST  # (the global phase did shift)
    assert coarse[-2:] == [direct.MU_MIN] * 2, coarse


class _ResolvedEuclidean(planner.Euclidean):
    """Rⁿ whose J is declared to have a resolution (as a robot's GJK distances do)."""

    cost_resolution = 1e-9


def test_j_stationary_stops_a_tail_that_no_longer_lowers_j(monkeypatch):
    """On a space with a cost resolution (robots: distances not smooth where the witness
    features switch) the solver also stops when J is stationary: at the pace of the last
    10 iterations the ones left would lower J by less than 1e-6 of itself. Here a step
    tolerance no iteration can meet, Gauss–Newton's linear tail (no Newton matrix): it
    stops as soon as J has been flat over the window, at the J of a normal solve; the same
    problem on plain Rⁿ never takes that rule."""
    from random_problems import rn_problem

    monkeypatch.setenv("PLANNER_NEWTON", "gn")
    base = rn_problem(0)
    p = planner.Problem(_ResolvedEuclidean(3), base.times, base.waypoints, base.v0, base.vT, sigma=base.sigma,
                        obstacles=base.obstacles)
    traj = solve_direct(p, dt=0.05, tol=1e-300, max_iter=400)
    assert traj.info.converged and traj.info.notes["stopped"] == "J stationary"
    assert traj.info.iterations < 30
    ref = solve_direct(base, dt=0.05)
    assert abs(traj.cost - ref.cost) < 1e-9 * ref.cost
    plain = solve_direct(base, dt=0.05, tol=1e-300, max_iter=400)
    assert plain.info.notes.get("stopped") != "J stationary"


def test_the_geometric_tail_stops_only_once_the_gradient_has_fallen():
    """The J-stationary rules on synthetic histories: J = 1000 falling by 4e-4·0.5^k, whose
    pace extrapolated over STATIONARY_HORIZON iterations (4e-3) is above 1e-6·J, while the
    geometric tail of its last decreases (≈ 4e-7) is below it. The tail stops the level
    late in it and only with |g| down TAIL_GRADIENT from the level's start (UR5 seed 72's
    final level had |g| 6× its start); a flat J stops at once by its pace."""
    from planner.direct import STATIONARY_HORIZON, TAIL_GRADIENT, _j_stationary

    history = list(1000.0 + 8e-4 * 0.5 ** np.arange(12))  # decreases 4e-4·0.5^k
    late = STATIONARY_HORIZON - 5
    tail = "J stationary (geometric tail, late in the level)"
    assert _j_stationary(history, late, 200, 0.1 * TAIL_GRADIENT, 1.0) == tail
    assert _j_stationary(history, late, 200, 6.0, 1.0) is None  # |g| has not fallen
    assert _j_stationary(history, late, 200, 2 * TAIL_GRADIENT, 1.0) is None
    assert _j_stationary(history, 20, 200, 0.1 * TAIL_GRADIENT, 1.0) is None  # not late yet
    assert _j_stationary(history, 15, 20, 0.1 * TAIL_GRADIENT, 1.0) == tail  # late under a small budget
    assert _j_stationary([5.0] * 12, 20, 200, 6.0, 1.0) == "J stationary"


def test_transfer_refines_a_coarse_solution_that_dips_between_its_samples(monkeypatch):
    """Where the coarse level's curve dips into an obstacle between its quadrature points,
    the ladder refines the coarse level there and solves it again before resampling it on
    the fine mesh, instead of pushing the resampled curve out. On this dense SE(2) scene
    (seed 172 of the clutter generator) the pushed start cost the last level 51 iterations
    and ended 3e-4 higher in J (597.298 against 597.122); on SE(3) seed 2455 it started at
    J = 3349 against 174.5 and needed 136 iterations."""
    from planner import direct
    from random_problems import se2_clutter_problem

    calls = []
    orig = direct._refined_where_dipping

    def spy(problem, mesh, traj, *a, **k):
        out = orig(problem, mesh, traj, *a, **k)
        calls.append((k.get("label"), out is not traj))
        return out

    monkeypatch.setattr(direct, "_refined_where_dipping", spy)
    p = se2_clutter_problem(172)
    tr = planner.solve(p, dt=0.02)
    assert ("direct/coarse", True) in calls  # the coarse level was refined and solved again
    assert tr.info.cost_history[0] < (1 + 1e-3) * tr.cost  # the last level started from it
    assert tr.info.iterations <= 15
    assert abs(tr.cost - 597.1218480) < 1e-5 * tr.cost
    t = np.linspace(tr.t0, tr.tf, int(1000 * (tr.tf - tr.t0)) + 1)
    assert np.min(tr.clearance_profile(t)) > 0


def test_transfer_keeps_the_push_out_where_the_refined_level_goes_another_way(monkeypatch):
    """A refined coarse level whose J rose by more than REFINED_RISE went round the
    obstacles another way (SE(2) clutter seed 902: 43.83 → 84.10): the transfer keeps the
    pushed resample, which stays on the coarse solution's sides (J = 43.7989 against
    83.956 had the refined level been taken). A space with its own resample repair (a
    robot's) never refines the coarse level."""
    from planner import direct
    from random_problems import se2_clutter_problem

    p = se2_clutter_problem(902)
    tr = planner.solve(p, dt=0.02)
    assert abs(tr.cost - 43.798886) < 1e-5 * tr.cost

    calls = []
    orig = direct._refined_where_dipping

    def spy(*a, **k):
        calls.append(k.get("label"))
        return orig(*a, **k)

    monkeypatch.setattr(direct, "_refined_where_dipping", spy)
    planner.solve(p, dt=0.02)
    assert "direct/coarse" in calls  # (this problem's transfer does try the refinement)

    class Repaired(planner.SE2):
        # a repair that gives up: the transfer then starts anew, as for a robot whose push fails
        resample_repair = staticmethod(lambda problem, mesh, X, V, A: None)

    q = planner.Problem(Repaired(p.space.mass, p.space.inertia_scalar), p.times, p.waypoints, p.v0, p.vT,
                        sigma=p.sigma, obstacles=p.obstacles)
    calls.clear()
    planner.solve(q, dt=0.02)
    assert "direct/coarse" not in calls


def test_the_iteration_budget_is_the_final_levels_the_stages_keep_theirs(monkeypatch):
    """``max_iter`` is the budget of the final level (and of each refinement round), where
    ending unconverged is an error; the stages that only start the next one (the
    obstacle-free start, the coarse levels and their refinement) get at most
    ``STAGE_MAX_ITER``, and never more than ``max_iter``."""
    from planner import direct

    seen = []
    real = direct._gauss_newton

    def spy(problem, mesh, X, V, A, tol=1e-10, max_iter=direct.MAX_ITER, verbose=False, label="direct", ev=None):
        seen.append((label, max_iter))
        return real(problem, mesh, X, V, A, tol, max_iter, verbose, label, ev)

    monkeypatch.setattr(direct, "_gauss_newton", spy)
    real_gn = direct.gauss_newton

    def spy_gn(problem, mesh, X, V, A, tol=1e-10, max_iter=direct.MAX_ITER, verbose=False, label="direct"):
        seen.append((label, max_iter))
        return real_gn(problem, mesh, X, V, A, tol, max_iter, verbose, label)

    monkeypatch.setattr(direct, "gauss_newton", spy_gn)
    p = planner.bundled("so3_forbidden").problem  # free start, coarse level, final level
    for budget, stage in ((500, direct.STAGE_MAX_ITER), (60, 60)):
        seen.clear()
        planner.solve(p, dt=0.01, max_iter=budget)
        labels = {label for label, _ in seen}
        assert {"direct/free", "direct/coarse", "direct"} <= labels, labels
        for label, m in seen:
            assert m == (budget if label == "direct" else stage), (label, m, budget)
    assert direct.MAX_ITER == 200 and direct.STAGE_MAX_ITER == 100
