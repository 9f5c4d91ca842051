"""Peer: Drake's KinematicTrajectoryOptimization (pydrake.planning) with minimum-distance
constraints, on a planner robot Problem (a JointSpace with world shapes).

Plant
    A MultibodyPlant parsed from the same URDF (example-robot-data's
    robots/panda_description/urdf/panda.urdf, ``robot.urdf``) with its <visual> and
    <collision> elements removed and the locked joints (the fingers) turned into fixed
    joints; ``panda_link0`` welded to the world. The collision geometry is then registered
    from planner's own pin.GeometryModel, so it is the *same* geometry: every mesh as its
    convex hull (``Convex(points)``, Drake computes the hull of the same vertices), the
    finger boxes as boxes, each on the body of its parent joint with its pin placement
    (pin's placements already include the fixed finger/hand transforms); the scene's
    boxes, cylinders and spheres on the world body. Collision filtering: every robot-robot
    pair that planner does not check (the SRDF-disabled pairs) is excluded, so Drake's
    candidate pairs are planner's pairs (moving geometries × obstacles + enabled self
    pairs; the anchored link0 only meets moving links, as in planner).

Program
    ``KinematicTrajectoryOptimization(nq, num_control_points, spline_order=4)`` (a cubic
    B-spline q(s), s ∈ [0, 1]) with: duration fixed to the query's T
    (``AddDurationConstraint(T, T)``); start and goal positions; zero velocity at both
    ends; the URDF position limits (``AddPositionBounds``) and velocity limits
    (``AddVelocityBounds``); a ``MinimumDistanceLowerBoundConstraint`` (bound ``margin``,
    halved to half the end clearance when an end is closer than 2·margin; influence
    distance offset 0.05 m) at ``collision_samples`` evenly spaced s. Cost (what Drake
    users write, as in the manipulation course's KTO examples): ``AddPathLengthCost(1)``
    + ``AddPathEnergyCost(1)`` (the energy term regularises the parametrisation, which
    path length alone leaves free); ``cost="accel"`` replaces the energy term by the
    squared second differences of the control points (an acceleration proxy).
    Initial guess: the straight line q0 → qT (control points evenly spaced on it).
    Solver: whatever ``pydrake.solvers.Solve`` picks (SNOPT, shipped in the pip wheel).

Time = build (plant, scene graph, program) + solve, both reported.
"""

from __future__ import annotations

import re
import time
from dataclasses import dataclass, field

import numpy as np

__all__ = ["DrakeResult", "available", "build_plant", "solve_kto"]


def available() -> tuple[bool, str]:
    try:
        import pydrake  # noqa: F401
        from pydrake.planning import KinematicTrajectoryOptimization  # noqa: F401
    except Exception as exc:  # pragma: no cover - depends on the install
        return False, f"pydrake not importable: {exc}"
    return True, ""


def _urdf_text(robot, locked) -> str:
    text = open(robot.urdf).read()
    text = re.sub(r"<visual\b.*?</visual>", "", text, flags=re.S)
    text = re.sub(r"<collision\b.*?</collision>", "", text, flags=re.S)
    text = re.sub(r"<mimic\b[^>]*/>", "", text)
    text = re.sub(r"<safety_controller\b[^>]*/>", "", text)
    for name in locked:
        text = re.sub(rf'(<joint\s+name="{re.escape(name)}"\s+type=")[a-z]+(")', r"\1fixed\2", text)
    return text


def build_plant(problem):
    """(diagram, plant, scene_graph, geometry ids per pin geometry, obstacle ids)."""
    import coal
    from pydrake.geometry import Box, CollisionFilterDeclaration, Convex, Cylinder, GeometrySet, Sphere
    from pydrake.math import RigidTransform
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, CoulombFriction
    from pydrake.systems.framework import DiagramBuilder

    from planner.obstacles import Sphere as PSphere
    from planner.shapes import Box as PBox
    from planner.shapes import Cylinder as PCylinder

    robot = problem.space.robot
    pm = robot.model
    # the joints planner locked (the fingers): in the URDF, not in the reduced model
    import pinocchio as pin

    full = pin.buildModelFromUrdf(robot.urdf)
    locked = [n for n in full.names[1:] if n not in set(pm.names)]
    builder = DiagramBuilder()
    plant, sg = AddMultibodyPlantSceneGraph(builder, time_step=0.0)
    parser = Parser(plant)
    (inst,) = parser.AddModelsFromString(_urdf_text(robot, locked), "urdf")
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("panda_link0", inst))
    friction = CoulombFriction(0.5, 0.5)
    gids = []
    for k, go in enumerate(robot.collision_model.geometryObjects):
        j = int(go.parentJoint)
        body = plant.world_body() if j == 0 else plant.GetJointByName(pm.names[j], inst).child_body()
        X = RigidTransform(np.array(go.placement.homogeneous))
        g = go.geometry
        if isinstance(g, coal.BVHModelBase):
            shape = Convex(np.array(g.vertices(), dtype=float).T, go.name)
        elif isinstance(g, coal.Box):
            shape = Box(*(2.0 * np.array(g.halfSide)))
        elif isinstance(g, coal.Sphere):
            shape = Sphere(float(g.radius))
        elif isinstance(g, coal.Cylinder):
            shape = Cylinder(float(g.radius), 2.0 * float(g.halfLength))
        else:  # pragma: no cover
            raise TypeError(f"{go.name}: geometry {type(g).__name__} not mapped to Drake")
        gids.append(plant.RegisterCollisionGeometry(body, X, shape, f"g{k}_{go.name}", friction))
    oids = []
    for j, ob in enumerate(problem.obstacles):
        if isinstance(ob, PBox):
            shape, M = Box(*np.asarray(ob.size, float)), ob.placement
        elif isinstance(ob, PCylinder):
            shape, M = Cylinder(float(ob.radius), float(ob.length)), ob.placement
        elif isinstance(ob, PSphere):
            M = np.eye(4)
            M[:3, 3] = np.asarray(ob.center, float)
            shape = Sphere(float(ob.radius))
        else:  # pragma: no cover
            raise TypeError(f"obstacle {j}: {type(ob).__name__} not mapped to Drake")
        oids.append(plant.RegisterCollisionGeometry(plant.world_body(), RigidTransform(np.asarray(M)),
                                                    shape, f"obstacle{j}", friction))
    plant.Finalize()
    # robot-robot pairs planner does not check are excluded
    enabled = {tuple(sorted(p)) for p in robot.self_collision_pairs} if problem.space.self_collision else set()
    cfm = sg.collision_filter_manager()
    N = len(gids)
    for a in range(N):
        for b in range(a + 1, N):
            if (a, b) not in enabled:
                cfm.Apply(CollisionFilterDeclaration().ExcludeBetween(GeometrySet(gids[a]),
                                                                      GeometrySet(gids[b])))
    diagram = builder.Build()
    return diagram, plant, sg, gids, oids


@dataclass
class DrakeResult:
    success: bool
    T: float
    time_build: float = 0.0
    time_solve: float = 0.0
    solver: str = ""
    message: str = ""
    traj: object = None
    num_pairs: int = 0
    notes: dict = field(default_factory=dict)

    @property
    def time_total(self) -> float:
        return self.time_build + self.time_solve

    def sample(self, rate: float = 1000.0) -> dict:
        n = int(np.floor(self.T * rate + 1e-9)) + 1
        t = np.arange(n) / rate
        tr = self.traj
        t = np.clip(t, tr.start_time(), tr.end_time())
        out = {"t": np.arange(n) / rate, "q": tr.vector_values(t).T}
        for k, key in ((1, "v"), (2, "dv"), (3, "jerk")):
            out[key] = tr.MakeDerivative(k).vector_values(t).T
        return out


def solve_kto(problem, q_start=None, q_goal=None, T=None, num_control_points: int = 12,
              collision_samples: int = 25, margin: float = 0.01, influence_offset: float = 0.05,
              cost: str = "energy", end_clearance: float | None = None) -> DrakeResult:
    from pydrake.multibody.inverse_kinematics import MinimumDistanceLowerBoundConstraint
    from pydrake.planning import KinematicTrajectoryOptimization
    from pydrake.solvers import Solve
    from pydrake.trajectories import BsplineTrajectory

    robot = problem.space.robot
    q0 = np.array(problem.waypoints[0] if q_start is None else q_start, dtype=float)
    q1 = np.array(problem.waypoints[-1] if q_goal is None else q_goal, dtype=float)
    T = float(problem.times[-1] - problem.times[0]) if T is None else float(T)
    t0 = time.perf_counter()
    diagram, plant, sg, gids, oids = build_plant(problem)
    nq = plant.num_positions()
    if nq != robot.nq:  # pragma: no cover
        raise RuntimeError(f"Drake plant has nq = {nq}, planner's robot {robot.nq}")
    ctx = diagram.CreateDefaultContext()
    pctx = plant.GetMyContextFromRoot(ctx)
    npairs = len(sg.model_inspector().GetCollisionCandidates())
    if end_clearance is None:
        end_clearance = np.inf
    bound = float(margin) if end_clearance > 2 * margin else 0.5 * float(end_clearance)

    trajopt = KinematicTrajectoryOptimization(nq, int(num_control_points), 4, T)
    prog = trajopt.get_mutable_prog()
    trajopt.AddDurationConstraint(T, T)
    trajopt.AddPositionBounds(np.asarray(robot.lower, float), np.asarray(robot.upper, float))
    vmax = np.asarray(robot.model.velocityLimit, float)
    trajopt.AddVelocityBounds(-vmax, vmax)
    trajopt.AddPathPositionConstraint(q0, q0, 0.0)
    trajopt.AddPathPositionConstraint(q1, q1, 1.0)
    z = np.zeros(nq)
    trajopt.AddPathVelocityConstraint(z, z, 0.0)
    trajopt.AddPathVelocityConstraint(z, z, 1.0)
    trajopt.AddPathLengthCost(1.0)
    if cost == "energy":
        trajopt.AddPathEnergyCost(1.0)
    elif cost == "accel":
        C = trajopt.control_points()  # (nq, N) decision variables
        for i in range(1, C.shape[1] - 1):
            d2 = C[:, i + 1] - 2 * C[:, i] + C[:, i - 1]
            prog.AddQuadraticCost(float(C.shape[1]) * d2.dot(d2))
    else:
        raise ValueError(f"cost: 'energy' or 'accel', got {cost!r}")
    con = MinimumDistanceLowerBoundConstraint(plant, bound, pctx, None, influence_offset)
    for s in np.linspace(0.0, 1.0, int(collision_samples)):
        trajopt.AddPathPositionConstraint(con, float(s))
    cps = np.linspace(q0, q1, int(num_control_points)).T
    trajopt.SetInitialGuess(BsplineTrajectory(trajopt.basis(), [cps[:, [i]] for i in range(cps.shape[1])]))
    t1 = time.perf_counter()
    result = Solve(prog)
    t2 = time.perf_counter()
    res = DrakeResult(bool(result.is_success()), T, t1 - t0, t2 - t1,
                      result.get_solver_id().name(), str(result.get_solution_result()),
                      num_pairs=npairs)
    res.traj = trajopt.ReconstructTrajectory(result)
    res.notes = {"bound": bound, "num_control_points": int(num_control_points),
                 "collision_samples": int(collision_samples), "cost": cost}
    return res
