"""Read and write sequences in the shared format (shared/specs/omni-sequence.md, v1).

Every problem with a folder (missing file, malformed JSON or CSV, a frame that does not
decode) raises SequenceError naming the file and what is wrong.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from tracking.cameras import Camera, camera_from_dict
from tracking.errors import SequenceError
from tracking.views import VirtualView

DIRECTION_COLUMNS = ["azimuth_deg", "elevation_deg"]
CORNER_COLUMNS = [f"c{i}_{a}" for i in range(4) for a in ("az", "el")]
GT_COLUMNS = ["frame", "time_s", "visible", *DIRECTION_COLUMNS, "range_m", *CORNER_COLUMNS]
POSE_COLUMNS = ["frame", "time_s", "x", "y", "z", "roll_deg", "pitch_deg", "yaw_deg"]
RESULT_COLUMNS = ["frame", "status", *DIRECTION_COLUMNS, *CORNER_COLUMNS, "time_ms"]


@dataclass(frozen=True)
class InitSpec:
    frame: int
    view: VirtualView
    box: tuple[float, float, float, float]  # x, y, w, h in view pixels


@dataclass(frozen=True, eq=False)
class GroundTruth:
    """Per-frame truth; angles in degrees as in the file."""

    frame: np.ndarray  # (N,) int
    time_s: np.ndarray
    visible: np.ndarray  # (N,) bool
    centre_deg: np.ndarray  # (N, 2) azimuth, elevation
    range_m: np.ndarray
    corners_deg: np.ndarray  # (N, 4, 2)


@dataclass(frozen=True, eq=False)
class Sequence:
    path: Path
    camera: Camera
    init: InitSpec
    frame_paths: tuple[Path, ...]
    truth: GroundTruth

    def image(self, index: int) -> np.ndarray:
        """Frame `index` as grey uint8 (BGR frames are converted)."""
        img = self.raw_image(index)
        if img.ndim == 3:
            img = cv2.cvtColor(
                img, cv2.COLOR_BGRA2GRAY if img.shape[2] == 4 else cv2.COLOR_BGR2GRAY
            )
        return img

    def raw_image(self, index: int) -> np.ndarray:
        """Frame `index` as stored (grey, or BGR), checked for depth and size."""
        p = self.frame_paths[index]
        img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise SequenceError(f"{p}: not a readable image")
        if img.dtype != np.uint8:
            raise SequenceError(f"{p}: frames must be 8-bit, got {img.dtype}")
        if img.shape[:2] != (self.camera.height, self.camera.width):
            raise SequenceError(
                f"{p}: size {img.shape[::-1]} differs from camera.json "
                f"{self.camera.width}x{self.camera.height}"
            )
        return img


def _json(path: Path) -> dict:
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError as exc:
        raise SequenceError(f"{path} is missing") from exc
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise SequenceError(f"{path} is not valid JSON: {exc}") from exc
    if not isinstance(data, dict):
        raise SequenceError(f"{path} must hold a JSON object")
    return data


def load_sequence(path: str | Path) -> Sequence:
    """Open a sequence folder, checking every file the format requires."""
    root = Path(path)
    if not root.is_dir():
        raise SequenceError(f"{root} is not a sequence folder")
    try:
        camera = camera_from_dict(_json(root / "camera.json"))
    except ValueError as exc:
        raise SequenceError(f"{root / 'camera.json'}: {exc}") from exc
    init_d = _json(root / "init.json")
    try:
        init = InitSpec(
            int(init_d["frame"]),
            VirtualView.from_dict(init_d["view"]),
            tuple(float(v) for v in init_d["box"]),
        )
        if len(init.box) != 4:
            raise ValueError("box must be [x, y, w, h]")
    except (KeyError, TypeError, ValueError) as exc:
        raise SequenceError(f"{root / 'init.json'}: missing or bad field: {exc}") from exc
    frames = frame_files(root)
    truth = _read_truth(root / "groundtruth.csv")
    if len(truth.frame) != len(frames) or not np.array_equal(truth.frame, np.arange(len(frames))):
        raise SequenceError(
            f"{root / 'groundtruth.csv'}: needs one row per frame, frames 0.."
            f"{len(frames) - 1} in order ({len(frames)} frames, "
            f"{len(truth.frame)} rows)"
        )
    if np.any(np.diff(truth.time_s) <= 0):
        raise SequenceError(f"{root / 'groundtruth.csv'}: time_s must increase frame by frame")
    if not 0 <= init.frame < len(frames):
        raise SequenceError(
            f"{root / 'init.json'}: frame {init.frame} is not among the {len(frames)} frames"
        )
    return Sequence(root, camera, init, tuple(frames), truth)


def _read_truth(path: Path) -> GroundTruth:
    try:
        with path.open(newline="") as f:
            rows = list(csv.DictReader(f))
    except FileNotFoundError as exc:
        raise SequenceError(f"{path} is missing") from exc
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise SequenceError(f"{path} is unreadable: {exc}") from exc
    if not rows:
        raise SequenceError(f"{path} has no rows")
    missing = [c for c in GT_COLUMNS if c not in rows[0]]
    if missing:
        raise SequenceError(f"{path}: missing columns {missing}")
    try:
        a = np.array([[float(r[c]) for c in GT_COLUMNS] for r in rows])
    except (TypeError, ValueError) as exc:
        raise SequenceError(f"{path}: a value is not a number ({exc})") from exc
    if not np.all(np.isfinite(a)):
        bad = int(np.argwhere(~np.isfinite(a))[0, 0])
        raise SequenceError(f"{path}: row {bad + 1} holds a value that is not finite")
    return GroundTruth(
        a[:, 0].astype(int),
        a[:, 1],
        a[:, 2] > 0.5,
        a[:, 3:5],
        a[:, 5],
        a[:, 6:14].reshape(-1, 4, 2),
    )


class SequenceWriter:
    """Writes a sequence folder frame by frame."""

    def __init__(self, root: str | Path, camera: Camera, init: InitSpec) -> None:
        self.root = Path(root)
        (self.root / "frames").mkdir(parents=True, exist_ok=True)
        (self.root / "camera.json").write_text(json.dumps(camera.to_dict(), indent=1))
        (self.root / "init.json").write_text(
            json.dumps(
                {"frame": init.frame, "view": init.view.to_dict(), "box": list(init.box)}, indent=1
            )
        )
        self._gt = (self.root / "groundtruth.csv").open("w", newline="")
        self._poses = (self.root / "poses.csv").open("w", newline="")
        self.gt = csv.writer(self._gt)
        self.poses = csv.writer(self._poses)
        self.gt.writerow(GT_COLUMNS)
        self.poses.writerow(POSE_COLUMNS)
        self.count = 0

    def add(
        self,
        image: np.ndarray,
        time_s: float,
        visible: bool,
        centre_deg,
        range_m: float,
        corners_deg: np.ndarray,
        pose,
    ) -> None:
        cv2.imwrite(str(self.root / "frames" / f"{self.count:06d}.png"), image)
        self.gt.writerow(
            [
                self.count,
                f"{time_s:.6f}",
                int(visible),
                f"{centre_deg[0]:.6f}",
                f"{centre_deg[1]:.6f}",
                f"{range_m:.4f}",
                *(f"{v:.6f}" for v in np.asarray(corners_deg).reshape(-1)),
            ]
        )
        self.poses.writerow(
            [
                self.count,
                f"{time_s:.6f}",
                f"{pose.x_m:.5f}",
                f"{pose.y_m:.5f}",
                f"{pose.z_m:.5f}",
                f"{math.degrees(pose.roll_rad):.5f}",
                f"{math.degrees(pose.pitch_rad):.5f}",
                f"{math.degrees(pose.yaw_rad):.5f}",
            ]
        )
        self.count += 1

    def close(self) -> None:
        self._gt.close()
        self._poses.close()


def frame_files(root: Path) -> list[Path]:
    """A sequence folder's frames/000000.png, 000001.png, ... in order (both formats);
    none, or a gap in the numbers, is a SequenceError."""
    frames = sorted((root / "frames").glob("*.png")) if (root / "frames").is_dir() else []
    if not frames:
        raise SequenceError(f"{root / 'frames'} holds no frames (frames/000000.png, ...)")
    for i, f in enumerate(frames):
        if f.stem != f"{i:06d}":
            raise SequenceError(f"{root / 'frames'}: expected {i:06d}.png, found {f.name}")
    return frames
