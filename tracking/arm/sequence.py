"""Watched-arm sequences on disk (shared/specs/arm-sequence.md): reading one, checked
file by file, and writing one frame by frame."""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from tracking.arm.install import Installation, load_installation
from tracking.arm.model import ArmModel, load_arm_model
from tracking.errors import ArmModelError, InstallationError, SequenceError
from tracking.evaluation.sequence import frame_files

RESULT_COLUMNS_HEAD = ("frame", "status")


@dataclass(frozen=True, eq=False)
class ArmSequence:
    """A sequence folder: the arm, the installation, the frames, the truth (frames x
    joints, degrees), their times (s), and the hand start (degrees) when it has one."""

    path: Path
    arm: ArmModel
    install: Installation
    frame_paths: tuple[Path, ...]
    time_s: np.ndarray
    truth_deg: np.ndarray
    init_deg: np.ndarray | None
    init_frame: int = 0

    def image(self, index: int) -> np.ndarray:
        """Frame `index` as grey uint8, checked against the installation's size."""
        p = self.frame_paths[index]
        img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
        if img is None or img.dtype != np.uint8:
            raise SequenceError(f"{p}: not an 8-bit image")
        if img.ndim == 3:
            img = cv2.cvtColor(
                img, cv2.COLOR_BGRA2GRAY if img.shape[2] == 4 else cv2.COLOR_BGR2GRAY
            )
        if img.shape != (self.install.height, self.install.width):
            raise SequenceError(
                f"{p} is {img.shape[1]}x{img.shape[0]}; install.json's camera is"
                f" {self.install.width}x{self.install.height}"
            )
        return img


def load_arm_sequence(path: str | Path) -> ArmSequence:
    """Open a sequence folder; SequenceError naming the file and what is wrong."""
    root = Path(path)
    if not root.is_dir():
        raise SequenceError(f"{root} is not an arm sequence folder")
    for name in ("arm.json", "install.json", "groundtruth.csv"):
        if not (root / name).is_file():
            raise SequenceError(f"{root / name} is missing")
    try:
        arm = load_arm_model(root / "arm.json")
    except ArmModelError as exc:
        raise SequenceError(f"{root / 'arm.json'}: {exc}") from exc
    try:
        install = load_installation(root / "install.json")
    except InstallationError as exc:
        raise SequenceError(str(exc)) from exc
    frames = frame_files(root)
    names = [f"joint{k}_deg" for k in range(arm.dof)]
    gt = root / "groundtruth.csv"
    try:
        with gt.open(newline="") as fh:
            rows = list(csv.DictReader(fh))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise SequenceError(f"{gt} is unreadable: {exc}") from exc
    if not rows or any(c not in rows[0] for c in ("frame", "time_s", *names)):
        have = list(rows[0]) if rows else []
        raise SequenceError(
            f"{gt}: needs columns frame, time_s, {', '.join(names)} (one per joint of"
            f" arm.json's {arm.dof}); it has {have}"
        )
    try:
        a = np.array([[float(r[c]) for c in ("frame", "time_s", *names)] for r in rows])
    except (TypeError, ValueError) as exc:
        raise SequenceError(f"{gt}: a value is not a number ({exc})") from exc
    if not np.isfinite(a).all():
        raise SequenceError(f"{gt}: a value is not finite")
    if len(a) != len(frames) or not np.array_equal(a[:, 0], np.arange(len(frames))):
        raise SequenceError(f"{gt}: needs one row per frame, 0..{len(frames) - 1} in order")
    if np.any(np.diff(a[:, 1]) <= 0):
        raise SequenceError(f"{gt}: time_s must increase frame by frame")
    init, init_frame = None, 0
    if (root / "init.json").is_file():
        try:
            d = json.loads((root / "init.json").read_text())
            init_frame = int(d.get("frame", 0))
            init = np.array([float(v) for v in d["joints_deg"]])
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise SequenceError(f"{root / 'init.json'}: {exc!r}") from exc
        if init.shape != (arm.dof,) or not 0 <= init_frame < len(frames):
            raise SequenceError(
                f"{root / 'init.json'}: needs {arm.dof} joints_deg and a frame in the sequence"
            )
    return ArmSequence(root, arm, install, tuple(frames), a[:, 1], a[:, 2:], init, init_frame)


class ArmSequenceWriter:
    """Writes a sequence folder: the arm file and installation first, then frame by frame."""

    def __init__(self, root: str | Path, arm_json: dict, install_json: dict) -> None:
        self.root = Path(root)
        (self.root / "frames").mkdir(parents=True, exist_ok=True)
        (self.root / "arm.json").write_text(json.dumps(arm_json, indent=1))
        (self.root / "install.json").write_text(json.dumps(install_json, indent=1))
        self.dof = len(arm_json["joints"])
        self._gt = (self.root / "groundtruth.csv").open("w", newline="")
        self._w = csv.writer(self._gt)
        self._w.writerow(["frame", "time_s", *[f"joint{k}_deg" for k in range(self.dof)]])
        self.count = 0

    def add(self, image: np.ndarray, time_s: float, joints_rad) -> None:
        cv2.imwrite(str(self.root / "frames" / f"{self.count:06d}.png"), image)
        deg = [math.degrees(float(v)) for v in joints_rad]
        self._w.writerow([self.count, f"{time_s:.6f}", *[f"{v:.6f}" for v in deg]])
        self.count += 1

    def hand_start(self, frame: int, joints_rad) -> None:
        (self.root / "init.json").write_text(
            json.dumps({"frame": frame, "joints_deg": [math.degrees(float(v)) for v in joints_rad]})
        )

    def close(self) -> None:
        self._gt.close()
