"""Camera sources: anything that yields Frames (the simulator, a recorded sequence)."""

from __future__ import annotations

import abc
from dataclasses import dataclass, field

import numpy as np

from tracking.cameras import Camera


@dataclass(frozen=True, eq=False)
class Frame:
    """One image (H, W) uint8 grey (what the tracker reads), with its capture time (s)
    and index; `colour` (H, W, 3) uint8 BGR when the camera gives colour."""

    image: np.ndarray = field(repr=False)
    stamp_s: float
    index: int
    colour: np.ndarray | None = field(default=None, repr=False)

    @property
    def picture(self) -> np.ndarray:
        """What the operator sees and recordings keep: the colour frame, else the grey."""
        return self.image if self.colour is None else self.colour


GREY_CHROMA_TOLERANCE = 4  # grey levels


def split_colour(img) -> tuple[np.ndarray, np.ndarray | None] | None:
    """A decoded frame as (grey, BGR colour or None); None when it is not an 8-bit image.
    A colour frame whose channels agree (a grey camera sent as BGR) is grey."""
    import cv2

    if img is None or not isinstance(img, np.ndarray) or img.size == 0 or img.dtype != np.uint8:
        return None
    if img.ndim == 2:
        return img, None
    if img.ndim == 3 and img.shape[2] == 1:
        return img[:, :, 0], None
    if img.ndim == 3 and img.shape[2] in (3, 4):
        bgr = img if img.shape[2] == 3 else cv2.cvtColor(img, cv2.COLOR_BGRA2BGR)
        grey = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
        # a grey camera through a colour codec differs by its chroma rounding only
        s = bgr[::17, ::17].astype(np.int16)
        if np.abs(s - s[..., 1:2]).max() <= GREY_CHROMA_TOLERANCE:
            return grey, None
        return grey, bgr
    return None


class CameraSource(abc.ABC):
    """A source of frames with a known camera model."""

    model: Camera

    @abc.abstractmethod
    def read(self) -> Frame:
        """The next frame; blocks until it is there. StopIteration at the end."""

    def close(self) -> None:  # noqa: B027 - optional hook
        pass
