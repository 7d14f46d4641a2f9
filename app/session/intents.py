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
    reason: str = ""


@dataclass(frozen=True)
class SetSpeedLimit:
    speed_m_s: float


@dataclass(frozen=True)
class FlightCommand:
    """arm, disarm, takeoff (to alt_m), land or hold: for air vehicles."""

    name: str
    alt_m: float = 1.5


MODES = ("servo", "waypoints", "map")


@dataclass(frozen=True)
class SetMode:
    """servo (drive to a designated template), waypoints (clicked ground points) or map."""

    name: str


@dataclass(frozen=True)
class AddWaypoint:
    """A click on the ground in direction (azimuth, elevation), rad, vehicle frame, in the
    frame stamped frame_stamp_s (the one the operator saw)."""

    azimuth_rad: float
    elevation_rad: float
    frame_stamp_s: float
    source: str = "panorama"


@dataclass(frozen=True)
class MapClick:
    """A click on the map at (x_m, y_m), map frame: the goal in map mode, a waypoint in
    waypoint mode."""

    x_m: float
    y_m: float


@dataclass(frozen=True)
class PaintArea:
    """Paint the map rectangle between two corners (m): "risk", "keep-out" or "clear"."""

    kind: str
    x0_m: float
    y0_m: float
    x1_m: float
    y1_m: float


Intent = (
    Designate
    | EStop
    | Resume
    | Cancel
    | SetSpeedLimit
    | FlightCommand
    | SetMode
    | AddWaypoint
    | MapClick
    | PaintArea
)


class Inbox:
    """A small lock-protected queue the control loop drains once per cycle.

    Nothing is dropped: a new speed limit replaces a pending one (only the latest
    matters), everything else is kept in order. The E-stop does not wait here at all
    (Session.emergency_stop).
    """

    def __init__(self) -> None:
        self._q: deque = deque()
        self._lock = threading.Lock()

    def put(self, intent: Intent) -> None:
        with self._lock:
            if isinstance(intent, SetSpeedLimit):
                self._q = deque(i for i in self._q if not isinstance(i, SetSpeedLimit))
            self._q.append(intent)

    def drain(self) -> list:
        with self._lock:
            items = list(self._q)
            self._q.clear()
        return items
