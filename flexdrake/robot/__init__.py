"""The flexible-arm robot: spec (``models/flexarm.yaml``), SDFormat/URDF, MultibodyPlant."""

from flexdrake.robot.model import JointInfo, Robot, add_robot, build
from flexdrake.robot.operations import Part, parts_table
from flexdrake.robot.pistons import PISTON_ORDER, bend_from_strokes, piston_strokes
from flexdrake.robot.sdformat import generate_sdf, generate_urdf
from flexdrake.robot.spec import DEFAULT_SPEC_PATH, MODELS_DIR, RobotSpec, load_spec, validate

__all__ = [
    "DEFAULT_SPEC_PATH",
    "MODELS_DIR",
    "PISTON_ORDER",
    "JointInfo",
    "Part",
    "Robot",
    "RobotSpec",
    "add_robot",
    "bend_from_strokes",
    "build",
    "generate_sdf",
    "generate_urdf",
    "load_spec",
    "parts_table",
    "piston_strokes",
    "validate",
]
