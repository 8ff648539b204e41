"""Core value types, native (`_core`): Camera, Pose, BodyOfRevolution, Detection."""
from ._core import BodyOfRevolution, Camera, Detection, Pose, axis_angles, axis_from_angles

__all__ = ["Camera", "Pose", "BodyOfRevolution", "Detection", "axis_angles", "axis_from_angles"]
