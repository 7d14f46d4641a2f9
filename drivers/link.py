"""Link health, written once for every real driver: age, packet loss, a latched loss.

A link is lost when nothing valid was heard for `timeout_s`. The loss latches: when the
vehicle is heard again the link is up but `lost_latched` stays set until the operator's
deliberate `clear()`, so a vehicle never drives off again by itself after a drop-out.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

LATE_WINDOW = 32  # packets: a number this far behind the newest is late, not a reboot


class LinkMonitor:
    def __init__(self, timeout_s: float, clock: Callable[[], float] = time.monotonic) -> None:
        self.timeout_s = timeout_s
        self._clock = clock
        self._lock = threading.Lock()
        self._last_heard = -float("inf")
        self._ever = False
        self.lost_latched = False
        self.losses = 0
        self.received = 0
        self.missed = 0  # packets missing from sequence-number gaps
        self.late = 0  # repeated or late packets (ignored)
        self._last_seq: dict[object, int] = {}

    def heard(self, source: object = None, seq: int | None = None, modulo: int = 256) -> bool:
        """Something valid arrived; seq (if the protocol numbers packets) counts gaps.

        Returns False for a packet that is a repeat or a late one: its number at most
        LATE_WINDOW behind the newest of its source (a replay, a duplicate, one overtaken
        on the way). It is counted, but neither refreshes the link nor should be acted
        on. A larger step back is a reboot: the numbering starts again from it."""
        with self._lock:
            self._check_locked()
            if seq is not None:
                last = self._last_seq.get(source)
                if last is not None and (last - seq) % modulo <= LATE_WINDOW:
                    self.late += 1
                    return False
                if last is not None:
                    gap = (seq - last - 1) % modulo
                    if gap < modulo // 2:  # a big jump back is a reboot or reorder, not loss
                        self.missed += gap
                self._last_seq[source] = seq
            self._last_heard = self._clock()
            self._ever = True
            self.received += 1
            return True

    def _check_locked(self) -> None:
        if self._ever and self._clock() - self._last_heard > self.timeout_s:
            if not self.lost_latched:
                self.lost_latched = True
                self.losses += 1

    @property
    def ever_heard(self) -> bool:
        return self._ever

    def age_s(self) -> float:
        with self._lock:
            return self._clock() - self._last_heard if self._ever else float("inf")

    def up(self) -> bool:
        """Heard within the timeout (latches a loss as a side effect when not)."""
        with self._lock:
            self._check_locked()
            return self._ever and self._clock() - self._last_heard <= self.timeout_s

    def ok_to_move(self) -> bool:
        """Up, and no loss since the operator last cleared."""
        return self.up() and not self.lost_latched

    def quality(self) -> float:
        """Share of numbered packets that arrived (1.0 before any gap is seen)."""
        with self._lock:
            total = self.received + self.missed
            return self.received / total if total else 1.0

    def clear(self) -> None:
        """The operator's resume: forget a past loss (only meaningful while up)."""
        with self._lock:
            self._check_locked()
            if self._ever and self._clock() - self._last_heard <= self.timeout_s:
                self.lost_latched = False
