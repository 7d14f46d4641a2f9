"""`open_camera(spec)`: the one way every room opens a camera.

`spec` is a sequence folder (shared/specs/omni-sequence.md: it carries its camera.json),
a V4L2 device (`/dev/video0`) or its index (`0`), a stream URL (`rtsp://`, `http://`
MJPEG), a video file or an image sequence (`frames/%06d.png`). A live source, a video
or an image sequence needs `calibration` (tracking.cameras.load_camera), unless the room
calibrates the camera itself (`need_model=False`: the arm monitor's installation).
"""

from __future__ import annotations

from pathlib import Path

from drivers.cameras.source import CameraSource
from tracking.cameras import load_camera, mounted
from tracking.errors import CameraModelError, ConfigError

MOUNT_HELP = "ROLL,PITCH,YAW: the camera's orientation on the vehicle, degrees"


def parse_mount(text: str | None) -> tuple[float, float, float]:
    """--mount ROLL,PITCH,YAW (degrees) -> a tuple; ConfigError when it is not three numbers."""
    if text is None:
        return (0.0, 0.0, 0.0)
    try:
        vals = tuple(float(v) for v in text.split(","))
    except ValueError:
        vals = ()
    if len(vals) != 3 or not all(abs(v) <= 360.0 for v in vals):
        raise ConfigError(f"--mount {text!r}: expected {MOUNT_HELP}")
    return vals  # type: ignore[return-value]


def open_camera(
    spec: str,
    calibration: str | None = None,
    mount_rpy_deg: tuple[float, float, float] = (0.0, 0.0, 0.0),
    realtime: bool = True,
    need_model: bool = True,
) -> CameraSource:
    """The camera source `spec` names, with its model at its mount (see the module)."""
    if not spec:
        raise ConfigError("a camera needs a sequence folder, device, URL or file")
    path = Path(spec)
    if path.is_dir():
        from drivers.cameras.sequence import SequenceCamera

        if not (path / "camera.json").is_file():
            raise ConfigError(f"{spec}: a folder that is not a sequence (no camera.json)")
        if calibration is not None:
            raise ConfigError(
                f"{spec} is a sequence folder: it carries its own camera.json (drop --calibration)"
            )
        source = SequenceCamera(path, realtime=realtime)
        source.model = mounted(source.model, mount_rpy_deg)
        return source
    from drivers.cameras.video import VideoCamera, is_live

    if not (is_live(spec) or path.is_file() or "%" in spec):
        raise ConfigError(
            f"{spec}: no such sequence folder, device, stream, video file or image sequence"
        )
    if calibration is None and need_model:
        raise ConfigError(
            f"the camera {spec} needs --calibration FILE (its model: camera.json, an OpenCV,"
            " Kalibr or OCamCalib calibration, or 'equirectangular')"
        )
    source = VideoCamera(spec)
    try:
        if calibration is not None:
            size = _frame_size(source)
            source.model = mounted(load_camera(calibration, size=size), mount_rpy_deg)
    except (CameraModelError, ConfigError):
        source.close()
        raise
    return source


def _frame_size(source) -> tuple[int, int]:
    if source.frame_size is None:
        raise ConfigError(f"the camera {source.spec} does not say its frame size")
    return source.frame_size
