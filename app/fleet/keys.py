"""The fleet's key expressions and their quality of service, in one place (README: "The
fleet's keys"). Outside tools rely on these names: change them only with the version.

    omniteleop/v1/vehicles/<id>/alive       liveliness token of the vehicle's agent
    omniteleop/v1/vehicles/<id>/info        queryable: the session's SessionInfo, JSON
    omniteleop/v1/vehicles/<id>/telemetry   JSON every cycle (app/fleet/codec.py)
    omniteleop/v1/vehicles/<id>/panorama    JPEG of the panorama, rate-limited (attachment: JSON)
    omniteleop/v1/vehicles/<id>/view        JPEG of the tracker's view, with the panorama
    omniteleop/v1/vehicles/<id>/map         the occupancy map (npz), about once a second
    omniteleop/v1/vehicles/<id>/estop       any payload latches the E-STOP
    omniteleop/v1/vehicles/<id>/intents     the operators' intents, JSON envelopes
    omniteleop/v1/vehicles/<id>/heartbeat   the operators' heartbeats, JSON
"""

from __future__ import annotations

import re

import zenoh

PREFIX = "omniteleop/v1/vehicles"
ID_PATTERN = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")  # no key-expression characters (/ * $ ?)

# (priority, congestion control, express) per key: the E-stop first, blocking, never
# queued behind anything; images last, dropped under congestion, never queued behind
QOS = {
    "estop": (zenoh.Priority.REAL_TIME, zenoh.CongestionControl.BLOCK, True),
    "intents": (zenoh.Priority.INTERACTIVE_HIGH, zenoh.CongestionControl.BLOCK, True),
    "heartbeat": (zenoh.Priority.INTERACTIVE_HIGH, zenoh.CongestionControl.DROP, True),
    "telemetry": (zenoh.Priority.DATA_HIGH, zenoh.CongestionControl.DROP, False),
    "map": (zenoh.Priority.DATA_LOW, zenoh.CongestionControl.DROP, False),
    "panorama": (zenoh.Priority.DATA_LOW, zenoh.CongestionControl.DROP, False),
    "view": (zenoh.Priority.DATA_LOW, zenoh.CongestionControl.DROP, False),
}


def check_id(vehicle_id: str) -> str:
    """A vehicle id fit for a key expression; ValueError otherwise."""
    if not ID_PATTERN.match(vehicle_id or ""):
        raise ValueError(
            f"vehicle id {vehicle_id!r}: 1-64 letters, digits, '_', '-' or '.' (it is a key)"
        )
    return vehicle_id


def key(vehicle_id: str, name: str) -> str:
    return f"{PREFIX}/{vehicle_id}/{name}"


def vehicle_of(key_expr: str) -> str | None:
    """The vehicle id in a key of this prefix, or None."""
    parts = str(key_expr).split("/")
    if len(parts) >= 4 and "/".join(parts[:3]) == PREFIX:
        return parts[3]
    return None


def publisher(session: zenoh.Session, vehicle_id: str, name: str):
    priority, congestion, express = QOS[name]
    return session.declare_publisher(
        key(vehicle_id, name), priority=priority, congestion_control=congestion, express=express
    )
