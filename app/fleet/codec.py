"""The fleet's payloads: a snapshot as telemetry JSON and back, the session's info, the
map, images with their attachment, and the envelope an intent travels in.

JSON is strict (no NaN or Infinity: a value that is not finite is null). Angles in
radians, distances in metres, times in seconds; `agent_time_s` is the agent's monotonic
clock, which the consoles echo back (intents and heartbeats) so that the agent can tell
how old the state an operator acted on was, without synchronised clocks.
"""

from __future__ import annotations

import io
import json
import math
from dataclasses import asdict

import cv2
import numpy as np

from app.modes.waypoints import WaypointMark
from app.session.control import ControlView
from app.session.intents import intent_from_dict, intent_to_dict
from app.session.snapshot import NavView, Notice, SessionInfo, Snapshot
from drivers.base import Telemetry, VelocityCommand
from tracking.cameras import camera_from_dict
from tracking.errors import ConfigError
from tracking.frames import Pose
from tracking.template import TrackState
from tracking.views import VirtualView

TRAIL_SENT = 300  # the trail's last points in each telemetry message
TELEMETRY_VERSION = 1


def _f(v) -> float | None:
    """A float for JSON: None when not finite."""
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def _nf(v, default=math.nan) -> float:
    return default if v is None else float(v)


def _nested(a) -> list:
    """An array as nested JSON lists, values that are not finite as None."""
    a = np.asarray(a, dtype=np.float64)
    if a.ndim == 0:
        return _f(a)
    return [_nested(x) for x in a] if a.ndim > 1 else [_f(x) for x in a.tolist()]


def _array(a, shape) -> np.ndarray:
    return np.array(a, dtype=np.float64).reshape(shape)  # None (not finite) -> nan


def view_to_json(v: VirtualView | None) -> dict | None:
    if v is None:
        return None
    return {
        "azimuth_rad": v.azimuth_rad,
        "altitude_rad": v.altitude_rad,
        "width": v.width,
        "height": v.height,
        "f": v.f,
    }


def view_from_json(d: dict | None) -> VirtualView | None:
    if d is None:
        return None
    return VirtualView(
        float(d["azimuth_rad"]),
        float(d["altitude_rad"]),
        int(d["width"]),
        int(d["height"]),
        float(d["f"]),
    )


def _pose_from(d: dict) -> Pose:
    return Pose(*(float(d[k]) for k in ("x_m", "y_m", "z_m", "roll_rad", "pitch_rad", "yaw_rad")))


def _track(t: TrackState | None) -> dict | None:
    if t is None:
        return None
    return {
        "status": t.status,
        "stamp_s": t.stamp_s,
        "azimuth_rad": _f(t.azimuth_rad),
        "elevation_rad": _f(t.elevation_rad),
        "corners_rad": _nested(t.corners_rad),
        "corners_view_px": _nested(t.corners_view_px),
        "search_box_view_px": [_f(v) for v in t.search_box_view_px],
        "view": view_to_json(t.view),
        "residual": _f(t.residual),
        "correlation": _f(t.correlation),
        "template_size_px": [_f(v) for v in t.template_size_px],
        "subtended_rad": _f(t.subtended_rad),
        "time_s": _f(t.time_s),
    }


def _track_from(d: dict | None) -> TrackState | None:
    if d is None:
        return None
    return TrackState(
        d["status"],
        float(d["stamp_s"]),
        _nf(d["azimuth_rad"]),
        _nf(d["elevation_rad"]),
        _array(d["corners_rad"], (4, 2)),
        _array(d["corners_view_px"], (4, 2)),
        tuple(_nf(v) for v in d["search_box_view_px"]),
        view_from_json(d["view"]),
        _nf(d["residual"], math.inf),
        _nf(d["correlation"]),
        tuple(_nf(v) for v in d["template_size_px"]),
        _nf(d["subtended_rad"]),
        _nf(d["time_s"], 0.0),
    )


def _telemetry(t: Telemetry | None) -> dict | None:
    if t is None:
        return None
    return {
        "stamp_s": t.stamp_s,
        "pose": asdict(t.pose),
        "forward_m_s": _f(t.forward_m_s),
        "yaw_rate_rad_s": _f(t.yaw_rate_rad_s),
        "lateral_m_s": _f(t.lateral_m_s),
        "vertical_m_s": _f(t.vertical_m_s),
        "battery_v": _f(t.battery_v),
        "link_age_s": _f(t.link_age_s),
        "link_quality": _f(t.link_quality),
        "armed": bool(t.armed),
        "mode": t.mode,
        "faults": list(t.faults),
        "counters": {str(k): int(v) for k, v in dict(t.counters).items()},
        "range_ahead_m": _f(t.range_ahead_m),
    }


def _telemetry_from(d: dict | None) -> Telemetry | None:
    if d is None:
        return None
    return Telemetry(
        float(d["stamp_s"]),
        _pose_from(d["pose"]),
        _nf(d["forward_m_s"], 0.0),
        _nf(d["yaw_rate_rad_s"], 0.0),
        _nf(d["lateral_m_s"], 0.0),
        _nf(d["vertical_m_s"], 0.0),
        _nf(d["battery_v"]),
        _nf(d["link_age_s"], math.inf),
        _nf(d["link_quality"], 0.0),
        bool(d["armed"]),
        str(d["mode"]),
        tuple(d["faults"]),
        dict(d["counters"]),
        d["range_ahead_m"],
    )


def _command(c: VelocityCommand) -> dict:
    return {
        "forward_m_s": c.forward_m_s,
        "lateral_m_s": c.lateral_m_s,
        "vertical_m_s": c.vertical_m_s,
        "yaw_rate_rad_s": c.yaw_rate_rad_s,
    }


def _nav(n: NavView | None) -> dict | None:
    if n is None:
        return None
    return {
        "pose": asdict(n.pose),
        "waypoints": [
            {
                "number": w.number,
                "xy_m": _nested(w.xy_m),
                "sigma_m": _f(w.sigma_m),
                "tracking": w.tracking,
                "refinements": w.refinements,
                "azimuth_rad": _f(w.azimuth_rad),
                "elevation_rad": _f(w.elevation_rad),
            }
            for w in n.waypoints
        ],
        "goal_xy_m": None if n.goal_xy_m is None else _nested(n.goal_xy_m),
        "path_xy_m": _nested(np.asarray(n.path_xy_m).reshape(-1, 2)),
        "trail_xy_m": _nested(np.asarray(n.trail_xy_m).reshape(-1, 2)[-TRAIL_SENT:]),
        "bearing_rad": _f(n.bearing_rad),
        "view_azimuth_rad": _f(n.view_azimuth_rad),
        "view_half_fov_rad": n.view_half_fov_rad,
        "ground_z_m": n.ground_z_m,
    }


def _nav_from(d: dict | None, grid: dict | None) -> NavView | None:
    if d is None:
        return None
    marks = tuple(
        WaypointMark(
            int(w["number"]),
            np.array(w["xy_m"], float),
            _nf(w["sigma_m"]),
            bool(w["tracking"]),
            int(w["refinements"]),
            _nf(w["azimuth_rad"]),
            _nf(w["elevation_rad"]),
        )
        for w in d["waypoints"]
    )
    g = grid or {}
    return NavView(
        marks,
        _pose_from(d["pose"]),
        None if d["goal_xy_m"] is None else np.array(d["goal_xy_m"], dtype=np.float64),
        np.array(d["path_xy_m"], float).reshape(-1, 2),
        g.get("occupancy"),
        g.get("risk"),
        g.get("keep_out"),
        tuple(g.get("origin_m", (0.0, 0.0))),
        float(g.get("resolution_m", 0.1)),
        np.array(d["trail_xy_m"], float).reshape(-1, 2),
        d["bearing_rad"],
        d["view_azimuth_rad"],
        float(d["view_half_fov_rad"]),
        float(d["ground_z_m"]),
    )


def snapshot_to_json(snap: Snapshot, agent_time_s: float, extra: dict | None = None) -> bytes:
    """The telemetry message of one cycle (docs/fleet.md: "telemetry")."""
    c = snap.control
    t = snap.telemetry
    d = {
        "version": TELEMETRY_VERSION,
        "stamp_s": snap.stamp_s,
        "agent_time_s": agent_time_s,
        "frame_index": snap.frame_index,
        "cycles": snap.cycles,
        "estop_latched": bool(snap.estopped),
        "mode": snap.mode,
        "mode_status": snap.mode_status,
        "driving": bool(snap.driving),
        "tracker": _track(snap.track),
        "view": view_to_json(snap.view),
        "command": _command(snap.command),
        "measured": None
        if t is None
        else {"forward_m_s": _f(t.forward_m_s), "yaw_rate_rad_s": _f(t.yaw_rate_rad_s)},
        "link": None
        if t is None
        else {"age_s": _f(t.link_age_s), "quality": _f(t.link_quality), "faults": list(t.faults)},
        "owner": c.owner,
        "control": {
            "owner": c.owner,
            "heartbeat_age_s": _f(c.heartbeat_age_s),
            "deadman_s": _f(c.deadman_s),
            "token_required": c.token_required,
            "handovers": c.handovers,
            "authorised": list(c.authorised),
        },
        "speed_limit_m_s": snap.speed_limit_m_s,
        "cycle_s": snap.cycle_s,
        "glass_to_command_s": snap.glass_to_command_s,
        "notices": [{"number": n.number, "text": n.text, "to": n.to} for n in snap.recent],
        "vehicle": _telemetry(t),
        "nav": _nav(snap.nav),
    }
    if extra:
        d.update(extra)
    return json.dumps(d, allow_nan=False, separators=(",", ":")).encode()


def snapshot_from_json(payload: bytes, grid: dict | None = None) -> tuple[Snapshot, dict]:
    """The snapshot a telemetry message describes (frame None), and the message itself.
    ConfigError when it is not one."""
    try:
        d = json.loads(payload)
        c = d["control"]
        snap = Snapshot(
            None,
            _track_from(d["tracker"]),
            view_from_json(d["view"]),
            str(d["mode_status"]),
            bool(d["estop_latched"]),
            VelocityCommand(**{k: float(v) for k, v in d["command"].items()}),
            _telemetry_from(d["vehicle"]),
            float(d["speed_limit_m_s"]),
            float(d["cycle_s"]),
            float(d["glass_to_command_s"]),
            int(d["cycles"]),
            (),
            str(d["mode"]),
            _nav_from(d["nav"], grid),
            bool(d["driving"]),
            ControlView(
                str(c["owner"]),
                _nf(c["heartbeat_age_s"], math.inf),
                _nf(c["deadman_s"], math.inf),
                bool(c["token_required"]),
                int(c["handovers"]),
                tuple(c["authorised"]),
            ),
            tuple(Notice(int(n["number"]), str(n["text"]), str(n["to"])) for n in d["notices"]),
            float(d["stamp_s"]),
            int(d["frame_index"]),
        )
    except (ValueError, KeyError, TypeError, AttributeError) as exc:
        raise ConfigError(f"not a telemetry message: {exc!r}") from exc
    return snap, d


def info_to_json(info: SessionInfo, token_required: bool) -> bytes:
    return json.dumps(
        {
            "vehicle": info.vehicle,
            "kind": info.kind,
            "max_forward_m_s": info.max_forward_m_s,
            "commands": list(info.commands),
            "camera": info.camera.to_dict(),
            "camera_height_m": info.camera_height_m,
            "modes": list(info.modes),
            "max_residual": info.max_residual,
            "min_correlation": info.min_correlation,
            "token_required": token_required,
        }
    ).encode()


def info_from_json(payload: bytes) -> tuple[SessionInfo, bool]:
    try:
        d = json.loads(payload)
        info = SessionInfo(
            str(d["vehicle"]),
            str(d["kind"]),
            float(d["max_forward_m_s"]),
            tuple(d["commands"]),
            camera_from_dict(d["camera"]),
            float(d["camera_height_m"]),
            tuple(d["modes"]),
            float(d["max_residual"]),
            float(d["min_correlation"]),
        )
        return info, bool(d["token_required"])
    except (ValueError, KeyError, TypeError) as exc:
        raise ConfigError(f"not a session info message: {exc!r}") from exc


def map_to_npz(state) -> bytes:
    """The localiser's MapState as a compressed npz (occupancy as int8 log-odds x 16)."""
    buf = io.BytesIO()
    np.savez_compressed(
        buf,
        occupancy=np.clip(np.round(state.occupancy * 16), -127, 127).astype(np.int8),
        risk=state.risk.astype(np.float32),
        keep_out=state.keep_out,
        origin_m=np.asarray(state.origin_m, float),
        resolution_m=np.float64(state.resolution_m),
    )
    return buf.getvalue()


def map_from_npz(payload: bytes) -> dict:
    try:
        with np.load(io.BytesIO(payload), allow_pickle=False) as z:
            return {
                "occupancy": z["occupancy"].astype(np.float64) / 16.0,
                "risk": z["risk"].astype(np.float64),
                "keep_out": z["keep_out"].astype(bool),
                "origin_m": tuple(float(v) for v in z["origin_m"]),
                "resolution_m": float(z["resolution_m"]),
            }
    except (ValueError, KeyError, OSError) as exc:
        raise ConfigError(f"not a map message: {exc!r}") from exc


def jpeg(image: np.ndarray, quality: int = 80) -> bytes:
    """A picture (grey, or OpenCV's BGR like every picture below the page) as JPEG bytes."""
    ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise ConfigError("JPEG encoding failed")
    return buf.tobytes()


def unjpeg(payload: bytes) -> np.ndarray:
    """JPEG bytes as a grey or BGR picture; ConfigError when they do not decode."""
    img = cv2.imdecode(np.frombuffer(payload, np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise ConfigError("not a JPEG image")
    return img


def envelope(intent, seen_agent_s: float | None) -> bytes:
    """An intent as it travels: with the agent time of the state its operator saw."""
    return json.dumps(
        {"intent": intent_to_dict(intent), "seen_agent_s": seen_agent_s}, allow_nan=False
    ).encode()


def open_envelope(payload: bytes):
    """(intent, seen_agent_s) of an envelope; ConfigError when it is not one."""
    try:
        d = json.loads(payload)
        if not isinstance(d, dict):
            raise ConfigError("an intent envelope must be a JSON object")
        seen = d.get("seen_agent_s")
        return intent_from_dict(d.get("intent")), (None if seen is None else float(seen))
    except (UnicodeDecodeError, json.JSONDecodeError, TypeError, ValueError) as exc:
        if isinstance(exc, ConfigError):
            raise
        raise ConfigError(f"not an intent envelope: {exc}") from exc
