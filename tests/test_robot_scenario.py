"""Scenario files for robots (``[space] type = "Robot"``): the bundled TOMLs load, bad
entries name the file and the key, and the UR5 table scene solves (coarse) through the
``planner demo`` pipeline."""

from __future__ import annotations

import copy
import tomllib

import numpy as np
import pinocchio as pin
import pytest

import planner
from planner.scenario import ScenarioError, load_scenario, models_dir, parse_scenario
from planner.shapes import Box, Cylinder

MODELS = models_dir()
UR5 = MODELS / "ur5_table.toml"
PANDA = MODELS / "panda_bookshelf_tall.toml"
needs_panda = pytest.mark.skipif(not PANDA.is_file(), reason="models/panda_bookshelf_tall.toml not generated yet")


def ur5_data() -> dict:
    with UR5.open("rb") as fh:
        return tomllib.load(fh)


# ------------------------------------------------------------------------- loading
def test_ur5_table_loads():
    sc = load_scenario(UR5)
    p = sc.problem
    assert isinstance(p.space, planner.JointSpace) and p.space.robot.name == "ur5"
    assert p.space.nq == p.space.nv == 6 and p.space.metric_name == "kinetic"
    assert p.times.tolist() == [0.0, 3.0] and p.waypoints.shape == (2, 6)
    table, post = p.obstacles
    assert isinstance(table, Box) and isinstance(post, Cylinder)
    np.testing.assert_allclose(table.size, [0.8, 1.2, 0.04])
    np.testing.assert_allclose(post.placement, pin.SE3(np.eye(3), np.array([0.5, 0, 0.3])).homogeneous)
    assert (post.radius, post.length, post.tau) == (0.05, 0.6, 1e-3)
    np.testing.assert_array_equal(p.v0, np.zeros(6))
    assert sc.queries == [] and sc.solver == {"method": "direct", "dt": 0.02, "tol": 1e-6} and sc.fast_dt == 0.1


@needs_panda
@pytest.mark.parametrize("path", sorted(MODELS.glob("panda_*.toml")), ids=lambda p: p.stem)
def test_panda_scenarios_load_with_queries(path):
    sc = load_scenario(path)
    p = sc.problem
    assert p.space.robot.name == "panda" and p.space.nq == 7
    assert p.obstacles and all(ob.kind in ("box", "cylinder", "sphere") for ob in p.obstacles)
    assert sc.queries and all(q.shape == (7,) for q in sc.queries)
    assert len(sc.query_poses) == len(sc.queries)
    alt = sc.query_problem(0)  # the same problem with another final waypoint (checked clear)
    np.testing.assert_array_equal(alt.waypoints[-1], sc.queries[0])
    np.testing.assert_array_equal(alt.waypoints[0], p.waypoints[0])
    assert alt.obstacles == p.obstacles and alt.times.tolist() == p.times.tolist()


def test_example_robot_loaded_once():
    a, b = load_scenario(UR5), load_scenario(UR5)
    assert a.problem.space.robot is b.problem.space.robot


def test_urdf_srdf_and_rotation_forms(tmp_path):
    d = ur5_data()
    d["space"] = {"type": "Robot", "urdf": "example-robot-data:ur_description/urdf/ur5_robot.urdf",
                  "srdf": "example-robot-data:ur_description/srdf/ur5.srdf", "metric": "identity",
                  "self_collision": False}
    d["obstacles"][0] = {"type": "box", "position": [0.7, 0.0, -0.02], "rpy": [0, 0, 0.1],
                         "size": [0.8, 1.2, 0.04], "tau": 1e-3}
    d["obstacles"].append({"type": "sphere", "center": [-0.6, 0.0, 0.5], "radius": 0.1, "tau": 1e-3})
    sc = parse_scenario(d, tmp_path / "x.toml")
    sp = sc.problem.space
    assert sp.metric_name == "identity" and not sp.self_collision
    assert sp.robot.self_collision_pairs  # the SRDF was read
    np.testing.assert_allclose(sc.problem.obstacles[0].placement[:3, :3], pin.rpy.rpyToMatrix(0, 0, 0.1))
    assert sc.problem.obstacles[2].kind == "sphere"


# ---------------------------------------------------------------------- bad entries
def _space(d, **kw):
    d["space"].update(kw)


def _drop(table, key):
    def f(d):
        del table(d)[key]
    return f


BAD = {
    "unknown robot": (lambda d: _space(d, robot="ur6"), "[space].robot: unknown example 'ur6'"),
    "unknown locked joint": (lambda d: _space(d, locked_joints=["elbow"]),
                             "[space].locked_joints: unknown joint 'elbow'"),
    "locked joints not a list": (lambda d: _space(d, locked_joints="elbow_joint"), "[space].locked_joints"),
    "metric": (lambda d: _space(d, metric="euclid"), "[space].metric: expected one of"),
    "unknown space key": (lambda d: _space(d, colour="red"), "[space].colour: unknown key"),
    "robot and urdf": (lambda d: _space(d, urdf="x.urdf"), "[space]: give one of robot"),
    "srdf with robot": (lambda d: _space(d, srdf="x.srdf"), "[space].srdf: only with urdf"),
    "urdf missing": (lambda d: d.update(space={"type": "Robot", "urdf": "nope.urdf"}), "[space].urdf: no such file"),
    "self_collision": (lambda d: _space(d, self_collision="yes"), "[space].self_collision: expected true or false"),
    "root joint": (lambda d: d.update(space={"type": "Robot", "urdf": str(
        planner.robots.example_robot_data_dir() / "ur_description/urdf/ur5_robot.urdf"), "root_joint": "ball"}),
        "[space].root_joint: expected one of"),
    "q length": (lambda d: d["waypoints"][1].update(q=[0.0] * 5), "[[waypoints]][1].q: expected a list of 6 numbers"),
    "q limit": (lambda d: d["waypoints"][0].update(q=[9.0, 0, 0, 0, 0, 0]),
                "[[waypoints]][0].q: joint shoulder_pan_joint = 9 rad above its upper limit"),
    "q missing": (_drop(lambda d: d["waypoints"][0], "q"), "[[waypoints]][0].q: missing"),
    "waypoint position": (lambda d: d["waypoints"][0].update(position=[0, 0, 0]),
                          "[[waypoints]][0].position: unknown key"),
    "v0 length": (lambda d: d["problem"].update(v0=[0, 0]), "[problem].v0: expected a list of 6 numbers"),
    "box size": (lambda d: d["obstacles"][0].update(size=[0.8, -1.0, 0.04]), "[[obstacles]][0].size: expected 3 positive"),
    "box size missing": (_drop(lambda d: d["obstacles"][0], "size"), "[[obstacles]][0].size: missing"),
    "quaternion norm": (lambda d: d["obstacles"][0].update(quaternion=[0, 0, 0, 2]),
                        "[[obstacles]][0].quaternion: expected a unit quaternion"),
    "quaternion and rpy": (lambda d: d["obstacles"][0].update(rpy=[0, 0, 1]), "[[obstacles]][0]: give one of quaternion"),
    "position missing": (_drop(lambda d: d["obstacles"][1], "position"), "[[obstacles]][1].position: missing"),
    "cylinder radius": (_drop(lambda d: d["obstacles"][1], "radius"), "[[obstacles]][1].radius: missing"),
    "cylinder key": (lambda d: d["obstacles"][1].update(size=[1, 1, 1]), "[[obstacles]][1].size: unknown key"),
    "obstacle type": (lambda d: d["obstacles"][0].update(type="cone"), "[[obstacles]][0].type: expected one of"),
    "query length": (lambda d: d.update(queries=[{"q": [0.0] * 7}]), "[[queries]][0].q: expected a list of 6"),
    "query key": (lambda d: d.update(queries=[{"q": [0.0] * 6, "t": 3.0}]), "[[queries]][0].t: unknown key"),
    "waypoint in collision": (lambda d: d["obstacles"].append(
        {"type": "sphere", "center": [0.0, 0.0, 0.1], "radius": 0.2, "tau": 1e-3}), "waypoints[0]: in collision"),
}


@pytest.mark.parametrize("case", list(BAD), ids=list(BAD))
def test_bad_entries_name_file_and_key(case, tmp_path):
    edit, expected = BAD[case]
    d = copy.deepcopy(ur5_data())
    edit(d)
    path = tmp_path / "bad.toml"
    with pytest.raises(ScenarioError) as info:
        parse_scenario(d, path)
    msg = str(info.value)
    assert msg.startswith(f"{path}: ") and expected in msg, msg


def test_queries_need_a_robot(tmp_path):
    with (MODELS / "se3_two_spheres.toml").open("rb") as fh:
        d = tomllib.load(fh)
    d["queries"] = [{"q": [0.0] * 7}]
    with pytest.raises(ScenarioError, match=r"x\.toml: \[\[queries\]\]: alternative final waypoints"):
        parse_scenario(d, tmp_path / "x.toml")


def test_box_on_a_free_body_is_refused(tmp_path):
    with (MODELS / "se3_two_spheres.toml").open("rb") as fh:
        d = tomllib.load(fh)
    d["obstacles"].append({"type": "box", "position": [5, 5, 5], "size": [1, 1, 1], "tau": 1.0})
    with pytest.raises(ScenarioError, match=r"x\.toml: .*Box acts on a robot"):
        parse_scenario(d, tmp_path / "x.toml")


# -------------------------------------------------------------------------- solving
def test_ur5_table_demo_solves(tmp_path, capsys):
    """``planner demo ur5_table --fast``: the scenario, its via-point seed, the report and
    the outputs (the HTML page and plots are checked in test_robot_viz.py)."""
    from planner.cli import main

    out = tmp_path / "ur5"
    assert main(["demo", "ur5_table", "--fast", "--out", str(out), "-q", "--no-html"]) == 0
    text = capsys.readouterr().out
    assert "JointSpace('ur5'" in text and "peak |v|" in text and "clearance to obstacle 1 (cylinder)" in text
    assert "certificate: not available" in text
    assert {p.name for p in out.iterdir()} >= {"trajectory.npz", "trajectory.csv", "report.txt",
                                               "plot_joints.png", "plot_clearance.png"}
    z = np.load(out / "trajectory.npz")
    q0, q1 = load_scenario(UR5).problem.waypoints
    np.testing.assert_allclose(z["q"][0], q0, atol=1e-12)
    np.testing.assert_allclose(z["q"][-1], q1, atol=1e-9)
    assert z["q"].shape[1] == 6 and z["t"][-1] == pytest.approx(3.0)
