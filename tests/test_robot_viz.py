"""Robot trajectories drawn by planner.viz: the meshcat page (visual meshes moved by
forward kinematics, world shapes), rendered in headless Chromium, and the robot plots."""

from __future__ import annotations

import re

import numpy as np
import pinocchio as pin
import pytest

pytest.importorskip("meshcat")
import planner  # noqa: E402
from planner.scenario import example_robot, load_scenario, models_dir  # noqa: E402
from planner.shapes import Box, Cylinder  # noqa: E402
from planner.viz.animate import animate  # noqa: E402
from planner.viz.plots import figures, save_figures  # noqa: E402
from planner.viz.robot import geometry_placements  # noqa: E402
from test_viz_html import CHROMIUM, Chromium, colour_stats  # noqa: E402

T = 2.0


@pytest.fixture(scope="module")
def traj():
    """The UR5 between the two configurations of models/ur5_table.toml, over the table,
    with a cylinder and a sphere out of its way (dt = 0.1 s)."""
    q0, q1 = load_scenario(models_dir() / "ur5_table.toml").problem.waypoints
    space = planner.JointSpace(example_robot("ur5"))
    obstacles = [Box(pin.SE3(np.eye(3), np.array([0.7, 0.0, -0.02])), [0.8, 1.2, 0.04], 1e-3),
                 Cylinder(pin.SE3(pin.rpy.rpyToMatrix(np.pi / 2, 0, 0), np.array([-0.4, 0.6, 0.3])), 0.05, 0.4, 1e-3),
                 planner.Sphere([0.1, 0.7, 0.3], 0.1, 1e-3)]
    problem = planner.Problem(space, [0.0, T], [q0, q1], np.zeros(6), np.zeros(6), obstacles=obstacles)
    return planner.solve(problem, dt=0.1)


def _objects(commands):
    return {c["path"]: c["object"] for c in commands if c["type"] == "set_object"}


def test_scene_draws_meshes_and_obstacles(traj):
    robot = traj.space.robot
    scene = animate(traj)
    cmds = scene.commands()
    objects = _objects(cmds)
    visuals = robot.visual_model.geometryObjects
    for i, g in enumerate(visuals):  # each visual mesh file, inlined with its own materials
        obj = objects[f"/meshcat/robot/visuals/{i}_{g.name}"]["object"]
        assert obj["type"] == "_meshfile_object" and obj["format"] == "dae"
        assert obj["data"] == open(g.meshPath).read()
    assert scene.body_info["geometries"] == len(visuals) == 7
    # the obstacles: translucent box, cylinder and sphere at their poses
    kinds = [objects[f"/meshcat/obstacles/{j}"]["geometries"][0]["type"] for j in range(3)]
    assert kinds == ["BoxGeometry", "CylinderGeometry", "SphereGeometry"]
    for j in range(3):
        mat = objects[f"/meshcat/obstacles/{j}"]["materials"][0]
        assert mat["transparent"] and 0 < mat["opacity"] < 1
    poses = {c["path"]: np.reshape(c["matrix"], (4, 4)).T for c in cmds if c["type"] == "set_transform"}
    for j in (0, 1):
        np.testing.assert_allclose(poses[f"/meshcat/obstacles/{j}"], traj.problem.obstacles[j].placement)
    # the animation: one clip per moving geometry (the base is fixed), the keys are FK
    (anim,) = [c for c in cmds if c["type"] == "set_animation"]
    clips = {a["path"]: a["clip"] for a in anim["animations"]}
    assert len(clips) == scene.body_info["animated"] == 6
    assert scene.animation_duration == pytest.approx(T)
    oMg, _ = geometry_placements(robot, traj(np.array([0.0, T])))
    for i, g in enumerate(visuals[1:], start=1):
        tracks = clips[f"/meshcat/robot/visuals/{i}_{g.name}"]["tracks"]
        pos, quat = tracks[0]["keys"][-1], tracks[1]["keys"][-1]
        np.testing.assert_allclose(pos["value"], oMg[1, i, :3, 3], atol=1e-9)
        q = pin.Quaternion(oMg[1, i, :3, :3]).coeffs()  # (x, y, z, w)
        assert abs(abs(np.dot(quat["value"], q)) - 1) < 1e-9


def test_body_option_does_not_apply(traj):
    with pytest.raises(ValueError, match="visual meshes"):
        animate(traj, body="box")


def test_robot_figures(traj, tmp_path):
    figs = figures(traj)
    assert list(figs) == ["joints", "clearance", "convergence"]
    axes = figs["joints"].axes
    assert len(axes) == 2 * 6
    lower = traj.space.robot.lower
    dashed = [ln.get_ydata()[0] for ln in axes[0].lines if ln.get_linestyle() == "--"]
    np.testing.assert_allclose(sorted(dashed), [lower[0], traj.space.robot.upper[0]])
    (ax,) = figs["clearance"].axes
    labels = [ln.get_label() for ln in ax.lines if not ln.get_label().startswith("_")]
    assert len(labels) == 4 and labels[-1].startswith("self-collision")
    paths = save_figures(traj, tmp_path, prefix="plot_")
    assert [p.name for p in paths] == ["plot_joints.png", "plot_clearance.png", "plot_convergence.png"]
    assert all(p.stat().st_size > 20_000 for p in paths)


MESH_BOX = """(() => {{
  viewer.animator.pause(); viewer.animator.seek({t});
  viewer.scene.updateMatrixWorld(true);
  const node = viewer.scene_tree.find(["meshcat", "robot", "visuals", "{name}"]).object;
  const v = new node.position.constructor();
  const lo = [Infinity, Infinity, Infinity], hi = [-Infinity, -Infinity, -Infinity];
  let n = 0;
  node.traverse(o => {{
    if (!o.isMesh) return;
    const p = o.geometry.attributes.position;
    for (let i = 0; i < p.count; i++) {{
      v.fromBufferAttribute(p, i).applyMatrix4(o.matrixWorld);
      const m = [v.x, -v.z, v.y];  // three.js y-up -> meshcat z-up
      for (let k = 0; k < 3; k++) {{ lo[k] = Math.min(lo[k], m[k]); hi[k] = Math.max(hi[k], m[k]); }}
      n++;
    }}
  }});
  return {{lo: lo, hi: hi, n: n}};
}})()"""


@pytest.mark.skipif(CHROMIUM is None, reason="Chromium not installed (apt-get install -y chromium)")
def test_page_renders_robot_in_chromium(traj, tmp_path):
    robot = traj.space.robot
    path = animate(traj).write_html(tmp_path / "animation.html")
    text = path.read_text(encoding="utf-8")
    assert not re.search(r"<script[^>]*\bsrc\s*=", text, re.I)
    assert 4e6 < path.stat().st_size < 20e6  # the UR5's 6.7 MB of Collada, inlined
    browser = Chromium()
    try:
        browser.open(path.as_uri())
        status = browser.wait_for("window.plannerViz && window.plannerViz.ready && window.plannerViz")
        assert status["errors"] == [] and status["duration"] == pytest.approx(T)
        assert browser.evaluate("viewer.animator.actions.length") == 6
        # the upper arm's mesh where forward kinematics puts it (Collada units and up axis)
        i = 2
        g = robot.visual_model.geometryObjects[i]
        V = np.asarray(g.geometry.vertices())  # the same mesh as read by assimp, [m]
        for t in (0.0, 0.5 * T):
            box = browser.evaluate(MESH_BOX.format(t=t, name=f"{i}_{g.name}"))
            oMg, _ = geometry_placements(robot, traj(t)[None])
            W = V @ oMg[0, i, :3, :3].T + oMg[0, i, :3, 3]
            assert box["n"] > 1000
            np.testing.assert_allclose(box["lo"], W.min(axis=0), atol=2e-3)
            np.testing.assert_allclose(box["hi"], W.max(axis=0), atol=2e-3)
        img0 = browser.screenshot()
        img0.save(tmp_path / "t0.png")
        a = np.asarray(img0, dtype=int)
        assert colour_stats(img0)[0] > 300, "image looks blank"
        assert np.count_nonzero(a[..., 0] - a[..., 1] > 60) > 2000, "the obstacles are not drawn"
        browser.evaluate(f"viewer.animator.seek({T}); 0")
        img1 = browser.screenshot()
        img1.save(tmp_path / "tT.png")
        diff = np.abs(np.asarray(img1, dtype=int) - np.asarray(img0, dtype=int)).sum(axis=2)
        assert np.count_nonzero(diff > 30) > 1000, "the robot did not move on screen"
        assert browser.errors() == []
        urls = browser.requested_urls()
        assert all(u.startswith(("file:", "data:", "blob:", "about:")) for u in urls), urls
    finally:
        browser.close()
