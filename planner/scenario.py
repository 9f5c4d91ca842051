"""Scenario files: a planning problem and its solver options in TOML.

``load_scenario(path)`` reads a TOML file (stdlib ``tomllib``) and returns a
:class:`Scenario` (``.problem``, ``.solver`` options for :func:`planner.solve`, ``.fast_dt``
the knot spacing of a quick check, ``.view`` options for :func:`planner.viz.animate.animate`;
``.settings(fast=...)`` the keywords of :func:`planner.solve` from the ``[solver]`` table,
the one place the demos, ``planner demo|solve|batch`` and their ``--fast`` read them). Any malformed entry raises
:class:`ScenarioError` (a :class:`planner.ProblemError`) naming the file, the key and what
was expected, e.g. ``models/x.toml: [[obstacles]][1].radius: expected a positive number,
got -1`` (array-of-table indices count from 0).

Format (lengths in m, angles in rad, times in s)::

    name = "se3_two_spheres"            # optional, default: the file's stem
    description = "..."                 # optional

    [space]
    type = "SE3"                        # "SE3" | "SO3" | "SE2" | "Unicycle" | "Euclidean"
    # SE3 inertia, at most one of (default: the paper's J = M = I):
    #   urdf = "rigid_body.urdf"        # single-body URDF, relative to this file, or
    #   urdf = "example-robot-data:hector_description/quadrotor_base.urdf"
    #   mass = 1.0, com = [0, 0, 0], rotational_inertia = [[...], [...], [...]]
    #                                   # (3x3 about the CoM, or [Ixx, Iyy, Izz])
    # SO3:  inertia = [[...], [...], [...]]   or   inertia = [J1, J2, J3]
    # SE2, Unicycle: mass = 1.0, inertia = 1.0 (about the vertical axis), or urdf = ...
    #                (mass and Izz of the URDF's body)
    # Euclidean: dim = 3

    [problem]
    sigma = 0.5                         # σ >= 0 [1/s²]
    v0 = { linear = [0, 0, 2], angular = [0, 0, 0] }   # body velocity at the start
    vT = { linear = [5, -4, -2], angular = [-1, -1, 4] }

    [[waypoints]]                       # one table per waypoint, in time order
    t = 0.0
    position = [-1, 1, 0]               # SE3, SE2 (x, y), Euclidean
    rotation = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]   # SE3, SO3: one of rotation,
    # rpy = [roll, pitch, yaw]          #   rpy (R = Rz(yaw) Ry(pitch) Rx(roll)),
    # axis_angle = { axis = [0, 1, 0], angle = -0.52 }   # or a rotation vector:
    # rotation_vector = [0, -0.52, 0]   #   (default: identity)
    # theta = 0.0                       # SE2/Unicycle heading (default 0)

    [[obstacles]]
    type = "sphere"                     # "sphere" (a disk on SE2) or "forbidden_orientation"
    center = [0, 0, 0]
    radius = 1.0
    tau = 1.7
    # velocity = [0, 2.5, 0]            # optional: a moving sphere, constant world velocity
    #                                   #   [m/s]; its centre at time t is center +
    #                                   #   velocity (t - t of the first waypoint)
    # forbidden_orientation: a rotation as for waypoints, tau, radius (cone, default 0)

    [solver]                            # all optional
    method = "direct"                   # "direct" | "shooting" | "paper"
    dt = 0.01                           # knot spacing [s] (default 0.01)
    fast_dt = 0.05                      # knot spacing of a quick check (--fast of the demos
                                        #   and of planner demo|solve|batch) [s]; not passed
                                        #   to the method (default: max(dt, 0.05))
    tol = 1e-8
    max_iter = 200                      # iterations of the final level (default 200)
    optimize_times = false              # true: choose the interior waypoint times that
                                        #   minimise J (first and last kept; the t of the
                                        #   interior [[waypoints]] are the initial guess)
    # min_duration = 0.1                # with optimize_times: shortest segment [s]
    # any other key is passed to the method as a keyword (e.g. windings = [0, 1])

    [view]                              # optional, for the animation
    body = "auto"                       # "auto" | "box" | "hector" | "wheel" | "x.urdf"

Robots (a :class:`planner.JointSpace`; points are joint configurations q in Pinocchio's
layout, velocities Pinocchio's v; see models/ur5_table.toml, models/panda_*.toml)::

    [space]
    type = "Robot"
    robot = "panda"                     # an example-robot-data name (planner.Robot.from_example;
                                        #   loaded once per process: scenario.example_robot)
    # or: urdf = "arm.urdf"             #   relative to this file, or "example-robot-data:<path>"
    #     srdf = "arm.srdf"             #   optional: reference states, self-collision pairs
    #     package_dirs = ["meshes"]     #   where package:// URIs resolve
    #     root_joint = "fixed"          #   "fixed" | "freeflyer" | "planar"
    locked_joints = ["panda_finger_joint1", "panda_finger_joint2"]   # default: the example's
    metric = "kinetic"                  # "kinetic" (M(q)) | "identity"
    self_collision = true               # keep the SRDF-enabled self pairs apart (default)

    [problem]
    v0 = [0, 0, 0, 0, 0, 0, 0]          # nv numbers (omitted: zero)

    [[waypoints]]
    t = 0.0
    q = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]   # nq numbers, within the limits

    [[queries]]                         # optional: alternative final waypoints, kept as
    q = [...]                           #   Scenario.queries (Scenario.query_problem(i));
    frame_pose = [x, y, z, qx, qy, qz, qw]   # optional, informative (Scenario.query_poses)

    [[obstacles]]
    type = "box"                        # "box" | "cylinder" | "sphere" (center, radius)
    position = [0.7, 0.0, -0.02]        # the shape's centre [m]
    quaternion = [0, 0, 0, 1]           # [x, y, z, w], or rotation / rpy / axis_angle /
    size = [0.8, 1.2, 0.04]             #   rotation_vector as for waypoints (default: identity)
    tau = 1e-3                          # box: full edge lengths; cylinder: radius, length
                                        #   (along the pose's z axis)

Velocities: SE(3) twists are written as tables ``{ linear = [...], angular = [...] }``
(or a 6-list in Pinocchio's (linear, angular) order). The paper writes twists as
(a, b) = (angular, linear): its (a, b) is ``{ linear = b, angular = a }`` here. SO(3):
body angular velocity ω (3-list); SE(2)/Unicycle: body twist (vx, vy, ω); Euclidean: n-list.
Omitted ``v0``/``vT`` are zero.
"""

from __future__ import annotations

import functools
import math
import pathlib
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import ProblemError

SOLVER_KEYS = ("method", "dt", "fast_dt", "tol", "max_iter", "optimize_times", "min_duration")
#: ``[solver]`` defaults: the method, the knot spacing [s], and the least knot spacing of
#: ``--fast`` when the file gives no ``fast_dt`` [s]
DEFAULT_METHOD, DEFAULT_DT, DEFAULT_FAST_DT = "direct", 0.01, 0.05


class ScenarioError(ProblemError):
    """A malformed scenario file: the message names the file, the key and the expectation."""


@dataclass
class Scenario:
    """A loaded scenario: name, description, the Problem, solver and view options."""

    name: str
    description: str
    problem: Any
    #: the ``[solver]`` table as keywords of :func:`planner.solve` (without ``fast_dt``)
    solver: dict = field(default_factory=dict)
    view: dict = field(default_factory=dict)
    path: pathlib.Path | None = None
    #: ``[solver].fast_dt``: the knot spacing of a quick check [s] (None: max(dt, 0.05))
    fast_dt: float | None = None
    #: ``[[queries]]``: alternative final waypoints (robots: joint configurations (nq,))
    queries: list = field(default_factory=list)
    #: the ``frame_pose`` of each query ([x, y, z, qx, qy, qz, qw]) or None, informative
    query_poses: list = field(default_factory=list)

    def query_problem(self, i: int):
        """``problem`` with its final waypoint replaced by ``queries[i]`` (same times,
        velocities, σ and obstacles)."""
        from .problem import Problem

        p = self.problem
        wps = list(p.space.to_user_points(p.waypoints))
        wps[-1] = self.queries[i]
        try:
            return Problem(p.space, p.times, wps, p.space.to_user_velocity(p.v0),
                           p.space.to_user_velocity(p.vT), sigma=p.sigma, obstacles=p.obstacles)
        except ProblemError as exc:
            raise ScenarioError(f"{self.path}: [[queries]][{i}]: {exc}") from None

    def settings(self, fast: bool = False, **overrides) -> dict:
        """The keywords of :func:`planner.solve` for this scenario: the ``[solver]`` table
        with ``method`` and ``dt`` always given (defaults "direct", 0.01 s), ``dt`` the
        ``fast_dt`` when ``fast``, then the ``overrides`` that are not None (so
        ``dt=args.dt`` keeps the file's when no --dt was given). ``min_duration`` is
        dropped unless ``optimize_times`` is on."""
        opts = {"method": DEFAULT_METHOD, "dt": DEFAULT_DT, **self.solver}
        if fast:
            opts["dt"] = self.fast_dt if self.fast_dt is not None else max(opts["dt"], DEFAULT_FAST_DT)
        opts.update({k: v for k, v in overrides.items() if v is not None})
        if not opts.get("optimize_times"):  # e.g. optimize_times=False on a file that sets it
            opts.pop("min_duration", None)
        return opts

    def solve(self, fast: bool = False, **overrides):
        """``planner.solve(self.problem, **self.settings(fast, **overrides))``."""
        from .solve import solve

        return solve(self.problem, **self.settings(fast, **overrides))


def models_dir() -> pathlib.Path:
    """The folder of the bundled scenario files (``models/`` of the source tree, or
    ``<prefix>/share/planner/models`` of an installed wheel)."""
    import sys

    for cand in (pathlib.Path(__file__).resolve().parents[1] / "models",
                 pathlib.Path(sys.prefix) / "share" / "planner" / "models"):
        if cand.is_dir() and any(cand.glob("*.toml")):
            return cand
    return pathlib.Path(__file__).resolve().parents[1] / "models"


def bundled_scenarios() -> dict[str, pathlib.Path]:
    """name -> path of every bundled scenario file."""
    d = models_dir()
    return {p.stem: p for p in sorted(d.glob("*.toml"))} if d.is_dir() else {}


def bundled(name: str) -> Scenario:
    """The bundled scenario ``models/<name>.toml``, loaded (e.g. ``bundled("se3_two_spheres")``,
    the paper's SE(3) example; ``.problem`` is its :class:`planner.Problem`).

    Raises:
        ScenarioError: no bundled scenario of that name (the message lists them).
    """
    b = bundled_scenarios()
    if name not in b:
        raise ScenarioError(f"bundled scenario {name!r} not found; bundled scenarios: "
                            f"{', '.join(b) or 'none'}")
    return load_scenario(b[name])


def resolve_scenario(name_or_path: str | pathlib.Path) -> pathlib.Path:
    """A path as given if it exists, else the bundled scenario of that name."""
    p = pathlib.Path(name_or_path)
    if p.exists():
        return p
    b = bundled_scenarios()
    if str(name_or_path) in b:
        return b[str(name_or_path)]
    if p.suffix == "" and p.stem in b:
        return b[p.stem]
    raise ScenarioError(f"{name_or_path}: no such file (bundled scenarios: {', '.join(b) or 'none'})")


# ---------------------------------------------------------------------- readers
class _Reader:
    def __init__(self, path: pathlib.Path):
        self.path = path

    def fail(self, key: str, expected: str, got: Any = None, has_got: bool = True):
        msg = f"{self.path}: {key}: {expected}"
        if has_got:
            msg += f", got {got!r}"
        raise ScenarioError(msg)

    def table(self, d: dict, key: str, name: str, required: bool = False) -> dict:
        if key not in d:
            if required:
                self.fail(name, "missing (expected a table)", has_got=False)
            return {}
        v = d[key]
        if not isinstance(v, dict):
            self.fail(name, "expected a table", v)
        return v

    def number(self, d: dict, key: str, name: str, default=None, positive=False,
               nonneg=False) -> float:
        if key not in d:
            if default is None:
                self.fail(name, "missing (expected a number)", has_got=False)
            return default
        v = d[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            self.fail(name, "expected a finite number", v)
        if positive and v <= 0:
            self.fail(name, "expected a positive number", v)
        if nonneg and v < 0:
            self.fail(name, "expected a number >= 0", v)
        return float(v)

    def vector(self, v: Any, name: str, n: int | None = None) -> np.ndarray:
        ok = isinstance(v, list) and all(
            isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c) for c in v)
        if not ok or (n is not None and len(v) != n):
            self.fail(name, f"expected a list of {n if n is not None else 'some'} numbers", v)
        return np.array(v, dtype=float)

    def matrix3(self, v: Any, name: str) -> np.ndarray:
        if not (isinstance(v, list) and len(v) == 3 and all(isinstance(r, list) for r in v)):
            self.fail(name, "expected a 3x3 matrix (a list of 3 rows of 3 numbers)", v)
        return np.array([self.vector(r, f"{name}[{i}]", 3) for i, r in enumerate(v)])

    def rotation(self, d: dict, name: str, required: bool = False) -> np.ndarray:
        from .groups import check_rotation, so3_exp

        keys = [k for k in ("rotation", "rpy", "axis_angle", "rotation_vector") if k in d]
        if len(keys) > 1:
            self.fail(name, f"give one of rotation, rpy, axis_angle, rotation_vector, not {keys}",
                      has_got=False)
        if not keys:
            if required:
                self.fail(name, "missing a rotation (rotation, rpy, axis_angle or rotation_vector)",
                          has_got=False)
            return np.eye(3)
        k = keys[0]
        key = f"{name}.{k}"
        if k == "rotation":
            R = self.matrix3(d[k], key)
        elif k == "rpy":
            r, p, y = self.vector(d[k], key, 3)
            R = so3_exp(np.array([0, 0, y])) @ so3_exp(np.array([0, p, 0])) @ so3_exp(np.array([r, 0, 0]))
        elif k == "rotation_vector":
            R = so3_exp(self.vector(d[k], key, 3))
        else:
            aa = d[k]
            if not isinstance(aa, dict) or set(aa) != {"axis", "angle"}:
                self.fail(key, "expected a table { axis = [x, y, z], angle = radians }", aa)
            axis = self.vector(aa["axis"], key + ".axis", 3)
            nrm = float(np.linalg.norm(axis))
            if nrm == 0:
                self.fail(key + ".axis", "expected a non-zero axis", aa["axis"])
            angle = self.number(aa, "angle", key + ".angle")
            R = so3_exp(axis / nrm * angle)
        try:
            return check_rotation(R, key)
        except ProblemError as exc:
            raise ScenarioError(f"{self.path}: {exc}") from None

    def choice(self, d: dict, key: str, name: str, options, default=None) -> str:
        v = d.get(key, default)
        if v is None:
            self.fail(name, f"missing (expected one of {', '.join(options)})", has_got=False)
        if v not in options:
            self.fail(name, f"expected one of {', '.join(map(repr, options))}", v)
        return v

    def unknown(self, d: dict, allowed, name: str) -> None:
        extra = [k for k in d if k not in allowed]
        if extra:
            where = f"{name}." if name else ""
            self.fail(f"{where}{extra[0]}", f"unknown key (allowed: {', '.join(allowed)})",
                      has_got=False)


def _space(r: _Reader, d: dict):
    """The ``[space]`` table: (the space, its :class:`_Kind`)."""
    sp = r.table(d, "space", "[space]", required=True)
    kind = KINDS[r.choice(sp, "type", "[space].type", tuple(KINDS))]
    return kind.space(r, sp), kind


def _se3_space(r: _Reader, sp: dict):
    import pinocchio as pin

    import planner

    r.unknown(sp, ("type", "urdf", "mass", "com", "rotational_inertia"), "[space]")
    if "urdf" in sp:
        if any(k in sp for k in ("mass", "com", "rotational_inertia")):
            r.fail("[space]", "give either urdf or mass/com/rotational_inertia, not both",
                   has_got=False)
        return planner.SE3(_urdf_inertia(r, sp["urdf"], "[space].urdf"))
    if not any(k in sp for k in ("mass", "com", "rotational_inertia")):
        return planner.SE3()
    m = r.number(sp, "mass", "[space].mass", default=1.0, positive=True)
    c = r.vector(sp.get("com", [0, 0, 0]), "[space].com", 3)
    I = sp.get("rotational_inertia", [1.0, 1.0, 1.0])
    if isinstance(I, list) and I and all(isinstance(x, (int, float)) for x in I):
        I = np.diag(r.vector(I, "[space].rotational_inertia", 3))
    else:
        I = r.matrix3(I, "[space].rotational_inertia")
    return _wrap(r, lambda: planner.SE3(pin.Inertia(m, c, I)))


def _so3_space(r: _Reader, sp: dict):
    import planner

    r.unknown(sp, ("type", "inertia"), "[space]")
    if "inertia" not in sp:
        return planner.SO3()
    J = sp["inertia"]
    if isinstance(J, list) and J and all(isinstance(x, (int, float)) for x in J):
        J = np.diag(r.vector(J, "[space].inertia", 3))
    else:
        J = r.matrix3(J, "[space].inertia")
    return _wrap(r, lambda: planner.SO3(J))


def _planar_mass(r: _Reader, sp: dict) -> tuple[float, float]:
    """(mass [kg], inertia about the vertical axis [kg m²]) of an SE2/Unicycle table."""
    r.unknown(sp, ("type", "mass", "inertia", "urdf"), "[space]")
    if "urdf" in sp:
        I6 = _urdf_inertia(r, sp["urdf"], "[space].urdf")
        return float(I6.mass), float(I6.inertia[2, 2])
    return (r.number(sp, "mass", "[space].mass", default=1.0, positive=True),
            r.number(sp, "inertia", "[space].inertia", default=1.0, positive=True))


def _se2_space(r: _Reader, sp: dict):
    import planner

    return planner.SE2(*_planar_mass(r, sp))


def _unicycle_space(r: _Reader, sp: dict):
    import planner

    m, J = _planar_mass(r, sp)
    return _wrap(r, lambda: planner.Unicycle(m, J))


def _euclidean_space(r: _Reader, sp: dict):
    import planner

    r.unknown(sp, ("type", "dim"), "[space]")
    n = sp.get("dim", 3)
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        r.fail("[space].dim", "expected a positive integer", n)
    return planner.Euclidean(n)


def _wrap(r: _Reader, make):
    try:
        return make()
    except ProblemError as exc:
        raise ScenarioError(f"{r.path}: {exc}") from None


def _urdf_inertia(r: _Reader, spec: Any, name: str):
    from .models import example_robot_urdf_path, load_urdf_inertia

    if not isinstance(spec, str) or not spec:
        r.fail(name, "expected a URDF path or 'example-robot-data:<package>/<file>.urdf'", spec)
    if spec.startswith("example-robot-data:"):
        rel = spec.split(":", 1)[1]
        parts = rel.split("/")
        if len(parts) != 2:
            r.fail(name, "expected 'example-robot-data:<package>/<file>.urdf'", spec)
        try:
            path = example_robot_urdf_path(parts[0], parts[1])
        except ProblemError as exc:
            raise ScenarioError(f"{r.path}: {name}: {exc}") from None
    else:
        path = pathlib.Path(spec)
        if not path.is_absolute():
            path = r.path.parent / path
        if not path.is_file():
            r.fail(name, f"URDF file not found ({path})", spec)
    try:
        return load_urdf_inertia(path)
    except ProblemError as exc:
        raise ScenarioError(f"{r.path}: {name}: {exc}") from None
    except Exception as exc:  # URDF parser errors
        raise ScenarioError(f"{r.path}: {name}: cannot read the URDF {path}: {exc}") from None


def _twist(r: _Reader, space, v: Any, name: str) -> np.ndarray:
    """An SE(3) body twist: a table { linear, angular } or a 6-list (linear, angular)."""
    if isinstance(v, dict):
        r.unknown(v, ("linear", "angular"), name)
        lin = r.vector(v.get("linear", [0, 0, 0]), f"{name}.linear", 3)
        ang = r.vector(v.get("angular", [0, 0, 0]), f"{name}.angular", 3)
        return np.concatenate([lin, ang])
    return r.vector(v, name + " (linear, angular)", 6)


def _tangent(r: _Reader, space, v: Any, name: str) -> np.ndarray:
    """A velocity as a list of ``space.dim`` numbers."""
    return r.vector(v, name, space.dim)


def _waypoint(r: _Reader, kind: _Kind, space, w: Any, name: str):
    """(t, point) of a ``[[waypoints]]`` table."""
    if not isinstance(w, dict):
        r.fail(name, "expected a table", w)
    t = r.number(w, "t", f"{name}.t")
    return t, kind.point(r, space, w, name, ("t",))


def _se3_point(r: _Reader, space, w: dict, name: str, extra: tuple):
    import pinocchio as pin

    r.unknown(w, extra + ("position", "rotation", "rpy", "axis_angle", "rotation_vector"), name)
    p = r.vector(w.get("position", [0, 0, 0]), f"{name}.position", 3)
    return pin.SE3(r.rotation(w, name), p)


def _so3_point(r: _Reader, space, w: dict, name: str, extra: tuple):
    r.unknown(w, extra + ("rotation", "rpy", "axis_angle", "rotation_vector"), name)
    return r.rotation(w, name, required=True)


def _planar_point(r: _Reader, space, w: dict, name: str, extra: tuple):
    r.unknown(w, extra + ("position", "theta"), name)
    if "position" not in w:
        r.fail(f"{name}.position", "missing (expected [x, y])", has_got=False)
    p = r.vector(w["position"], f"{name}.position", 2)
    th = r.number(w, "theta", f"{name}.theta", default=0.0)
    return np.array([p[0], p[1], th])


def _euclidean_point(r: _Reader, space, w: dict, name: str, extra: tuple):
    r.unknown(w, extra + ("position",), name)
    if "position" not in w:
        r.fail(f"{name}.position", f"missing (expected a list of {space.dim} numbers)", has_got=False)
    return r.vector(w["position"], f"{name}.position", space.dim)


def _obstacle(r: _Reader, space, o: Any, name: str):
    from .obstacles import ForbiddenOrientation, Sphere

    if not isinstance(o, dict):
        r.fail(name, "expected a table", o)
    kind = r.choice(o, "type", f"{name}.type",
                    ("sphere", "disk", "forbidden_orientation") + tuple(OBSTACLE_READERS),
                    default="sphere")
    tau = r.number(o, "tau", f"{name}.tau", positive=True)
    if kind in OBSTACLE_READERS:
        return OBSTACLE_READERS[kind](r, o, name, tau)
    if kind in ("sphere", "disk"):
        r.unknown(o, ("type", "center", "radius", "tau", "velocity"), name)
        if "center" not in o:
            r.fail(f"{name}.center", "missing (expected a list of numbers)", has_got=False)
        n = space.position_dim or None
        c = r.vector(o["center"], f"{name}.center", n)
        rad = r.number(o, "radius", f"{name}.radius", positive=True)
        vel = None
        if "velocity" in o:
            vel = r.vector(o["velocity"], f"{name}.velocity", c.size)
        try:
            return Sphere(c, rad, tau, velocity=vel)
        except ProblemError as exc:
            raise ScenarioError(f"{r.path}: {name}: {exc}") from None
    r.unknown(o, ("type", "rotation", "rpy", "axis_angle", "rotation_vector", "radius", "tau"), name)
    Q = r.rotation(o, name, required=True)
    rad = r.number(o, "radius", f"{name}.radius", default=0.0, nonneg=True)
    if rad >= math.pi:
        r.fail(f"{name}.radius", "expected 0 <= radius < pi [rad]", o["radius"])
    return _wrap(r, lambda: ForbiddenOrientation(Q, tau, rad))


# ---------------------------------------------------------------------- robots
ROBOT_KEYS = ("type", "robot", "urdf", "srdf", "package_dirs", "root_joint", "metric",
              "locked_joints", "self_collision")
ROOT_JOINTS = ("fixed", "freeflyer", "planar")
POSE_KEYS = ("position", "quaternion", "rotation", "rpy", "axis_angle", "rotation_vector")


def _file(r: _Reader, spec: Any, name: str, directory: bool = False) -> pathlib.Path:
    """A path relative to the scenario file, or ``example-robot-data:<path>`` inside
    example-robot-data's ``robots`` folder."""
    what = "folder" if directory else "file"
    if not isinstance(spec, str) or not spec:
        r.fail(name, f"expected a {what} path (relative to this file) or 'example-robot-data:<path>'", spec)
    if spec.startswith("example-robot-data:"):
        from .robots import example_robot_data_dir

        try:
            path = example_robot_data_dir() / spec.split(":", 1)[1]
        except ProblemError as exc:
            raise ScenarioError(f"{r.path}: {name}: {exc}") from None
    else:
        path = pathlib.Path(spec).expanduser()
        if not path.is_absolute():
            path = r.path.parent / path
    if not (path.is_dir() if directory else path.is_file()):
        r.fail(name, f"no such {what} ({path})", spec)
    return path


def _robot_error(r: _Reader, exc: ProblemError) -> ScenarioError:
    """A Robot's ProblemError ("locked_joints: unknown joint ...") named as its [space] key."""
    msg = str(exc)
    key = msg.split(":", 1)[0]
    if key in ROBOT_KEYS or key == "robot":
        msg = f"[space].{msg}"
    return ScenarioError(f"{r.path}: {msg}")


@functools.lru_cache(maxsize=8)
def example_robot(name: str, locked_joints: tuple[str, ...] | None = None):
    """``planner.Robot.from_example(name, locked_joints)``, loaded once per process: the
    scenarios of one example robot share it (loading the Panda's meshes takes seconds)."""
    from .robots import Robot

    return Robot.from_example(name, locked_joints=locked_joints)


def _robot_space(r: _Reader, sp: dict):
    """``[space] type = "Robot"``: a :class:`planner.JointSpace` of an example robot or a URDF."""
    from .joint_space import JointSpace
    from .robots import Robot

    r.unknown(sp, ROBOT_KEYS, "[space]")
    given = [k for k in ("robot", "urdf") if k in sp]
    if len(given) != 1:
        r.fail("[space]", "give one of robot = \"<example name>\" or urdf = \"<path>\"" +
               (", not both" if given else ""), has_got=False)
    metric = r.choice(sp, "metric", "[space].metric", ("kinetic", "identity"), default="kinetic")
    self_collision = sp.get("self_collision", True)
    if not isinstance(self_collision, bool):
        r.fail("[space].self_collision", "expected true or false", self_collision)
    locked = sp.get("locked_joints")
    if locked is not None and not (isinstance(locked, list) and all(isinstance(j, str) for j in locked)):
        r.fail("[space].locked_joints", "expected a list of joint names", locked)
    if "robot" in sp:
        for k in ("srdf", "package_dirs", "root_joint"):
            if k in sp:
                r.fail(f"[space].{k}", "only with urdf = ... (an example robot brings its own)",
                       has_got=False)
        name = sp["robot"]
        if not isinstance(name, str):
            r.fail("[space].robot", "expected an example-robot-data name such as \"panda\"", name)

        def make():
            return example_robot(name, None if locked is None else tuple(locked))
    else:
        urdf = _file(r, sp["urdf"], "[space].urdf")
        srdf = _file(r, sp["srdf"], "[space].srdf") if "srdf" in sp else None
        dirs = sp.get("package_dirs", [])
        if not isinstance(dirs, list):
            r.fail("[space].package_dirs", "expected a list of folders", dirs)
        dirs = [_file(r, d, f"[space].package_dirs[{i}]", directory=True) for i, d in enumerate(dirs)]
        root = r.choice(sp, "root_joint", "[space].root_joint", ROOT_JOINTS, default="fixed")

        def make():
            return Robot.from_urdf(urdf, package_dirs=dirs, srdf=srdf, locked_joints=locked or (),
                                   root_joint=None if root == "fixed" else root)
    try:
        robot = make()
    except ProblemError as exc:
        raise _robot_error(r, exc) from None
    return _wrap(r, lambda: JointSpace(robot, metric=metric, self_collision=self_collision))


def _joint_point(r: _Reader, space, w: dict, name: str, extra: tuple) -> np.ndarray:
    """A joint configuration ``q = [...]`` (Pinocchio layout, nq numbers) within the limits."""
    r.unknown(w, extra + ("q",), name)
    if "q" not in w:
        r.fail(f"{name}.q", f"missing (expected a configuration: a list of {space.nq} numbers)",
               has_got=False)
    q = r.vector(w["q"], f"{name}.q", space.nq)
    try:
        return space.robot.check_configuration(q, f"{name}.q")
    except ProblemError as exc:
        raise ScenarioError(f"{r.path}: {exc}") from None


def _queries(r: _Reader, kind: _Kind, space, raw: Any) -> tuple[list, list]:
    """``[[queries]]``: alternative final waypoints (``q``, optional ``frame_pose``)."""
    if not isinstance(raw, list):
        r.fail("[[queries]]", "expected an array of tables", raw)
    reader = kind.point
    if raw and not kind.queries:
        r.fail("[[queries]]", 'alternative final waypoints are read for [space] type = "Robot" only',
               has_got=False)
    qs, poses = [], []
    for i, d in enumerate(raw):
        name = f"[[queries]][{i}]"
        if not isinstance(d, dict):
            r.fail(name, "expected a table", d)
        qs.append(reader(r, space, d, name, ("frame_pose",)))
        poses.append(r.vector(d["frame_pose"], f"{name}.frame_pose", 7) if "frame_pose" in d else None)
    return qs, poses


def _shape_pose(r: _Reader, o: dict, name: str):
    """pin.SE3 of a shape: ``position`` and one of ``quaternion`` [x, y, z, w], rotation,
    rpy, axis_angle, rotation_vector (default: identity)."""
    import pinocchio as pin

    if "position" not in o:
        r.fail(f"{name}.position", "missing (expected [x, y, z])", has_got=False)
    p = r.vector(o["position"], f"{name}.position", 3)
    if "quaternion" not in o:
        return pin.SE3(r.rotation(o, name), p)
    others = [k for k in POSE_KEYS[2:] if k in o]
    if others:
        r.fail(name, f"give one of quaternion, rotation, rpy, axis_angle, rotation_vector, not "
                     f"{['quaternion'] + others}", has_got=False)
    x, y, z, w = r.vector(o["quaternion"], f"{name}.quaternion", 4)
    if abs(math.sqrt(x * x + y * y + z * z + w * w) - 1.0) > 1e-3:
        r.fail(f"{name}.quaternion", "expected a unit quaternion [x, y, z, w]", o["quaternion"])
    return pin.SE3(pin.Quaternion(w, x, y, z).normalized().toRotationMatrix(), p)


def _positive_vector(r: _Reader, o: dict, key: str, name: str, n: int) -> np.ndarray:
    if key not in o:
        r.fail(f"{name}.{key}", f"missing (expected {n} positive lengths [m])", has_got=False)
    v = r.vector(o[key], f"{name}.{key}", n)
    if np.any(v <= 0):
        r.fail(f"{name}.{key}", f"expected {n} positive lengths [m]", o[key])
    return v


def _box(r: _Reader, o: dict, name: str, tau: float):
    from .shapes import Box

    r.unknown(o, ("type", *POSE_KEYS, "size", "tau"), name)
    pose = _shape_pose(r, o, name)
    size = _positive_vector(r, o, "size", name, 3)
    return _wrap(r, lambda: Box(pose, size, tau))


def _cylinder(r: _Reader, o: dict, name: str, tau: float):
    from .shapes import Cylinder

    r.unknown(o, ("type", *POSE_KEYS, "radius", "length", "tau"), name)
    pose = _shape_pose(r, o, name)
    rad = r.number(o, "radius", f"{name}.radius", positive=True)
    length = r.number(o, "length", f"{name}.length", positive=True)
    return _wrap(r, lambda: Cylinder(pose, rad, length, tau))


@dataclass(frozen=True)
class _Kind:
    """How the tables of one ``[space] type`` read: the space, a point, a velocity."""

    space: Callable[..., Any]      # (r, [space] table) -> Space
    point: Callable[..., Any]      # (r, space, table, name, keys allowed besides) -> point
    velocity: Callable[..., np.ndarray] = _tangent   # (r, space, value, name) -> (dim,)
    queries: bool = False          # [[queries]] (alternative final waypoints) allowed


#: [space] type -> how its tables read
KINDS: dict[str, _Kind] = {
    "SE3": _Kind(_se3_space, _se3_point, _twist),
    "SO3": _Kind(_so3_space, _so3_point),
    "SE2": _Kind(_se2_space, _planar_point),
    "Unicycle": _Kind(_unicycle_space, _planar_point),
    "Euclidean": _Kind(_euclidean_space, _euclidean_point),
    "Robot": _Kind(_robot_space, _joint_point, queries=True),
}
#: the [space] types
SPACES = tuple(KINDS)
#: [[obstacles]] type -> reader(r, table, name, tau) of the world shapes (robots)
OBSTACLE_READERS = {"box": _box, "cylinder": _cylinder}


def parse_scenario(data: dict, path: str | pathlib.Path = "<scenario>") -> Scenario:
    """Build a :class:`Scenario` from already-parsed TOML data (``path`` for messages)."""
    from .problem import Problem

    path = pathlib.Path(path)
    r = _Reader(path)
    r.unknown(data, ("name", "description", "space", "problem", "waypoints", "queries", "obstacles",
                     "solver", "view"), "")
    name = data.get("name", path.stem)
    desc = data.get("description", "")
    for k, v in (("name", name), ("description", desc)):
        if not isinstance(v, str):
            r.fail(k, "expected a string", v)
    space, kind = _space(r, data)
    pr = r.table(data, "problem", "[problem]")
    r.unknown(pr, ("sigma", "v0", "vT"), "[problem]")
    sigma = r.number(pr, "sigma", "[problem].sigma", default=0.0, nonneg=True)
    zero = np.zeros(space.dim)
    v0 = kind.velocity(r, space, pr["v0"], "[problem].v0") if "v0" in pr else zero
    vT = kind.velocity(r, space, pr["vT"], "[problem].vT") if "vT" in pr else zero
    wps = data.get("waypoints")
    if not isinstance(wps, list) or len(wps) < 2:
        r.fail("[[waypoints]]", "expected at least 2 [[waypoints]] tables",
               wps if wps is not None else "nothing")
    tw = [_waypoint(r, kind, space, w, f"[[waypoints]][{i}]") for i, w in enumerate(wps)]
    times = [t for t, _ in tw]
    for i in range(1, len(times)):
        if times[i] <= times[i - 1]:
            r.fail(f"[[waypoints]][{i}].t", f"expected times in increasing order (> {times[i - 1]})",
                   times[i])
    queries, query_poses = _queries(r, kind, space, data.get("queries", []))
    obs_raw = data.get("obstacles", [])
    if not isinstance(obs_raw, list):
        r.fail("[[obstacles]]", "expected an array of tables", obs_raw)
    obstacles = [_obstacle(r, space, o, f"[[obstacles]][{j}]") for j, o in enumerate(obs_raw)]
    try:
        problem = Problem(space, times, [w for _, w in tw], v0, vT, sigma=sigma, obstacles=obstacles)
    except ProblemError as exc:
        raise ScenarioError(f"{path}: {exc}") from None
    solver = dict(r.table(data, "solver", "[solver]"))
    if "method" in solver:
        from .solve import METHODS

        r.choice(solver, "method", "[solver].method", tuple(METHODS))
    for k in ("dt", "fast_dt", "tol"):
        if k in solver:
            r.number(solver, k, f"[solver].{k}", positive=True)
    fast_dt = float(solver.pop("fast_dt")) if "fast_dt" in solver else None
    if "max_iter" in solver:
        m = solver["max_iter"]
        if isinstance(m, bool) or not isinstance(m, int) or m < 1:
            r.fail("[solver].max_iter", "expected a positive integer", m)
    _timing_options(r, solver, times)
    view = dict(r.table(data, "view", "[view]"))
    r.unknown(view, ("body", "fps"), "[view]")
    if "body" in view:
        b = view["body"]
        if not isinstance(b, str):
            r.fail("[view].body", "expected 'auto', 'box', 'hector', 'wheel' or a .urdf path", b)
        if b.endswith(".urdf") and not pathlib.Path(b).is_absolute():
            view["body"] = str(path.parent / b)
    if "fps" in view:
        r.number(view, "fps", "[view].fps", positive=True)
    return Scenario(name=name, description=desc, problem=problem, solver=solver, view=view, path=path,
                    queries=queries, query_poses=query_poses, fast_dt=fast_dt)


def _timing_options(r: _Reader, solver: dict, times: list) -> None:
    """``[solver] optimize_times`` (true/false) and ``min_duration`` (> 0 [s], only with
    optimize_times = true; room for every segment in the fixed total duration)."""
    opt = solver.get("optimize_times", False)
    if not isinstance(opt, bool):
        r.fail("[solver].optimize_times", "expected true or false", opt)
    if not opt:
        if "min_duration" in solver:
            r.fail("[solver].min_duration", "only with optimize_times = true", has_got=False)
        return
    segments = len(times) - 1
    if segments < 2:
        r.fail("[solver].optimize_times", "needs an interior waypoint to time (at least 3 "
               f"[[waypoints]]; this file has {len(times)})", has_got=False)
    if "min_duration" in solver:
        d = r.number(solver, "min_duration", "[solver].min_duration", positive=True)
        total = times[-1] - times[0]
        if d * segments >= total:
            r.fail("[solver].min_duration", f"expected less than {total:g} s / {segments} segments "
                   f"= {total / segments:g} s", solver["min_duration"])


def load_scenario(path: str | pathlib.Path) -> Scenario:
    """Read a scenario file (see the module docstring for the format).

    Raises:
        ScenarioError: unreadable file, TOML syntax error or malformed entry.
    """
    path = pathlib.Path(path)
    try:
        with path.open("rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError:
        raise ScenarioError(f"{path}: no such file") from None
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: TOML syntax error: {exc}") from None
    return parse_scenario(data, path)


__all__ = ["Scenario", "ScenarioError", "bundled", "load_scenario", "parse_scenario", "bundled_scenarios",
           "resolve_scenario", "models_dir"]
