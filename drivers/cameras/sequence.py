"""A recorded sequence folder (shared/specs/omni-sequence.md) as a camera source."""

from __future__ import annotations

import time
from pathlib import Path

from drivers.cameras.source import CameraSource, Frame, split_colour
from tracking.evaluation.sequence import load_sequence


class SequenceCamera(CameraSource):
    """Frames of a recorded sequence, at their recorded times (realtime) or flat out."""

    def __init__(self, path: str | Path, realtime: bool = False) -> None:
        self.seq = load_sequence(path)
        self.model = self.seq.camera
        self.realtime = realtime
        self._i = 0
        self._t0: float | None = None

    def read(self) -> Frame:
        if self._i >= len(self.seq.frame_paths):
            raise StopIteration
        t = float(self.seq.truth.time_s[self._i]) if self._i < len(self.seq.truth.time_s) else 0.0
        if self.realtime:
            if self._t0 is None:
                self._t0 = time.monotonic() - t
            delay = self._t0 + t - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        split = split_colour(self.seq.raw_image(self._i))
        if split is None:
            raise StopIteration  # raw_image checked it is 8-bit: not reached
        frame = Frame(split[0], t, self._i, split[1])
        self._i += 1
        return frame
