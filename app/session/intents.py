"""What the operator asks for. UI callbacks only post these; the control loop acts.

Every intent names the operator who asked (`operator`: the page, "console/page" over
the fleet); where a control gate is in force (app/session/control.py), only the
controlling operator's intents act, except the E-stop (anyone's) and the control
intents themselves. Intents travel as JSON (`intent_to_dict`, `intent_from_dict`): in
recordings (/intent) and over the fleet's `intents` key. Angles in radians, vehicle
frame; map points in metres, map frame.
"""

from __future__ import annotations

import dataclasses
import math
import threading
import typing
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from tracking.errors import ConfigError


@dataclass(frozen=True, eq=False)
class Designate:
    """Drive to the template whose corners (TL, TR, BR, BL) lie in these directions (rad)."""

    corners_rad: np.ndarray = field(repr=False)  # (4, 2) azimuth, elevation
    source: str = "panorama"
    operator: str = ""


@dataclass(frozen=True)
class EStop:
    source: str = "ui"
    operator: str = ""


@dataclass(frozen=True)
class Resume:
    operator: str = ""


@dataclass(frozen=True)
class Cancel:
    reason: str = ""
    operator: str = ""


@dataclass(frozen=True)
class SetSpeedLimit:
    speed_m_s: float
    operator: str = ""


@dataclass(frozen=True)
class FlightCommand:
    """arm, disarm, takeoff (to alt_m), land or hold: for air vehicles."""

    name: str
    alt_m: float = 1.5
    operator: str = ""


@dataclass(frozen=True)
class SetMode:
    """servo (drive to a designated template), waypoints (clicked ground points) or map."""

    name: str
    operator: str = ""


@dataclass(frozen=True)
class AddWaypoint:
    """A click on the ground in direction (azimuth, elevation), rad, vehicle frame, in the
    frame stamped frame_stamp_s (the one the operator saw)."""

    azimuth_rad: float
    elevation_rad: float
    frame_stamp_s: float
    source: str = "panorama"
    operator: str = ""


@dataclass(frozen=True)
class MapClick:
    """A click on the map at (x_m, y_m), map frame: the goal in map mode, a waypoint in
    waypoint mode."""

    x_m: float
    y_m: float
    operator: str = ""


@dataclass(frozen=True)
class PaintArea:
    """Paint the map rectangle between two corners (m): "risk", "keep-out" or "clear"."""

    kind: str
    x0_m: float
    y0_m: float
    x1_m: float
    y1_m: float
    operator: str = ""


# ------------------------------------------------------------------ control of the vehicle
@dataclass(frozen=True)
class TakeControl:
    """The operator asks to drive; `token` is the session token where one is needed (a
    right token is remembered for the operator). The drive in hand ends when control
    passes (the new operator did not start it). With `only_if_free`, control is taken
    only when nobody has it (a page arriving, or unlocking with its token)."""

    operator: str
    token: str = ""
    only_if_free: bool = False


@dataclass(frozen=True)
class ReleaseControl:
    """The operator gives control up (its page closed)."""

    operator: str


@dataclass(frozen=True)
class Heartbeat:
    """The controlling operator's page answered: the deadman is fed. Over the fleet,
    `seen_s` is the session's own clock in the newest state the operator had seen: the
    deadman then counts from there, so a late heartbeat feeds it no more than its age."""

    operator: str
    seen_s: float | None = None


CONTROL_INTENTS = (TakeControl, ReleaseControl, Heartbeat)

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
    | TakeControl
    | ReleaseControl
    | Heartbeat
)
INTENT_TYPES: dict[str, type] = {t.__name__: t for t in typing.get_args(Intent)}


def intent_to_dict(intent, redact_token: bool = False) -> dict:
    """{"kind": the intent's class name, "fields": its fields} with JSON values (arrays as
    lists, non-finite floats as None); with redact_token, a token is left out (what is
    recorded must not hold it)."""
    fields = {}
    for f in dataclasses.fields(intent):
        v = getattr(intent, f.name)
        if redact_token and f.name == "token" and v:
            v = "<redacted>"
        if isinstance(v, np.ndarray):
            v = v.tolist()
        elif isinstance(v, float) and not math.isfinite(v):
            v = None
        fields[f.name] = v
    return {"kind": type(intent).__name__, "fields": fields}


def intent_from_dict(d) -> Intent:
    """The intent a dictionary of `intent_to_dict` describes; ConfigError naming what is
    wrong (unknown kind, missing or extra field, a value of the wrong type)."""
    if not isinstance(d, dict):
        raise ConfigError("an intent must be a JSON object")
    kind = d.get("kind")
    cls = INTENT_TYPES.get(kind) if isinstance(kind, str) else None
    if cls is None:
        known = ", ".join(INTENT_TYPES)
        raise ConfigError(f"unknown intent kind {kind!r} (known: {known})")
    raw = d.get("fields", {})
    if not isinstance(raw, dict):
        raise ConfigError(f"{cls.__name__}: fields must be a JSON object")
    known = {f.name: f for f in dataclasses.fields(cls)}
    extra = set(raw) - set(known)
    if extra:
        raise ConfigError(f"{cls.__name__}: unknown fields {sorted(extra)}")
    hints = typing.get_type_hints(cls)
    values = {}
    for name, v in raw.items():
        kind = hints[name]
        try:
            if kind is np.ndarray:
                values[name] = np.asarray(v, dtype=np.float64)
            elif kind is float:
                if isinstance(v, bool | str):
                    raise TypeError(f"expected a number, got {type(v).__name__}")
                values[name] = math.nan if v is None else float(v)
            elif kind is str or kind is bool:
                if not isinstance(v, kind):
                    raise TypeError(f"expected a {kind.__name__}, got {type(v).__name__}")
                values[name] = v
            else:
                values[name] = v
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"{cls.__name__}.{name}: {exc}") from exc
    try:
        return cls(**values)
    except TypeError as exc:  # a required field missing
        raise ConfigError(f"{cls.__name__}: {exc}") from exc


class Inbox:
    """A small lock-protected queue the control loop drains once per cycle.

    Nothing is dropped: a new speed limit replaces a pending one (only the latest
    matters), as does a heartbeat from the same operator; everything else is kept in
    order. The E-stop does not wait here at all (Session.emergency_stop).
    """

    def __init__(self) -> None:
        self._q: deque = deque()
        self._lock = threading.Lock()

    def put(self, intent: Intent) -> None:
        with self._lock:
            if isinstance(intent, SetSpeedLimit | Heartbeat):
                self._q = deque(i for i in self._q if not _same_kind(i, intent))
            self._q.append(intent)

    def drain(self) -> list:
        with self._lock:
            items = list(self._q)
            self._q.clear()
        return items


def _same_kind(a, b) -> bool:
    if isinstance(b, Heartbeat):
        return isinstance(a, Heartbeat) and a.operator == b.operator
    return type(a) is type(b)
