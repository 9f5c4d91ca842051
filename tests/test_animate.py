"""planner.viz.animate: solved trajectories as meshcat animations, rendered in headless Chromium."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import planner
from planner.viz.animate import animate, equivalent_box, inertia_parts, write_animation_html
from test_viz_html import CHROMIUM, SEEK_AND_READ, Chromium, colour_stats

READY = "window.plannerViz && window.plannerViz.ready && window.plannerViz"


@pytest.fixture(scope="module")
def se3_traj():
    from paper_data import paper_se3_problem

    return planner.solve(paper_se3_problem(), dt=0.05)


@pytest.fixture(scope="module")
def so3_traj():
    from paper_data import so3_forbidden_problem

    return planner.solve(so3_forbidden_problem(), dt=0.05)


@pytest.fixture(scope="module")
def se2_traj():
    sp = planner.SE2(1.0, 0.5)
    p = planner.Problem(sp, [0, 1, 2], [[0, 0, 0], [1, 1, 0.5], [2, 0, 0]], [0.5, 0, 0], [0.5, 0, 0],
                        sigma=0.1, obstacles=[planner.Sphere([1, 0.2], 0.3, 0.1)])
    return planner.solve(p, dt=0.05)


def test_equivalent_box_and_inertia_parts():
    m, a, b, c = 2.0, 0.6, 0.4, 0.2
    I = m / 12 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])
    R = pin.rpy.rpyToMatrix(0.3, -0.2, 0.5)
    edges, U = equivalent_box(m, R @ I @ R.T)
    np.testing.assert_allclose(sorted(edges), sorted([a, b, c]), rtol=1e-10)
    assert np.linalg.det(U) == pytest.approx(1.0)
    inertia = pin.Inertia(m, np.array([0.1, -0.2, 0.3]), R @ I @ R.T)
    mm, com, Ic = inertia_parts(planner.SE3(inertia))
    assert mm == pytest.approx(m)
    np.testing.assert_allclose(com, [0.1, -0.2, 0.3], atol=1e-12)
    np.testing.assert_allclose(Ic, R @ I @ R.T, atol=1e-12)


def test_scenes_for_every_space(se3_traj, so3_traj, se2_traj):
    for traj, body, kind in ((se3_traj, "auto", "inertia box"), (se3_traj, "hector", "hector"),
                             (so3_traj, "auto", "inertia box"), (se2_traj, "auto", "planar box"),
                             (se2_traj, "wheel", "wheel")):
        sc = animate(traj, body=body)
        assert sc.body_info["kind"] == kind
        assert sc.animation_duration == pytest.approx(traj.tf - traj.t0)
        paths = {c["path"] for c in sc.commands() if c["type"] == "set_object"}
        n_obs = len(traj.problem.obstacles)
        assert sum(p.startswith("/meshcat/obstacles/") for p in paths) >= n_obs
        assert "/meshcat/path" in paths
        assert sum(p.startswith("/meshcat/waypoints/") for p in paths) == 3 * len(traj.problem.times)
    so3 = animate(so3_traj).commands()
    assert any(c.get("path", "").startswith("/meshcat/obstacles/0/cone") for c in so3)
    assert any(c.get("path", "").startswith("/meshcat/obstacles/0/ghost") for c in so3)
    with pytest.raises(ValueError, match="unknown body"):
        animate(se2_traj, body="hector")


def test_unicycle_is_drawn_as_a_wheel():
    import paper_data as eu
    from planner.viz.animate import _is_unicycle

    assert _is_unicycle(eu.paper_unicycle_problem().space)


@pytest.mark.skipif(CHROMIUM is None, reason="Chromium not installed (apt-get install -y chromium)")
def test_animation_html_renders(tmp_path, se3_traj, so3_traj, se2_traj):
    browser = Chromium()
    try:
        for name, traj, body in (("se3", se3_traj, "auto"), ("hector", se3_traj, "hector"),
                                 ("so3", so3_traj, "auto"), ("se2", se2_traj, "wheel")):
            scene = animate(traj, body=body)
            path = write_animation_html(traj, tmp_path / f"{name}.html", body=body)
            browser.open(path.as_uri())
            status = browser.wait_for(READY)
            assert status["errors"] == [] and status["applied"] == len(scene.commands()), name
            assert status["duration"] == pytest.approx(traj.tf - traj.t0, abs=1e-6), name
            t = 0.9
            state = browser.evaluate(SEEK_AND_READ.format(t=t))
            T = scene._clips["/meshcat/body"][1]
            expected = {"SE3": lambda: traj.points(t)[:3, 3],
                        "SO3": lambda: np.zeros(3),
                        "SE2": lambda: np.r_[traj.points(t)[:2], 0.0]}[traj.space.name]()
            np.testing.assert_allclose(state["p"], expected, atol=2e-3)
            img = browser.screenshot()
            img.save(tmp_path / f"{name}.png")
            distinct, _ = colour_stats(img)
            assert distinct > 300, f"{name}: image looks blank"
            # hide the obstacles, then the body: each must change the picture
            for node in ("obstacles", "body"):
                browser.evaluate(f"viewer.set_property(['meshcat','{node}'], 'visible', false)")
                diff = np.abs(np.asarray(browser.screenshot(), dtype=int) - np.asarray(img, dtype=int))
                assert np.count_nonzero(diff.sum(axis=2) > 30) > 100, f"{name}: {node} not visible"
                browser.evaluate(f"viewer.set_property(['meshcat','{node}'], 'visible', true)")
            assert T.shape[0] >= 30 * (traj.tf - traj.t0)
        assert browser.errors() == []
    finally:
        browser.close()
