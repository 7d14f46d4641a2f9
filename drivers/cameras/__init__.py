"""Camera sources: anything that yields Frames with a known camera model (source.py):
real cameras through OpenCV (video.py), recorded sequence folders (sequence.py); the
simulator's camera lives with the simulator (drivers/sim)."""

from drivers.cameras.source import CameraSource, Frame

__all__ = ["CameraSource", "Frame"]
