"""Camera sources: anything that yields Frames (the simulator, a recorded sequence)."""

from __future__ import annotations

import abc
from dataclasses import dataclass, field

import numpy as np

from tracking.cameras import Camera


@dataclass(frozen=True, eq=False)
class Frame:
    """One image (H, W) uint8 grey, with its capture time (s) and index."""

    image: np.ndarray = field(repr=False)
    stamp_s: float
    index: int


class CameraSource(abc.ABC):
    """A source of frames with a known camera model."""

    model: Camera

    @abc.abstractmethod
    def read(self) -> Frame:
        """The next frame; blocks until it is there. StopIteration at the end."""

    def close(self) -> None:  # noqa: B027 - optional hook
        pass
