"""A known box to take a pose from (the POSIT experiment's target), as data in
static/targets: its size, the corners the operator clicks (the seed's five), where it
stands in the world (the lab's survey) and which side cameras see it from."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from tracking.cameras import PinholeCamera
from tracking.errors import TargetError
from tracking.frames import Pose
from tracking.pose.box_corners import ViewPrior, box_corners
from tracking.pose.posit import (
    PoseResult,
    homogeneous,
    position_and_rpy,
    solve_pose,
    vehicle_in_world,
)

TARGET_DIR = Path(__file__).resolve().parents[2] / "static" / "targets"


@dataclass(frozen=True, eq=False)
class BoxTarget:
    name: str
    size_m: tuple[float, float, float]  # along the box frame's x, y, and depth (-z)
    clicked_names: tuple[str, ...]
    clicked_points_m: np.ndarray = field(repr=False)  # (5, 3) in the box frame
    corners_m: np.ndarray = field(repr=False)  # (8, 3): the whole box, box frame
    world_from_box: np.ndarray = field(repr=False)  # 4x4
    prior: ViewPrior


def load_box_target(name_or_path: str | Path = "posit_box") -> BoxTarget:
    """A target by name (static/targets/NAME.json) or path; TargetError if bad."""
    p = Path(name_or_path)
    if not p.exists():
        p = TARGET_DIR / (str(name_or_path).removesuffix(".json") + ".json")
    try:
        d = json.loads(p.read_text())
        sx, sy, sz = (float(v) for v in d["size_m"])
        names = tuple(str(n) for n, _ in d["clicked_corners"])
        clicked = np.array([pt for _, pt in d["clicked_corners"]], dtype=np.float64)
        R = np.array(d["world_from_box"]["R"], dtype=np.float64)
        t = np.array(d["world_from_box"]["t"], dtype=np.float64)
        side = d["camera_side"]
        prior = ViewPrior(tuple(side["toward_camera"]), tuple(side["up"]))
    except FileNotFoundError as exc:
        raise TargetError(f"target not found: {name_or_path}") from exc
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise TargetError(f"target {p} is not a box description: {exc}") from exc
    if clicked.shape != (len(names), 3) or len(names) < 4 or min(sx, sy, sz) <= 0:
        raise TargetError(f"target {p}: need >= 4 clicked corners and a positive size")
    if R.shape != (3, 3) or abs(np.linalg.det(R) - 1) > 1e-6 or t.shape != (3,):
        raise TargetError(f"target {p}: world_from_box must be a rotation and a translation")
    corners = box_corners((sx, sy, sz)) - [0.0, 0.0, sz]  # the box lies behind its front
    return BoxTarget(
        d.get("name", p.stem), (sx, sy, sz), names, clicked, corners, homogeneous(R, t), prior
    )


def refine_clicks(gray: np.ndarray, clicks_px: np.ndarray, window_px: int = 5) -> np.ndarray:
    """Clicked corners (N, 2 image pixels) moved to the image's corner, to sub-pixel."""
    pts = np.asarray(clicks_px, dtype=np.float32).reshape(-1, 1, 2).copy()
    crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 40, 0.01)
    cv2.cornerSubPix(gray, pts, (window_px, window_px), (-1, -1), crit)
    return pts.reshape(-1, 2).astype(np.float64)


def vehicle_pose(
    target: BoxTarget,
    object_points_m: np.ndarray,
    image_points_px: np.ndarray,
    camera: PinholeCamera,
    vehicle_from_camera: np.ndarray,
    refine_pose: bool = True,
) -> tuple[Pose, PoseResult]:
    """The seed's chain: the box's pose in the camera (POSIT, then optionally refined),
    then world <- box <- camera <- vehicle; the vehicle's Pose in the world frame.

    image_points_px: full-image pixels; camera: the pinhole's intrinsics;
    vehicle_from_camera: 4x4, OpenCV camera axes (x right, y down, z forward) in the
    vehicle frame. Raises PoseError when the points give no pose."""
    rel = np.asarray(image_points_px, np.float64) - [camera.cx, camera.cy]
    f = 0.5 * (camera.fx + camera.fy)
    est = solve_pose(object_points_m, rel, f, refine_pose=refine_pose)
    T = vehicle_in_world(target.world_from_box, homogeneous(est.R, est.t), vehicle_from_camera)
    (x, y, z), (roll, pitch, yaw) = position_and_rpy(T)
    return Pose(float(x), float(y), float(z), roll, pitch, yaw), est


# OpenCV camera axes (x right, y down, z forward) in a pinhole's frame (x forward, y left,
# z up: tracking/omnicam.PinholeCamera)
PINHOLE_FROM_CV = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def vehicle_from_cv_camera(mount: Pose) -> np.ndarray:
    """4x4: OpenCV camera axes in the vehicle frame, for a pinhole mounted at `mount`."""
    return homogeneous(mount.rotation @ PINHOLE_FROM_CV, mount.position_m)
