#!/usr/bin/env python3
"""MotionBenchMaker scenes for the Panda (and a UR5 table scene) as planner scenario TOMLs.

    python tools/make_mbm_scenes.py            # writes models/panda_*.toml, models/ur5_table.toml
    python tools/make_mbm_scenes.py --check    # recomputes, compares with the files on disk

Inputs: ``models/mbm/<scene>.json``, the MotionBenchMaker (github.com/KavrakiLab/motion_bench_maker,
commit bbd79d5565cba3fbd44827840eaf819c630c8bfe) scene YAML transcribed verbatim (``mbm_objects``) and
the same objects in the robot base frame (``objects``), with the problem file's ``base_offset`` and
``ee_offset``, the goal queries and the robot's start state (see each JSON's ``source``).
``models/mbm/ur5_table.json`` is this project's own scene (not from MotionBenchMaker).

Frames (MotionBenchMaker's code, not its README): ``src/scene_sampler.cpp`` SceneSampler::sample() calls
``scene->moveAllObjectsGlobal(base_offset)``: every object is moved by ``base_offset`` in the frame of the
robot's root link, the robot stays at the origin.  So an object's pose in the Panda base frame
(panda_link0) is ``base_offset * pose_yaml`` (with the identity orientation of every MBM Panda offset:
position + base_offset.position).  This script checks ``objects`` against ``mbm_objects`` that way.
(The inverse, ``base_offset^-1 * pose_yaml``, would put the tall bookshelf's top cans 2.08 m above the
Panda's base, out of its reach.)

Goal poses (``src/problem_generator.cpp`` ProblemGenerator::setStateFromQuery()):
    T_tip = T_object * T_offset * T_ee_offset^-1
for the solver tip frame of the ``panda_arm`` group, panda_link8, with the query's ``offset`` (the
"Front" grasp: 0.2 m in front of the object along its -x, 5 cm (2.5 cm table) up) and the problem's
``ee_offset`` (quaternion normalised here; MBM's has norm 0.99984).  That nominal pose puts the closed
fingers of the Panda (fingers locked at 0.0 here; MBM's start state opens them to 0.065) into the can
they grasp, so the pose used is the nominal pose backed off along the approach direction by the
smallest ``standoff`` in 0, 1, 2, ... cm at which the hand (hand and
fingers, rigid on the tip) is >= 1 cm from the grasped object (a property of the pose: 4 cm for every
MBM can here, 1.71 cm from the can; 0.71 cm at 3 cm), or further in 1 cm steps (up to 8 cm) until a
solution below is kept:
    T_tip = T_object * T_offset * Translation(-standoff, 0, 0) * T_ee_offset^-1
(the object frames of all MBM objects here are axis-aligned, so -x of the object is -x of the base).

IK: damped least squares / Levenberg-Marquardt on pin.log6(T_tip(q)^-1 T_goal) with
pin.computeFrameJacobian (LOCAL) and the right Jacobian of log6, projected on the joint limits, from
the start state and 64 uniform random configurations (numpy default_rng(0); 192 more when those give
fewer than 3 goals).  Solutions kept: pose
error < 1e-9, >= 0.01 rad inside the joint limits, every robot-geometry x object pair
(pin.computeDistances, coal) >= 1 cm, and every self pair not disabled in the robot's SRDF >= 1 cm.
Goals: per query object in MBM's order (Can1, Can2, ...), the kept solution nearest the start state
(joint-space Euclidean), for the first 3 objects that have one; when fewer objects have one (in the
nominal scenes the cans stand in rows along the approach direction, so only the front row is
reachable without passing through a can, and some front cans are out of the Panda's reach), further
kept solutions of those poses, each > 1 rad (Euclidean) from the goals already chosen (192 more seeds,
then the same objects backed off 1 cm further at a time).
"""

from __future__ import annotations

import argparse
import importlib.metadata
import json
import math
import sys
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin

ROOT = Path(__file__).resolve().parents[1]
MODELS = ROOT / "models"
MBM = MODELS / "mbm"

CLEARANCE = 0.01          # m, robot x object and enabled self pairs
LIMIT_MARGIN = 0.01       # rad, kept solutions are this far inside the joint limits
STANDOFFS = [0.01 * k for k in range(0, 9)]   # m, tried in order
N_SEEDS = 64              # random IK seeds per goal pose (plus the start state)
N_EXTRA_SEEDS = 192       # more seeds per pose when the first ones give fewer than N_GOALS goals
N_GOALS = 3               # goal configurations per Panda scene
T_GOAL = 3.0              # time of the goal waypoint in the TOML
#: the [solver] tables: the Panda scenes, and the UR5's (coarser knots; tol 1e-6: J is
#: settled long before the rounding floor of the Gauss-Newton steps)
PANDA_SOLVER = ['method = "direct"', "dt = 0.01", "fast_dt = 0.1     # --fast [s]"]
UR5_SOLVER = ['method = "direct"', "dt = 0.02", "fast_dt = 0.1     # --fast, and the via-point seed [s]",
              "tol = 1e-6"]

PANDA_SCENES = ["bookshelf_tall", "bookshelf_small", "bookshelf_thin", "table"]


# --------------------------------------------------------------------------------------------
# robots
# --------------------------------------------------------------------------------------------

def erd_share() -> Path:
    """The share folder holding example-robot-data/robots (the example-robot-data wheel)."""
    dist = importlib.metadata.distribution("example-robot-data")
    for f in dist.files or []:
        parts = Path(f).parts
        if parts and parts[0] == "cmeel.prefix" and "example-robot-data" in parts and "robots" in parts:
            return Path(dist.locate_file(Path(*parts[: parts.index("example-robot-data")])))
    raise RuntimeError("example-robot-data robots folder not found")


ROBOTS = {
    "panda": dict(urdf="panda_description/urdf/panda.urdf", srdf="panda_description/srdf/panda.srdf",
                  locked=["panda_finger_joint1", "panda_finger_joint2"], tip="panda_link8"),
    "ur5": dict(urdf="ur_description/urdf/ur5_robot.urdf", srdf="ur_description/srdf/ur5.srdf",
                locked=[], tip="tool0"),
}


class Robot:
    """Reduced Pinocchio model + collision model (robot geometries, SRDF-filtered self pairs)."""

    def __init__(self, name: str, finger: float = 0.0):
        spec = ROBOTS[name]
        share = erd_share()
        robots = share / "example-robot-data" / "robots"
        self.urdf = robots / spec["urdf"]
        self.srdf = robots / spec["srdf"]
        full = pin.buildModelFromUrdf(str(self.urdf))
        geom = pin.buildGeomFromUrdf(full, str(self.urdf), pin.GeometryType.COLLISION,
                                     package_dirs=[str(share)])
        locked = [full.getJointId(j) for j in spec["locked"]]
        assert all(0 < i < full.njoints for i in locked)
        q_ref = pin.neutral(full)          # fingers at 0.0 (or ``finger``)
        for j in spec["locked"]:
            q_ref[full.joints[full.getJointId(j)].idx_q] = finger
        if locked:
            self.model, self.geom = pin.buildReducedModel(full, geom, locked, q_ref)
        else:
            self.model, self.geom = full, geom
        self.name = name
        self.locked = spec["locked"]
        self.tip = spec["tip"]
        self.tip_id = self.model.getFrameId(self.tip)
        self.n_robot_geoms = self.geom.ngeoms
        # self pairs: all pairs of geometries on different joints, minus the SRDF's disabled ones
        self.geom.addAllCollisionPairs()
        pin.removeCollisionPairs(self.model, self.geom, str(self.srdf))
        self.n_self_pairs = len(self.geom.collisionPairs)
        self.lower = self.model.lowerPositionLimit.copy()
        self.upper = self.model.upperPositionLimit.copy()
        self.data = self.model.createData()

    def add_objects(self, objects):
        """Scene objects as coal shapes on the universe joint; a pair with every robot geometry."""
        self.object_names = []
        for ob in objects:
            shape = make_shape(ob)
            placement = pin.XYZQUATToSE3(np.array(list(ob["position"]) + list(ob["quaternion"]), float))
            go = pin.GeometryObject("obj_" + ob["id"], 0, 0, placement, shape)
            gid = self.geom.addGeometryObject(go)
            self.object_names.append(ob["id"])
            for i in range(self.n_robot_geoms):
                self.geom.addCollisionPair(pin.CollisionPair(i, gid))
        self.gdata = pin.GeometryData(self.geom)

    def distances(self, q):
        """(min robot x object distance, its pair, min enabled self distance, its pair)."""
        pin.computeDistances(self.model, self.data, self.geom, self.gdata, q)
        d_obj, p_obj, d_self, p_self = math.inf, None, math.inf, None
        for k, cp in enumerate(self.geom.collisionPairs):
            d = self.gdata.distanceResults[k].min_distance
            a, b = self.geom.geometryObjects[cp.first].name, self.geom.geometryObjects[cp.second].name
            if k < self.n_self_pairs:
                if d < d_self:
                    d_self, p_self = d, (a, b)
            elif d < d_obj:
                d_obj, p_obj = d, (a, b)
        return d_obj, p_obj, d_self, p_self

    def tip_pose(self, q) -> pin.SE3:
        pin.framesForwardKinematics(self.model, self.data, q)
        return pin.SE3(self.data.oMf[self.tip_id])

    def ik(self, T_goal: pin.SE3, q0, iters=400, tol=1e-10):
        """LM on log6(T(q)^-1 T_goal); joint limits by projection.  Returns (q, error norm)."""
        model, data = self.model, self.data
        q = np.clip(q0.copy(), self.lower, self.upper)
        lam = 1e-2
        err_norm = math.inf
        for _ in range(iters):
            pin.framesForwardKinematics(model, data, q)
            iMd = data.oMf[self.tip_id].actInv(T_goal)
            err = pin.log6(iMd).vector
            err_norm = float(np.linalg.norm(err))
            if err_norm < tol:
                break
            J = pin.computeFrameJacobian(model, data, q, self.tip_id, pin.LOCAL)
            J = -pin.Jlog6(iMd.inverse()) @ J          # d err / d q
            H = J.T @ J
            g = J.T @ err
            while True:
                dq = -np.linalg.solve(H + lam * np.eye(model.nv), g)
                q_new = np.clip(pin.integrate(model, q, dq), self.lower, self.upper)
                pin.framesForwardKinematics(model, data, q_new)
                e_new = float(np.linalg.norm(pin.log6(data.oMf[self.tip_id].actInv(T_goal)).vector))
                if e_new < err_norm:
                    q = q_new
                    lam = max(lam / 3.0, 1e-9)
                    break
                lam *= 4.0
                if lam > 1e6:
                    return q, err_norm
        return q, err_norm


def make_shape(ob):
    if ob["type"] == "box":
        return coal.Box(*[float(v) for v in ob["size"]])
    if ob["type"] == "cylinder":
        return coal.Cylinder(float(ob["radius"]), float(ob["length"]))
    raise ValueError(ob["type"])


# --------------------------------------------------------------------------------------------
# scene data
# --------------------------------------------------------------------------------------------

def se3(position, quaternion) -> pin.SE3:
    q = np.array(quaternion, float)
    return pin.XYZQUATToSE3(np.r_[np.array(position, float), q / np.linalg.norm(q)])


def check_base_frame(scene):
    """``objects`` == base_offset * ``mbm_objects`` (poses), same dimensions."""
    B = se3(scene["base_offset"]["position"], scene["base_offset"]["orientation"])
    assert len(scene["objects"]) == len(scene["mbm_objects"])
    for raw, ob in zip(scene["mbm_objects"], scene["objects"]):
        assert raw["id"] == ob["id"] and raw["type"] == ob["type"]
        T = B * se3(raw["position"], raw["orientation"])
        T2 = se3(ob["position"], ob["quaternion"])
        assert np.allclose(T.homogeneous, T2.homogeneous, atol=1e-12), ob["id"]
        if ob["type"] == "box":
            assert list(raw["dimensions"]) == list(ob["size"])
        else:   # SolidPrimitive CYLINDER: [height, radius]
            assert list(raw["dimensions"]) == [ob["length"], ob["radius"]]


def goal_pose(scene, obj_id, query, standoff):
    """T_link8 = T_object * T_offset * Translation(-standoff, 0, 0) * T_ee_offset^-1 (base frame)."""
    ob = next(o for o in scene["objects"] if o["id"] == obj_id)
    T_obj = se3(ob["position"], ob["quaternion"])
    off = query["offset"]
    T_off = se3(off["position"], off["orientation"])
    back = pin.SE3(np.eye(3), np.array([-standoff, 0.0, 0.0]))
    E = se3(scene["ee_offset"]["position"], scene["ee_offset"]["orientation"])
    return T_obj * T_off * back * E.inverse()


def start_configuration(robot: Robot, scene):
    st = scene["start_state"]
    named = dict(zip(st["name"], st["position"]))
    q = np.array([named[robot.model.names[j]] for j in range(1, robot.model.njoints)], float)
    assert q.size == robot.model.nq
    return q


# --------------------------------------------------------------------------------------------
# goals
# --------------------------------------------------------------------------------------------

def feasible_solutions(robot: Robot, T_goal, q_start, rng, warm=(), converged=None, n_seeds=None):
    """Kept IK solutions for T_goal, nearest q_start first.  Seeds: q_start, ``warm`` (e.g. the
    solutions of the previous standoff), N_SEEDS uniform random.  ``converged`` collects every
    converged solution (collision-free or not)."""
    n_seeds = N_SEEDS if n_seeds is None else n_seeds
    seeds = [q_start] + list(warm) + [rng.uniform(robot.lower, robot.upper) for _ in range(n_seeds)]
    sols = []
    for s in seeds:
        q, e = robot.ik(T_goal, s)
        if e > 1e-9:
            continue
        if converged is not None:
            converged.append(q)
        if not np.all((q >= robot.lower + LIMIT_MARGIN) & (q <= robot.upper - LIMIT_MARGIN)):
            continue
        d_obj, p_obj, d_self, p_self = robot.distances(q)
        if d_obj >= CLEARANCE and d_self >= CLEARANCE:
            sols.append(dict(q=q, d_obj=d_obj, p_obj=p_obj, d_self=d_self, p_self=p_self, err=e))
    sols.sort(key=lambda s: float(np.linalg.norm(s["q"] - q_start)))
    return sols


def grasp_standoff(robot: Robot, scene, obj_id, query):
    """Smallest standoff in STANDOFFS at which the hand (every geometry rigidly attached to the tip
    frame: hand and locked fingers) is >= CLEARANCE from the grasped object.  A property of the goal
    pose alone (the hand moves rigidly with the tip), so no IK is needed."""
    q = pin.neutral(robot.model)
    pin.framesForwardKinematics(robot.model, robot.data, q)
    pin.updateGeometryPlacements(robot.model, robot.data, robot.geom, robot.gdata)
    tip_joint = robot.model.frames[robot.tip_id].parentJoint
    oMtip = robot.data.oMf[robot.tip_id]
    hand = [(robot.geom.geometryObjects[i].geometry, oMtip.actInv(robot.gdata.oMg[i]))
            for i in range(robot.n_robot_geoms) if robot.geom.geometryObjects[i].parentJoint == tip_joint]
    ob = next(o for o in scene["objects"] if o["id"] == obj_id)
    T_ob = se3(ob["position"], ob["quaternion"])
    shape = make_shape(ob)
    for standoff in STANDOFFS:
        T = goal_pose(scene, obj_id, query, standoff)
        d = min(geom_distance(g, T * tMg, shape, T_ob) for g, tMg in hand)
        if d >= CLEARANCE:
            return standoff, d
    raise RuntimeError(f"{obj_id}: hand within {CLEARANCE} m of it for every standoff")


def geom_distance(g1, M1: pin.SE3, g2, M2: pin.SE3) -> float:
    req, res = coal.DistanceRequest(), coal.DistanceResult()
    return coal.distance(g1, coal.Transform3s(M1.rotation, M1.translation),
                         g2, coal.Transform3s(M2.rotation, M2.translation), req, res)


def panda_goals(robot: Robot, scene, q_start, log):
    """Per query object (MBM's order): its goal pose backed off by grasp_standoff(), or further (1 cm
    steps) until a kept IK solution exists.  Goals: the nearest-to-start kept solution of the first N_GOALS objects that have
    one; if fewer, further kept solutions of those poses (> 1 rad from the goals chosen)."""
    rng = np.random.default_rng(0)
    candidates = sorted(((q, o) for q in scene["goal_queries"] for o in q["objects"]),
                        key=lambda c: natural_key(c[1]))
    found = []
    for query, obj in candidates:
        standoff0, d_hand = grasp_standoff(robot, scene, obj, query)
        for standoff in [d for d in STANDOFFS if d >= standoff0]:
            T = goal_pose(scene, obj, query, standoff)
            conv = []
            sols = feasible_solutions(robot, T, q_start, rng, (), conv)
            log(f"  {obj}_{query['tag']}: standoff {standoff:.2f} m (hand - {obj} >= 1 cm from {standoff0:.2f} m), "
                f"{len(conv)} IK solutions, {len(sols)} kept")
            if sols:
                found.append(dict(object=obj, tag=query["tag"], query=query, standoff=standoff, pose=T, sols=sols))
                break
            if not conv:    # pose out of reach: backing off further does not bring it in here
                break
    goals = select_goals(found, q_start)
    if len(goals) < N_GOALS and found:
        log(f"  {len(goals)} goals: {N_EXTRA_SEEDS} more seeds for each pose with kept solutions")
        for f in found:
            f["sols"] = sorted(f["sols"] + feasible_solutions(robot, f["pose"], q_start, rng, n_seeds=N_EXTRA_SEEDS),
                               key=lambda s: float(np.linalg.norm(s["q"] - q_start)))
        goals = select_goals(found, q_start)
    extra = [dict(f) for f in found]
    while len(goals) < N_GOALS and extra:
        # still short: the same objects backed off 1 cm further (a different pose of the same grasp)
        nxt = []
        for f in extra:
            standoff = round(f["standoff"] + 0.01, 10)
            if standoff > STANDOFFS[-1] + 1e-12:
                continue
            T = goal_pose(scene, f["object"], f["query"], standoff)
            sols = feasible_solutions(robot, T, q_start, rng)
            log(f"  {len(goals)} goals: {f['object']}_{f['tag']} at standoff {standoff:.2f} m, {len(sols)} kept")
            g = dict(f, standoff=standoff, pose=T, sols=sols)
            nxt.append(g)
            if sols:
                found.append(g)
        extra = nxt
        goals = select_goals(found, q_start)
    return goals


def select_goals(found, q_start):
    goals = []
    for f in found:
        if len(goals) < N_GOALS:
            goals.append(dict(f, **f["sols"][0]))
    for f in found * N_GOALS:
        if len(goals) >= N_GOALS:
            break
        for s in f["sols"]:
            if all(np.linalg.norm(s["q"] - g["q"]) > 1.0 for g in goals):
                goals.append(dict(f, **s))
                break
    return goals


def natural_key(s):
    import re
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", s)]


# --------------------------------------------------------------------------------------------
# TOML
# --------------------------------------------------------------------------------------------

def fnum(x: float) -> str:
    x = float(x)
    if x == 0.0:
        return "0.0"
    return repr(x)


def flist(v, fmt=fnum) -> str:
    return "[" + ", ".join(fmt(x) for x in v) + "]"


def pose7(T: pin.SE3):
    v = pin.SE3ToXYZQUAT(T)
    if v[6] < 0:
        v[3:] = -v[3:]
    return v


def obstacle_block(ob) -> str:
    lines = [f"[[obstacles]]   # {ob['id']}", f'type = "{ob["type"]}"',
             f"position = {flist(ob['position'])}", f"quaternion = {flist(ob['quaternion'])}"]
    if ob["type"] == "box":
        lines.append(f"size = {flist(ob['size'])}")
    else:
        lines.append(f"radius = {fnum(ob['radius'])}")
        lines.append(f"length = {fnum(ob['length'])}")
    lines.append("tau = 1e-3")
    return "\n".join(lines)


def write_toml(path: Path, name, description, header, robot_name, locked, q_start, goals, objects, tip,
               solver=PANDA_SOLVER):
    nv = len(q_start)
    zeros = flist([0] * nv, lambda x: "0")
    out = ["\n".join("# " + h if h else "#" for h in header), "",
           f'name = "{name}"', f"description = {json.dumps(description)}", "",
           "[space]", 'type = "Robot"', f'robot = "{robot_name}"                       # example-robot-data name',
           f"locked_joints = {json.dumps(locked)}", 'metric = "kinetic"', "",
           "[problem]", "sigma = 0.0", f"v0 = {zeros}", f"vT = {zeros}", "",
           "[[waypoints]]   # start", "t = 0.0", f"q = {flist(q_start)}", ""]
    g0 = goals[0]
    out += [f"[[waypoints]]   # goal 0: {g0['label']}", f"t = {fnum(T_GOAL)}", f"q = {flist(g0['q'])}",
            f"# frame_pose = {flist(pose7(g0['pose']))}   # {tip} [x, y, z, qx, qy, qz, qw], base frame", ""]
    for k, g in enumerate(goals[1:], start=1):
        out += [f"[[queries]]   # goal {k}: {g['label']}", f"q = {flist(g['q'])}",
                f"frame_pose = {flist(pose7(g['pose']))}   # {tip} [x, y, z, qx, qy, qz, qw], base frame", ""]
    for ob in objects:
        out += [obstacle_block(ob), ""]
    out += ["[solver]", *solver, ""]
    text = "\n".join(out)
    return text


# --------------------------------------------------------------------------------------------
# scenes
# --------------------------------------------------------------------------------------------

def make_panda_scene(key, log):
    scene = json.loads((MBM / f"{key}.json").read_text())
    check_base_frame(scene)
    robot = Robot("panda")
    assert robot.tip == scene["tip_frame"]
    robot.add_objects(scene["objects"])
    q_start = start_configuration(robot, scene)
    d0 = robot.distances(q_start)
    log(f"{key}: {len(scene['objects'])} objects, start clearance {d0[0] * 100:.2f} cm ({d0[1][0]} - {d0[1][1]}), "
        f"self {d0[2] * 100:.2f} cm; {robot.n_self_pairs} enabled self pairs")
    assert d0[0] >= CLEARANCE and d0[2] >= CLEARANCE
    goals = panda_goals(robot, scene, q_start, log)
    if len(goals) < N_GOALS:
        raise RuntimeError(f"{key}: only {len(goals)} goals")
    other_fingers = []
    for finger in (0.001, 0.04):       # SRDF default, fully open
        r2 = Robot("panda", finger)
        r2.add_objects(scene["objects"])
        ds = [r2.distances(q) for q in [q_start] + [g["q"] for g in goals]]
        other_fingers.append((finger, min(d[0] for d in ds), min(d[2] for d in ds)))
    src = scene["source"]
    for g in goals:
        off = g["query"]["offset"]
        g["label"] = (f"{g['object']}_{g['tag']}, MBM offset {flist(off['position'], fmt=lambda x: f'{x:g}')}, "
                      f"standoff {g['standoff']:.2f} m, clearance {g['d_obj'] * 100:.2f} cm "
                      f"({g['p_obj'][0]} - {g['p_obj'][1]}), self {g['d_self'] * 100:.2f} cm")
    bo = scene["base_offset"]
    header = [
        f"MotionBenchMaker {key.replace('_', ' ')} scene for the Panda, made by tools/make_mbm_scenes.py from models/mbm/{key}.json.",
        f"Source: github.com/{src['repository']} at commit {src['commit']}:",
        f"  scene    {src['scene']} ({len(scene['objects'])} collision objects, nominal: no `variation` sampling)",
        f"  problem  {src['problem']} (base_offset, ee_offset, planning_group panda_arm)",
        f"  queries  {', '.join(src['queries'])}",
        f"  robot    {src['robot']} (start state: panda_joint1..7 = {flist(q_start, fmt=lambda x: f'{x:g}')}; fingers 0.065 there, locked at 0.0 here)",
    ]
    if "queries_note" in src:
        header.append(f"  note: {src['queries_note']}")
    header += [
        f"base_offset: position {bo['position']}, orientation {bo['orientation']} (x, y, z, w).  MBM moves every scene object by it",
        "  (src/scene_sampler.cpp: scene->moveAllObjectsGlobal(base_offset)), the robot stays at the origin, so the",
        "  obstacles below (robot base frame = panda_link0) are base_offset * pose_yaml, i.e. pose_yaml + base_offset.position.",
        "Goals: MBM's goal pose of the panda_arm IK tip panda_link8 (src/problem_generator.cpp setStateFromQuery):",
        "  T = T_object * T_offset * Translation(-standoff, 0, 0) * T_ee_offset^-1, ee_offset = "
        f"{scene['ee_offset']['position']} / {scene['ee_offset']['orientation']} (normalised),",
        "  standoff = the smallest of 0, 1, 2, ... cm putting the hand >= 1 cm from the grasped can (at MBM's nominal pose,",
        "  standoff 0, the closed fingers are inside it), or the next one with a kept solution.  IK: Levenberg-Marquardt on pin.log6 with pin.computeFrameJacobian,",
        "  from the start and 64 random seeds, >= 0.01 rad inside the joint limits; kept if pose error < 1e-9, >= 1 cm from every obstacle and",
        "  >= 1 cm on every self pair not disabled in panda_description/srdf/panda.srdf (coal distances on the URDF's",
        "  collision meshes, fingers at 0.0); the kept solution nearest the start is the goal.",
        f"Goal 0 = the final waypoint; goals 1..{len(goals) - 1} = [[queries]] (alternative final waypoints).",
        f"Minimum clearance over start and goals: {min([d0[0]] + [g['d_obj'] for g in goals]) * 100:.2f} cm to obstacles, "
        f"{min([d0[2]] + [g['d_self'] for g in goals]) * 100:.2f} cm self (fingers at 0.0); "
        + "; ".join(f"fingers at {f:g}: {a * 100:.2f} / {b * 100:.2f} cm" for f, a, b in other_fingers) + ".",
    ]
    objs = sorted({g["object"] for g in goals}, key=natural_key)
    standoffs = " / ".join(f"{d * 100:.0f}" for d in sorted({g["standoff"] for g in goals}))
    description = (f"MotionBenchMaker's {key.replace('_', ' ')} scene (KavrakiLab/motion_bench_maker, nominal, "
                   f"{len(scene['objects'])} obstacles) for the Panda: from MBM's ready state to the Front grasp pose "
                   f"of {', '.join(objs)} backed off {standoffs} cm "
                   f"(collision-free IK goals, >= 1 cm clearance); {len(goals) - 1} more goals as [[queries]].")
    text = write_toml(MODELS / f"panda_{key}.toml", f"panda_{key}", description, header, "panda", robot.locked,
                      q_start, goals, scene["objects"], robot.tip)
    return f"panda_{key}.toml", text


def make_ur5_table(log):
    scene = json.loads((MBM / "ur5_table.json").read_text())
    robot = Robot("ur5")
    robot.add_objects(scene["objects"])
    q_ref = np.array(scene["reference_configuration"], float)
    rng = np.random.default_rng(0)
    configs = []
    for g in scene["tool_poses"]:
        T = se3(g["position"], g["quaternion"])
        sols = feasible_solutions(robot, T, q_ref, rng)
        sols = [s for s in sols if np.all(np.abs(s["q"]) <= math.pi)]
        if not sols:
            raise RuntimeError(f"ur5_table: no solution for {g['label']}")
        s = sols[0]
        s.update(pose=T, label=g["label"])
        configs.append(s)
        log(f"  ur5 {g['label']}: clearance {s['d_obj'] * 100:.2f} cm ({s['p_obj'][0]} - {s['p_obj'][1]}), "
            f"self {s['d_self'] * 100:.2f} cm, {len(sols)} feasible")
    for c in configs:
        c["label"] += (f", clearance {c['d_obj'] * 100:.2f} cm ({c['p_obj'][0]} - {c['p_obj'][1]}), "
                       f"self {c['d_self'] * 100:.2f} cm")
    start, goal = configs
    header = [
        "UR5 over a table around a vertical post, made by tools/make_mbm_scenes.py from models/mbm/ur5_table.json.",
        "Not a MotionBenchMaker scene: a table box and one cylinder post chosen for this project.",
        f"Robot: example-robot-data ur_description/urdf/ur5_robot.urdf (collision meshes), SRDF ur_description/srdf/ur5.srdf.",
        "Start and goal: tool0 pointing down on either side of the post (poses in models/mbm/ur5_table.json), by the same",
        "  Levenberg-Marquardt IK on pin.log6 as the Panda scenes, joints kept in [-pi, pi], the solution nearest",
        f"  {flist(q_ref, fmt=lambda x: f'{x:.4g}')} (elbow up, wrist down); >= 1 cm from every obstacle and on every SRDF-enabled self pair.",
        f"Start: {start['label']}",
        f"  frame_pose = {flist(pose7(start['pose']))}   # tool0 [x, y, z, qx, qy, qz, qw], base frame",
        f"Minimum clearance: {min(c['d_obj'] for c in configs) * 100:.2f} cm to obstacles, "
        f"{min(c['d_self'] for c in configs) * 100:.2f} cm self.",
    ]
    goal["label"] = goal["label"]
    description = ("UR5 over a table around a vertical post (a scene made for this project, not MotionBenchMaker's): "
                   "tool0 pointing down, from the left of the post to its right, >= 1 cm clearance at both ends.")
    text = write_toml(MODELS / "ur5_table.toml", "ur5_table", description, header, "ur5", [], start["q"], [goal],
                      scene["objects"], robot.tip, solver=UR5_SOLVER)
    log(f"ur5_table: {len(scene['objects'])} objects")
    return "ur5_table.toml", text


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--check", action="store_true", help="compare with the files on disk, write nothing")
    ap.add_argument("--only", nargs="*", help="scene keys (bookshelf_tall ... table, ur5_table)")
    args = ap.parse_args(argv)
    keys = args.only or PANDA_SCENES + ["ur5_table"]
    log = lambda s: print(s, flush=True)
    bad = 0
    for key in keys:
        fname, text = make_ur5_table(log) if key == "ur5_table" else make_panda_scene(key, log)
        path = MODELS / fname
        if args.check:
            same = path.exists() and path.read_text() == text
            log(f"{fname}: {'same' if same else 'DIFFERS'}")
            bad += not same
        else:
            path.write_text(text)
            log(f"wrote {path.relative_to(ROOT)}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
