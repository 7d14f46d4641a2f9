"""Session recording to MCAP (open it in Foxglove): the panorama as JPEG at a chosen
rate, the raw camera frames optionally (PNG), and every cycle's command, telemetry,
tracker state and session state, the operator's intents and the notices, as JSON with
JSON schemas (images as foxglove.CompressedImage, notices as foxglove.Log).

The control loop only hands snapshots to a queue; a thread of its own encodes and
writes them, so a slow disk never delays a command. The file is written in small
chunks, finished at least every flush_s seconds, so a crash loses at most that much; if
the queue overflows, cycles are dropped and counted, never the loop blocked.

Times: log_time is the wall clock when recorded (ns since the Unix epoch); publish_time
is the frame's stamp (the driver's clock, ns).
"""

from __future__ import annotations

import base64
import dataclasses
import json
import math
import queue
import threading
import time
from pathlib import Path

import cv2
import numpy as np
from mcap.writer import CompressionType, Writer

from app.session.intents import intent_to_dict
from app.session.snapshot import Snapshot
from tracking.views import Panorama

TIME_SCHEMA = {
    "type": "object",
    "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}},
}
IMAGE_SCHEMA = {
    "title": "foxglove.CompressedImage",
    "type": "object",
    "properties": {
        "timestamp": TIME_SCHEMA,
        "frame_id": {"type": "string"},
        "data": {"type": "string", "contentEncoding": "base64"},
        "format": {"type": "string"},
    },
}
LOG_SCHEMA = {
    "title": "foxglove.Log",
    "type": "object",
    "properties": {
        "timestamp": TIME_SCHEMA,
        "level": {"type": "integer"},
        "message": {"type": "string"},
        "name": {"type": "string"},
        "file": {"type": "string"},
        "line": {"type": "integer"},
    },
}


def _object_schema(title: str, fields: dict[str, str]) -> dict:
    return {
        "title": title,
        "type": "object",
        "properties": {k: {"type": [v, "null"]} for k, v in fields.items()},
    }


COMMAND_SCHEMA = _object_schema(
    "omniteleop.VelocityCommand",
    {k: "number" for k in ("forward_m_s", "lateral_m_s", "vertical_m_s", "yaw_rate_rad_s")},
)
TELEMETRY_SCHEMA = _object_schema(
    "omniteleop.Telemetry",
    {
        **{
            k: "number"
            for k in (
                "stamp_s",
                "x_m",
                "y_m",
                "z_m",
                "roll_rad",
                "pitch_rad",
                "yaw_rad",
                "forward_m_s",
                "yaw_rate_rad_s",
                "lateral_m_s",
                "vertical_m_s",
                "battery_v",
                "link_age_s",
                "link_quality",
            )
        },
        "armed": "boolean",
        "mode": "string",
        "faults": "array",
        "counters": "object",
    },
)
TRACK_SCHEMA = _object_schema(
    "omniteleop.TrackState",
    {
        "status": "string",
        **{
            k: "number"
            for k in (
                "stamp_s",
                "azimuth_rad",
                "elevation_rad",
                "residual",
                "correlation",
                "template_width_px",
                "template_height_px",
                "subtended_rad",
            )
        },
    },
)
SESSION_SCHEMA = _object_schema(
    "omniteleop.Session",
    {
        "mode_status": "string",
        "estopped": "boolean",
        "speed_limit_m_s": "number",
        "cycle_s": "number",
        "glass_to_command_s": "number",
        "cycles": "integer",
    },
)
INTENT_SCHEMA = _object_schema("omniteleop.Intent", {"kind": "string", "fields": "object"})


def _finite(v):
    """JSON has no NaN or infinity: null for them."""
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def track_record(tr) -> dict:
    """A TrackState as the /track channel holds it (the replay compares these)."""
    return {
        "status": tr.status,
        "stamp_s": _finite(float(tr.stamp_s)),
        "azimuth_rad": _finite(float(tr.azimuth_rad)),
        "elevation_rad": _finite(float(tr.elevation_rad)),
        "residual": _finite(float(tr.residual)),
        "correlation": _finite(float(tr.correlation)),
        "template_width_px": _finite(float(tr.template_size_px[0])),
        "template_height_px": _finite(float(tr.template_size_px[1])),
        "subtended_rad": _finite(float(tr.subtended_rad)),
    }


def _ns(t_s: float) -> int:
    return int(round(t_s * 1e9))


def _stamp(t_s: float) -> dict:
    ns = _ns(t_s)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


class SessionRecorder:
    """Records a session to `path` (.mcap). Feed it with record_cycle (each loop cycle's
    snapshot), record_intent and close(); all three are cheap for the caller."""

    def __init__(
        self,
        path: str | Path,
        panorama: Panorama | None = None,
        image_rate_hz: float = 5.0,
        raw: bool = False,
        flush_s: float = 0.5,
        queue_max: int = 512,
        jpeg_quality: int = 80,
        camera_model=None,
    ) -> None:
        if image_rate_hz <= 0 or flush_s <= 0:
            raise ValueError("image_rate_hz and flush_s must be > 0")
        self.path = Path(path)
        self.panorama = panorama
        self.image_period_s = 1.0 / image_rate_hz
        self.raw = raw
        self.flush_s = flush_s
        self.jpeg_quality = jpeg_quality
        self._file = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        self._writer = Writer(self._file, chunk_size=256 * 1024, compression=CompressionType.NONE)
        self._writer.start(profile="", library="omniteleop")
        self._channels: dict[str, int] = {}
        for topic, schema in (
            ("/camera/panorama", IMAGE_SCHEMA),
            ("/camera/raw", IMAGE_SCHEMA),
            ("/command", COMMAND_SCHEMA),
            ("/telemetry", TELEMETRY_SCHEMA),
            ("/track", TRACK_SCHEMA),
            ("/session", SESSION_SCHEMA),
            ("/intent", INTENT_SCHEMA),
            ("/notice", LOG_SCHEMA),
        ):
            sid = self._writer.register_schema(
                schema["title"], "jsonschema", json.dumps(schema).encode()
            )
            self._channels[topic] = self._writer.register_channel(topic, "json", sid)
        if camera_model is not None:  # what a replay needs to run the tracker again
            self._writer.add_metadata(
                "omniteleop.camera", {"camera_json": json.dumps(camera_model.to_dict())}
            )
        self._queue: queue.Queue = queue.Queue(maxsize=queue_max)
        self._last_image_s = -math.inf
        self._pano_buf: np.ndarray | None = None
        self.dropped = 0
        self.messages = 0
        self.error: Exception | None = None
        # told once, from the writer's thread, when writing fails (a full disk): the
        # session stops the vehicle; nothing more is written after
        self.on_error = None
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="recorder", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------- the caller's side
    def record_cycle(self, snap: Snapshot) -> None:
        self._put(("cycle", time.time(), snap))

    def record_intent(self, stamp_s: float, intent) -> None:
        self._put(("intent", time.time(), (stamp_s, intent)))

    def _put(self, item) -> None:
        if self._closed:
            return
        try:
            self._queue.put_nowait(item)
        except queue.Full:
            self.dropped += 1

    def close(self) -> None:
        """Write what is queued, finish the file (summary, footer) and close it."""
        if self._closed:
            return
        self._closed = True
        self._queue.put(("stop", 0.0, None))
        self._thread.join(timeout=10)
        try:
            if self.error is None:
                self._writer.finish()
        except OSError as exc:  # the summary did not fit either: the chunks are kept
            self.error = exc
        finally:
            try:
                self._file.close()
            except OSError:  # what the disk would not take is lost; the rest reads back
                pass

    # ------------------------------------------------------------- the writer's side
    def _run(self) -> None:
        last_flush = time.monotonic()
        while True:
            try:
                kind, wall_s, item = self._queue.get(timeout=self.flush_s)
            except queue.Empty:
                kind = None
            if kind == "stop":
                return
            try:
                if kind == "cycle":
                    self._write_cycle(wall_s, item)
                elif kind == "intent":
                    self._write_intent(wall_s, *item)
                if time.monotonic() - last_flush >= self.flush_s:
                    self._writer.flush()  # finishes the chunk: a crash loses at most this
                    last_flush = time.monotonic()
            except Exception as exc:  # noqa: BLE001 - a full disk must not stop the loop
                self.dropped += 1
                if self.error is None:
                    self.error = exc
                    if self.on_error is not None:
                        self.on_error(exc)
                self._drain_failed()
                return

    def _drain_failed(self) -> None:
        """After a failed write: take what keeps coming (counted as dropped) until stop."""
        while True:
            kind, _, _ = self._queue.get()
            if kind == "stop":
                return
            self.dropped += 1

    def _add(self, topic: str, wall_s: float, stamp_s: float, payload: dict) -> None:
        data = json.dumps(payload, allow_nan=False).encode()
        self._writer.add_message(self._channels[topic], _ns(wall_s), data, _ns(stamp_s))
        self.messages += 1

    def _image(self, topic, wall_s, stamp_s, image, fmt, frame_id, exact: bool = False) -> None:
        if fmt == "jpeg":
            ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
        else:
            ok, buf = cv2.imencode(".png", image, [cv2.IMWRITE_PNG_COMPRESSION, 1])
        if not ok:
            raise ValueError(f"cannot encode a {image.shape} image as {fmt}")
        self._add(
            topic,
            wall_s,
            stamp_s,
            {
                "timestamp": _stamp(stamp_s),
                "frame_id": frame_id,
                "format": fmt,
                "data": base64.b64encode(buf.tobytes()).decode(),
                # the stamp as the tracker had it (publish_time is rounded to ns)
                **({"stamp_s": stamp_s} if exact else {}),
            },
        )

    def _write_cycle(self, wall_s: float, snap: Snapshot) -> None:
        stamp = snap.frame.stamp_s
        if stamp - self._last_image_s >= self.image_period_s - 1e-9:
            self._last_image_s = stamp
            if self.panorama is not None:
                self._pano_buf = self.panorama.render(snap.frame.picture, self._pano_buf)
                self._image("/camera/panorama", wall_s, stamp, self._pano_buf, "jpeg", "panorama")
        if self.raw:  # every frame, lossless: what a replay re-tracks
            self._image("/camera/raw", wall_s, stamp, snap.frame.picture, "png", "camera", True)
        self._add(
            "/command",
            wall_s,
            stamp,
            {k: _finite(v) for k, v in dataclasses.asdict(snap.command).items()},
        )
        t = snap.telemetry
        if t is not None:
            p = t.pose
            self._add(
                "/telemetry",
                wall_s,
                stamp,
                {
                    "stamp_s": _finite(t.stamp_s),
                    **dataclasses.asdict(p),  # x_m, y_m, z_m, roll_rad, pitch_rad, yaw_rad
                    "forward_m_s": _finite(t.forward_m_s),
                    "yaw_rate_rad_s": _finite(t.yaw_rate_rad_s),
                    "lateral_m_s": _finite(t.lateral_m_s),
                    "vertical_m_s": _finite(t.vertical_m_s),
                    "battery_v": _finite(t.battery_v),
                    "link_age_s": _finite(t.link_age_s),
                    "link_quality": _finite(t.link_quality),
                    "armed": t.armed,
                    "mode": t.mode,
                    "faults": list(t.faults),
                    "counters": dict(t.counters),
                },
            )
        if snap.track is not None:
            self._add("/track", wall_s, stamp, track_record(snap.track))
        self._add(
            "/session",
            wall_s,
            stamp,
            {
                "mode_status": snap.mode_status,
                "estopped": snap.estopped,
                "speed_limit_m_s": _finite(snap.speed_limit_m_s),
                "cycle_s": _finite(snap.cycle_s),
                "glass_to_command_s": _finite(snap.glass_to_command_s),
                "cycles": snap.cycles,
            },
        )
        for text in snap.notices:
            self._add(
                "/notice",
                wall_s,
                stamp,
                {
                    "timestamp": _stamp(stamp),
                    "level": 2,
                    "message": text,
                    "name": "session",
                    "file": "",
                    "line": 0,
                },
            )

    def _write_intent(self, wall_s: float, stamp_s: float, intent) -> None:
        self._add("/intent", wall_s, stamp_s, intent_to_dict(intent, redact_token=True))
