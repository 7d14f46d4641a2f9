"""Frames from a real camera through OpenCV's VideoCapture: a V4L2 device (`/dev/video0`
or its index `0`), a stream URL (`rtsp://...`, `http://...`), a video file or an image
sequence (`frames/%04d.png`).

A live source is read on a thread of its own that keeps only the newest frame, so a
consumer slower than the camera always gets the present, never a backlog (older frames
are counted as dropped). A live source that delivers nothing for `stale_s` raises
CameraError from read(): a watcher that cannot see must say so, not wait. Meanwhile the
thread reopens the device every `reopen_s` (a cable plugged back in, a stream server
restarted). A file is read frame by frame, stamped by its index and frame rate; its end
is StopIteration.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import cv2
import numpy as np

from drivers.cameras.source import CameraSource, Frame, split_colour
from drivers.errors import CameraError
from tracking.errors import ConfigError


def is_live(spec: str) -> bool:
    """A device or a stream (as opposed to a file or an image sequence)."""
    return spec.isdigit() or spec.startswith("/dev/") or "://" in spec


class VideoCamera(CameraSource):
    """A cv2.VideoCapture source of grey frames (H, W) uint8."""

    def __init__(
        self,
        spec: str,
        model=None,
        stale_s: float = 1.0,
        fps: float | None = None,
        reopen_s: float = 1.0,
    ) -> None:
        if not spec:
            raise ConfigError("a camera needs a device, URL or file")
        self.spec = spec
        self.model = model
        self.live = is_live(spec)
        self.stale_s = float(stale_s)
        self.reopen_s = float(reopen_s)
        self.reopens = 0
        if not self.live and "%" not in spec and not Path(spec).is_file():
            raise ConfigError(f"no such video file: {spec}")
        self._cap = cv2.VideoCapture(int(spec) if spec.isdigit() else spec)
        if not self._cap.isOpened():
            raise CameraError(f"cannot open the camera {spec}")
        w = int(self._cap.get(cv2.CAP_PROP_FRAME_WIDTH) or 0)
        h = int(self._cap.get(cv2.CAP_PROP_FRAME_HEIGHT) or 0)
        # as the capture reports it on opening (before the reader thread owns it)
        self.frame_size: tuple[int, int] | None = (w, h) if w > 0 and h > 0 else None
        rate = fps or self._cap.get(cv2.CAP_PROP_FPS)
        self.fps = float(rate) if rate and np.isfinite(rate) and rate > 0 else 15.0
        self.frames_read = 0
        self.frames_dropped = 0
        self.bad_frames = 0  # reads that failed or gave no image
        self._index = 0
        self._closed = threading.Event()
        self._cond = threading.Condition()
        self._latest: Frame | None = None
        self._given = -1  # index of the last frame read() returned
        self._thread = None
        if self.live:
            self._thread = threading.Thread(target=self._grab, name="video-grab", daemon=True)
            self._thread.start()

    # ------------------------------------------------------------------ reading
    def read(self) -> Frame:
        if self._closed.is_set():
            raise StopIteration
        if not self.live:
            return self._read_file()
        deadline = time.monotonic() + self.stale_s
        with self._cond:
            while self._latest is None or self._latest.index <= self._given:
                left = deadline - time.monotonic()
                if left <= 0 or self._closed.is_set():
                    raise CameraError(f"no frame from the camera {self.spec} for {self.stale_s} s")
                self._cond.wait(left)
            frame = self._latest
        self.frames_dropped += frame.index - self._given - 1
        self._given = frame.index
        return frame

    def _read_file(self) -> Frame:
        while True:
            ok, img = self._cap.read()
            if not ok:
                raise StopIteration
            split = split_colour(img)
            index = self._index
            self._index += 1
            if split is None:
                self.bad_frames += 1
                continue
            self.frames_read += 1
            return Frame(split[0], index / self.fps, index, split[1])

    def _grab(self) -> None:
        """The live source's reader; it alone touches the capture until close()."""
        cap, good_s, tried_s = self._cap, time.monotonic(), 0.0
        while not self._closed.is_set():
            ok, img = cap.read()
            stamp = time.monotonic()
            split = split_colour(img) if ok else None
            if split is not None:
                good_s = stamp
                with self._cond:
                    self._latest = Frame(split[0], stamp, self._index, split[1])
                    self._index += 1
                    self.frames_read += 1
                    self._cond.notify_all()
                continue
            self.bad_frames += 1
            if stamp - good_s > self.stale_s and stamp - tried_s > self.reopen_s:
                tried_s = stamp  # the link is gone: open it again, now and then
                cap.release()
                cap = cv2.VideoCapture(int(self.spec) if self.spec.isdigit() else self.spec)
                self._cap = cap
                self.reopens += 1
            self._closed.wait(0.01)  # a dropped device fails fast: do not spin
        cap.release()

    def close(self) -> None:
        self._closed.set()
        if self._thread is None:
            self._cap.release()
            return
        with self._cond:
            self._cond.notify_all()
        # a read blocked on a hung link returns in its own time; the thread then releases
        self._thread.join(timeout=2.0)
