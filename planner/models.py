"""Robot models: example-robot-data URDFs through Pinocchio, and the project's own."""

from __future__ import annotations

import importlib.metadata
from pathlib import Path

import pinocchio as pin

from .errors import ProblemError


def example_robot_data_share() -> Path:
    """The ``share`` folder of the example-robot-data wheel (holds ``example-robot-data/robots``)."""
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:  # pragma: no cover
        raise ProblemError("example-robot-data is not installed") from None
    for f in dist.files or []:
        parts = Path(f).parts
        if "example-robot-data" in parts and "robots" in parts and parts[0] == "cmeel.prefix":
            share = Path(dist.locate_file(Path(*parts[: parts.index("example-robot-data")])))
            return share
    raise ProblemError("example-robot-data: robots folder not found in the installed wheel")


def example_robot_urdf_path(package: str, urdf: str) -> Path:
    """Path of ``robots/<package>/robots/<urdf>`` in example-robot-data."""
    path = example_robot_data_share() / "example-robot-data" / "robots" / package / "robots" / urdf
    if not path.exists():
        raise ProblemError(f"example-robot-data: {path} does not exist")
    return path


def load_example_robot_urdf(package: str, urdf: str) -> pin.Model:
    """A free-flyer Pinocchio model of an example-robot-data URDF."""
    path = example_robot_urdf_path(package, urdf)
    return pin.buildModelFromUrdf(str(path), pin.JointModelFreeFlyer())


def load_urdf_inertia(path) -> pin.Inertia:
    """The spatial inertia of a single-body URDF (a free flyer), in the body frame."""
    path = Path(path)
    if not path.exists():
        raise ProblemError(f"urdf: file not found: {path}")
    model = pin.buildModelFromUrdf(str(path), pin.JointModelFreeFlyer())
    if model.njoints < 2:
        raise ProblemError(f"urdf: {path} has no body")
    return model.inertias[1].copy()
