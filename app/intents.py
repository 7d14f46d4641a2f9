"""What the operator asks for. UI callbacks only post these; the control loop acts."""

from __future__ import annotations

import threading
from collections import deque
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True, eq=False)
class Designate:
    """Drive to the template whose corners (TL, TR, BR, BL) lie in these directions (rad)."""

    corners_rad: np.ndarray = field(repr=False)  # (4, 2) azimuth, elevation
    source: str = "panorama"


@dataclass(frozen=True)
class EStop:
    source: str = "ui"


@dataclass(frozen=True)
class Resume:
    pass


@dataclass(frozen=True)
class Cancel:
    pass


@dataclass(frozen=True)
class SetSpeedLimit:
    speed_m_s: float


Intent = Designate | EStop | Resume | Cancel | SetSpeedLimit


class Inbox:
    """A small lock-protected queue the control loop drains once per cycle."""

    def __init__(self, maxlen: int = 256) -> None:
        self._q: deque = deque(maxlen=maxlen)
        self._lock = threading.Lock()

    def put(self, intent: Intent) -> None:
        with self._lock:
            self._q.append(intent)

    def drain(self) -> list:
        with self._lock:
            items = list(self._q)
            self._q.clear()
        return items
