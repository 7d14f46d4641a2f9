"""A fixed camera's installation beside an arm: the camera's intrinsics and lens
distortion (from an OpenCV calibration) and where the calibration chessboard lies in the
arm's base frame. From these and one image of the board, camera_from_chessboard gives
the camera's pose (base -> camera), as the seed's Tsai step did.

The installation file (JSON):

    {"camera": {"width": 640, "height": 480,
                "K": [[fx, 0, cx], [0, fy, cy], [0, 0, 1]],
                "distortion": [k1, k2, p1, p2, k3]},
     "board": {"inner": [7, 6], "square_m": 0.045, "origin_m": [0.30, -0.16, 0.0],
               "row_dir": [1, 0, 0], "column_dir": [0, -1, 0]}}

or, for the camera, {"opencv_file": "intrinsics.yml"} (relative to the JSON file): the
camera_matrix, distortion_coefficients, image_width and image_height nodes that OpenCV's
calibration writes. The board's inner corners are origin_m + r square_m row_dir +
c square_m column_dir, for row r and column c in OpenCV's order; the board lies on the
base's z = 0 plane (the table), face up.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from tracking.arm.model import FixedCamera, camera_from_chessboard
from tracking.errors import CalibrationError, InstallationError


@dataclass(frozen=True, eq=False)
class Board:
    """A chessboard on the table: inner corners (columns, rows), square side (m), the
    first inner corner and the unit directions of its rows and columns (base frame)."""

    inner: tuple[int, int]
    square_m: float
    origin_m: np.ndarray
    row_dir: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0]))
    column_dir: np.ndarray = field(default_factory=lambda: np.array([0.0, -1.0, 0.0]))

    def point_base(self, row: float, column: float) -> np.ndarray:
        """The base-frame point (3,) at (row, column) in squares from the first corner."""
        return self.origin_m + self.square_m * (row * self.row_dir + column * self.column_dir)

    def points_base(self) -> np.ndarray:
        """(N, 3) the inner corners in the base frame, OpenCV's order (row by row)."""
        cols, rows = self.inner
        r, c = np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij")
        return self.point_base(r.reshape(-1, 1), c.reshape(-1, 1))


@dataclass(frozen=True, eq=False)
class Installation:
    """The raw camera's intrinsics K (3x3, px) and distortion (OpenCV's k1, k2, p1, p2
    [, k3, ...]), its image size, and the board."""

    K: np.ndarray
    distortion: np.ndarray
    width: int
    height: int
    board: Board


def load_installation(path) -> Installation:
    """Read an installation file; InstallationError with the reason when it is wrong."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except OSError as exc:
        raise InstallationError(f"cannot read the installation file {path}: {exc}") from exc
    except ValueError as exc:
        raise InstallationError(f"{path} is not JSON: {exc}") from exc
    if not isinstance(doc, dict) or not isinstance(doc.get("camera"), dict):
        raise InstallationError(f"{path}: needs a 'camera' object and a 'board' object")
    try:
        cam = doc["camera"]
        if "opencv_file" in cam:
            K, dist, w, h = _read_opencv_intrinsics(path.parent / str(cam["opencv_file"]))
        else:
            K = np.array(cam["K"], dtype=np.float64)
            dist = np.array(cam.get("distortion", []), dtype=np.float64).reshape(-1)
            w, h = int(cam["width"]), int(cam["height"])
        b = doc["board"]
        inner = tuple(int(v) for v in b["inner"])
        board = Board(
            (inner[0], inner[1]),
            float(b["square_m"]),
            _vector(b["origin_m"], "origin_m"),
            _unit(b.get("row_dir", [1, 0, 0]), "row_dir"),
            _unit(b.get("column_dir", [0, -1, 0]), "column_dir"),
        )
    except InstallationError:
        raise
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise InstallationError(f"{path}: bad or missing field: {exc!r}") from exc
    if K.shape != (3, 3) or not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise InstallationError(f"{path}: K must be a 3x3 intrinsic matrix with fx, fy > 0")
    if dist.size not in (0, 4, 5, 8, 12, 14) or not np.all(np.isfinite(dist)):
        raise InstallationError(f"{path}: distortion takes 0, 4, 5, 8, 12 or 14 coefficients")
    if w < 16 or h < 16:
        raise InstallationError(f"{path}: image size {w}x{h} is too small")
    if min(board.inner) < 3 or len(inner) != 2 or not board.square_m > 0:
        raise InstallationError(f"{path}: the board needs >= 3x3 inner corners, square_m > 0")
    if abs(float(board.row_dir @ board.column_dir)) > 1e-3 or abs(board.row_dir[2]) > 1e-3:
        raise InstallationError(f"{path}: row_dir and column_dir must be perpendicular, in z=0")
    return Installation(K, dist, w, h, board)


def _read_opencv_intrinsics(path: Path):
    if not path.is_file():
        raise InstallationError(f"no such intrinsics file: {path}")
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    try:
        K = fs.getNode("camera_matrix").mat()
        dist = fs.getNode("distortion_coefficients").mat()
        w, h = fs.getNode("image_width").real(), fs.getNode("image_height").real()
    finally:
        fs.release()
    if K is None or dist is None or not w or not h:
        raise InstallationError(
            f"{path}: needs camera_matrix, distortion_coefficients, image_width, image_height"
        )
    return np.asarray(K, np.float64), np.asarray(dist, np.float64).reshape(-1), int(w), int(h)


def _vector(v, name: str) -> np.ndarray:
    a = np.array(v, dtype=np.float64).reshape(-1)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise InstallationError(f"{name} must be three finite numbers, got {v!r}")
    return a


def _unit(v, name: str) -> np.ndarray:
    a = _vector(v, name)
    n = float(np.linalg.norm(a))
    if n < 1e-9:
        raise InstallationError(f"{name} must not be zero")
    return a / n


class Undistorter:
    """Raw camera images -> images of the ideal pinhole camera K (no distortion, the same
    size): the tracker's camera model. The maps are built once; without distortion the
    image passes through untouched."""

    def __init__(self, install: Installation) -> None:
        size = (install.width, install.height)
        self.size = size
        if install.distortion.size == 0 or not np.any(install.distortion):
            self.K = install.K.copy()
            self._maps = None
        else:
            self.K, _ = cv2.getOptimalNewCameraMatrix(install.K, install.distortion, size, 0.0)
            self._maps = cv2.initUndistortRectifyMap(
                install.K, install.distortion, None, self.K, size, cv2.CV_16SC2
            )

    def __call__(self, image: np.ndarray) -> np.ndarray:
        if image.shape[:2] != (self.size[1], self.size[0]):
            raise CalibrationError(
                f"the camera gives {image.shape[1]}x{image.shape[0]} images; the installation"
                f" is for {self.size[0]}x{self.size[1]}"
            )
        if self._maps is None:
            return image
        return cv2.remap(image, *self._maps, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)


def calibrate(install: Installation, undistort: Undistorter, image: np.ndarray) -> FixedCamera:
    """The camera (pinhole K of the undistorted images, pose from the board) from one
    undistorted image of the board."""
    return camera_from_chessboard(
        image, undistort.K, install.board.inner, install.board.points_base()
    )
