"""Pose from a known object: POSIT and coplanar POSIT, refinement, the seed's transform
chain (posit.py); a known box as data and its clicked or detected corners
(box_target.py, box_corners.py)."""

from tracking.errors import PoseError
from tracking.pose.posit import (
    AMBIGUOUS_RATIO,
    PoseResult,
    homogeneous,
    posit,
    posit_coplanar,
    position_and_rpy,
    refine,
    reprojection_rms,
    solve_pose,
    vehicle_in_world,
)

__all__ = [
    "AMBIGUOUS_RATIO",
    "PoseError",
    "PoseResult",
    "homogeneous",
    "posit",
    "posit_coplanar",
    "position_and_rpy",
    "refine",
    "reprojection_rms",
    "solve_pose",
    "vehicle_in_world",
]
