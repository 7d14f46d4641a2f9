"""A MAVLink telemetry log (.tlog), as QGroundControl and Mission Planner write it: each
packet, received or sent, as an 8-byte big-endian timestamp (µs since the Unix epoch)
followed by the raw packet bytes. pymavlink's own log hook does not cover UDP links, so
the MAVLink driver writes one of these itself (pymavlink reads them back)."""

from __future__ import annotations

import struct
import threading
import time
from pathlib import Path

FLUSH_S = 0.5  # a crash loses at most this much of the log


class TlogWriter:
    """Thread-safe: the driver's receive thread and its senders both write."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._f = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        self._lock = threading.Lock()
        self._last_flush = time.monotonic()
        self.packets = 0

    def write(self, packet: bytes, t_s: float | None = None) -> None:
        """Append one raw MAVLink packet, stamped t_s (s since the epoch; now if None)."""
        stamp_us = int(round((time.time() if t_s is None else t_s) * 1e6))
        with self._lock:
            if self._f.closed:
                return
            self._f.write(struct.pack(">Q", stamp_us) + bytes(packet))
            self.packets += 1
            if time.monotonic() - self._last_flush >= FLUSH_S:
                self._f.flush()
                self._last_flush = time.monotonic()

    def close(self) -> None:
        with self._lock:
            if not self._f.closed:
                self._f.close()
