"""The MotionBenchMaker scenario files (models/panda_*.toml, models/ur5_table.toml).

Independent of tools/make_mbm_scenes.py: the robot, its collision model and the obstacles are rebuilt
here from the example-robot-data URDF/SRDF and the TOML, and the distances recomputed with
pinocchio + coal.  Checks: the fields of the scenario format, joint limits, >= 1 cm from every obstacle
and on every self pair the SRDF leaves enabled, the goal configurations' tip pose = their stored
frame_pose (1e-4), the Panda obstacles = base_offset * the transcribed MBM scene, start = MBM's ready.
"""

from __future__ import annotations

import importlib.metadata
import json
import re
import tomllib
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio")
coal = pytest.importorskip("coal")

MODELS = Path(__file__).resolve().parents[1] / "models"
PANDA_FILES = ["panda_bookshelf_tall", "panda_bookshelf_small", "panda_bookshelf_thin", "panda_table"]
FILES = PANDA_FILES + ["ur5_table"]
CLEARANCE = 0.01
MARGIN = 1e-6            # distances are recomputed: allow round-off on the 1 cm bound

ROBOTS = {
    "panda": ("panda_description/urdf/panda.urdf", "panda_description/srdf/panda.srdf", "panda_link8"),
    "ur5": ("ur_description/urdf/ur5_robot.urdf", "ur_description/srdf/ur5.srdf", "tool0"),
}
MBM_READY = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]
FRAME_POSE_COMMENT = re.compile(r"^#\s*frame_pose\s*=\s*(\[[^\]]*\])", re.M)


def share() -> Path:
    dist = importlib.metadata.distribution("example-robot-data")
    for f in dist.files or []:
        parts = Path(f).parts
        if parts and parts[0] == "cmeel.prefix" and "example-robot-data" in parts and "robots" in parts:
            return Path(dist.locate_file(Path(*parts[: parts.index("example-robot-data")])))
    raise RuntimeError("example-robot-data robots folder not found")


@lru_cache(maxsize=None)
def robot(name: str, locked: tuple):
    urdf_rel, srdf_rel, tip = ROBOTS[name]
    base = share()
    urdf = base / "example-robot-data" / "robots" / urdf_rel
    srdf = base / "example-robot-data" / "robots" / srdf_rel
    model = pin.buildModelFromUrdf(str(urdf))
    geom = pin.buildGeomFromUrdf(model, str(urdf), pin.GeometryType.COLLISION, package_dirs=[str(base)])
    if locked:
        ids = [model.getJointId(j) for j in locked]
        assert all(0 < i < model.njoints for i in ids), locked
        model, geom = pin.buildReducedModel(model, geom, ids, pin.neutral(model))
    geom.addAllCollisionPairs()
    pin.removeCollisionPairs(model, geom, str(srdf))
    self_pairs = [(cp.first, cp.second) for cp in geom.collisionPairs]
    return model, geom, self_pairs, tip


@lru_cache(maxsize=None)
def scenario(name: str):
    text = (MODELS / f"{name}.toml").read_text()
    return tomllib.loads(text), text


def shape(ob):
    if ob["type"] == "box":
        return coal.Box(*map(float, ob["size"]))
    if ob["type"] == "cylinder":
        return coal.Cylinder(float(ob["radius"]), float(ob["length"]))
    raise AssertionError(ob["type"])


def placement(position, quaternion) -> pin.SE3:
    q = np.asarray(quaternion, float)
    assert abs(np.linalg.norm(q) - 1.0) < 1e-9
    return pin.XYZQUATToSE3(np.r_[np.asarray(position, float), q])


def distances(name: str, qs):
    """Per configuration: (min robot x obstacle distance, min enabled self-pair distance)."""
    sc, _ = scenario(name)
    model, geom0, self_pairs, _ = robot(sc["space"]["robot"], tuple(sc["space"]["locked_joints"]))
    geom = geom0.copy()
    n_robot = geom.ngeoms
    geom.removeAllCollisionPairs()
    for a, b in self_pairs:
        geom.addCollisionPair(pin.CollisionPair(a, b))
    for k, ob in enumerate(sc["obstacles"]):
        gid = geom.addGeometryObject(pin.GeometryObject(f"obstacle_{k}", 0, 0,
                                                        placement(ob["position"], ob["quaternion"]), shape(ob)))
        for i in range(n_robot):
            geom.addCollisionPair(pin.CollisionPair(i, gid))
    data, gdata = model.createData(), pin.GeometryData(geom)
    out = []
    for q in qs:
        pin.computeDistances(model, data, geom, gdata, np.asarray(q, float))
        d = np.array([r.min_distance for r in gdata.distanceResults])
        out.append((d[len(self_pairs):].min(), d[: len(self_pairs)].min() if self_pairs else np.inf))
    return out


def configurations(sc):
    return [w["q"] for w in sc["waypoints"]] + [qq["q"] for qq in sc.get("queries", [])]


# ------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("name", FILES)
def test_format(name):
    sc, text = scenario(name)
    assert sc["name"] == name
    assert isinstance(sc["description"], str) and sc["description"]
    sp = sc["space"]
    assert sp["type"] == "Robot" and sp["robot"] in ROBOTS and sp["metric"] == "kinetic"
    assert isinstance(sp["locked_joints"], list)
    if sp["robot"] == "panda":
        assert sp["locked_joints"] == ["panda_finger_joint1", "panda_finger_joint2"]
    model = robot(sp["robot"], tuple(sp["locked_joints"]))[0]
    pr = sc["problem"]
    assert pr["sigma"] == 0.0
    assert pr["v0"] == [0] * model.nv and pr["vT"] == [0] * model.nv
    wps = sc["waypoints"]
    assert len(wps) == 2 and wps[0]["t"] == 0.0 and wps[1]["t"] > 0.0
    for q in configurations(sc):
        assert len(q) == model.nq and all(isinstance(x, float) for x in q)
    for qq in sc.get("queries", []):
        assert set(qq) == {"q", "frame_pose"} and len(qq["frame_pose"]) == 7
    assert len(FRAME_POSE_COMMENT.findall(text)) >= 1       # the goal waypoint's pose
    assert sc["obstacles"]
    for ob in sc["obstacles"]:
        keys = {"type", "position", "quaternion", "tau"} | ({"size"} if ob["type"] == "box" else {"radius", "length"})
        assert set(ob) == keys, ob
        assert ob["tau"] == 1e-3 and len(ob["position"]) == 3 and len(ob["quaternion"]) == 4
    solver = {"method": "direct", "dt": 0.01, "fast_dt": 0.1}  # the UR5: coarser knots, tol 1e-6
    assert sc["solver"] == (solver | {"dt": 0.02, "tol": 1e-6} if sp["robot"] == "ur5" else solver)
    if sp["robot"] == "panda":
        assert len(sc["queries"]) == 2                      # 3 goals: the final waypoint + 2 queries
        assert "KavrakiLab/motion_bench_maker" in text and "base_offset" in text


@pytest.mark.parametrize("name", FILES)
def test_joint_limits(name):
    sc, _ = scenario(name)
    model = robot(sc["space"]["robot"], tuple(sc["space"]["locked_joints"]))[0]
    for q in configurations(sc):
        q = np.asarray(q)
        assert np.all(q >= model.lowerPositionLimit) and np.all(q <= model.upperPositionLimit), q


@pytest.mark.parametrize("name", FILES)
def test_collision_free_with_clearance(name):
    sc, _ = scenario(name)
    for q, (d_obj, d_self) in zip(configurations(sc), distances(name, configurations(sc))):
        assert d_obj >= CLEARANCE - MARGIN, (q, d_obj)
        assert d_self >= CLEARANCE - MARGIN, (q, d_self)


@pytest.mark.parametrize("name", FILES)
def test_goal_poses(name):
    sc, text = scenario(name)
    model, _, _, tip = robot(sc["space"]["robot"], tuple(sc["space"]["locked_joints"]))
    data = model.createData()
    fid = model.getFrameId(tip)
    assert fid < model.nframes and tip in text
    comments = [json.loads(m) for m in FRAME_POSE_COMMENT.findall(text)]
    # the goal waypoint's pose is the comment after its q; the ur5 start's is in the header
    pairs = [(sc["waypoints"][-1]["q"], comments[-1])] + [(qq["q"], qq["frame_pose"]) for qq in sc.get("queries", [])]
    if sc["space"]["robot"] == "ur5":
        header_pose = re.search(r"^#\s+frame_pose\s*=\s*(\[[^\]]*\])", text, re.M)
        pairs.append((sc["waypoints"][0]["q"], json.loads(header_pose.group(1))))
    for q, pose in pairs:
        pin.framesForwardKinematics(model, data, np.asarray(q, float))
        M = data.oMf[fid]
        target = placement(pose[:3], pose[3:])
        assert np.linalg.norm(M.translation - target.translation) < 1e-4
        assert np.linalg.norm(pin.log3(M.rotation.T @ target.rotation)) < 1e-4


@pytest.mark.parametrize("name", PANDA_FILES)
def test_panda_scene_matches_mbm_transcription(name):
    """Obstacles = base_offset * (the MBM scene YAML as transcribed in models/mbm), start = MBM ready."""
    sc, _ = scenario(name)
    mbm = json.loads((MODELS / "mbm" / f"{name.removeprefix('panda_')}.json").read_text())
    assert mbm["source"]["repository"] == "KavrakiLab/motion_bench_maker"
    off = mbm["base_offset"]
    B = placement(off["position"], off["orientation"])
    raw = mbm["mbm_objects"]
    assert len(sc["obstacles"]) == len(raw)
    for ob, r in zip(sc["obstacles"], raw):
        assert ob["type"] == r["type"]
        M = B * placement(r["position"], r["orientation"])
        assert np.allclose(ob["position"], M.translation, atol=1e-12)
        assert np.allclose(placement(ob["position"], ob["quaternion"]).rotation, M.rotation, atol=1e-12)
        if r["type"] == "box":
            assert ob["size"] == r["dimensions"]
        else:  # shape_msgs/SolidPrimitive CYLINDER dimensions: [height, radius]
            assert [ob["length"], ob["radius"]] == r["dimensions"]
    st = dict(zip(mbm["start_state"]["name"], mbm["start_state"]["position"]))
    ready = [st[f"panda_joint{i}"] for i in range(1, 8)]
    assert ready == MBM_READY
    assert sc["waypoints"][0]["q"] == ready
