"""What the monitor room watches: the simulated installation, or a real camera beside a
real arm. Each gives frames as (image, true joint angles or None, stamp_s) on the room's
clock, the calibrated camera the tracker uses, and the arm's driver when the room may
stop and move it (None when the arm is only watched)."""

from __future__ import annotations

from drivers.cameras.source import CameraSource
from drivers.sim.arm import ArmRig
from tracking.arm.install import Installation, Undistorter, calibrate
from tracking.errors import CalibrationError

BOARD_FRAMES = 30  # frames a real camera has to show the board at start-up


class SimulatedWatch:
    """The simulated arm on its plan, seen by the simulated camera, calibrated on the
    table's board at start-up. It knows the truth, and its arm obeys stop and move."""

    has_truth = True

    def __init__(self, rig: ArmRig) -> None:
        self.rig, self.arm, self.camera = rig, rig.arm, rig.camera
        self.source_text = "simulated camera"

    def frame(self, t_s: float):
        img, q = self.rig.frame(t_s)
        return img, q, t_s

    def close(self) -> None:
        pass


class CameraWatch:
    """A real camera (drivers.video.VideoCamera, or any CameraSource) beside a real arm.
    Frames are undistorted to the installation's pinhole camera; its pose comes from the
    board in the first frames that show it. There is no truth and no arm driver: a
    fault stops what the room was given to stop (e.g. a vehicle on its drive bus)."""

    has_truth = False
    arm = None

    def __init__(
        self, source: CameraSource, install: Installation, board_frames: int = BOARD_FRAMES
    ) -> None:
        self.source, self.install = source, install
        self.undistort = Undistorter(install)
        self.source_text = f"camera {getattr(source, 'spec', type(source).__name__)}"
        last: Exception | None = None
        for _ in range(board_frames):
            try:
                frame = source.read()
            except StopIteration:
                raise CalibrationError("the camera ended before the board was seen") from None
            try:
                self.camera = calibrate(install, self.undistort, self.undistort(frame.image))
                break
            except CalibrationError as exc:
                last = exc
        else:
            raise CalibrationError(
                f"no calibration board in the first {board_frames} frames: {last}"
            )
        self._offset: float | None = None

    def frame(self, t_s: float):
        """The next frame; StopIteration at the end of a recording, CameraError when a
        live camera stops delivering."""
        f = self.source.read()
        if self._offset is None:  # the camera's clock, carried onto the room's
            self._offset = t_s - f.stamp_s
        return self.undistort(f.image), None, f.stamp_s + self._offset

    def close(self) -> None:
        self.source.close()
