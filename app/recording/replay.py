"""Replaying a recorded session (app/recorder.py, recorded with --record-raw): the raw
camera frames as a camera source (pause, seek, speed), the recorded telemetry as a
vehicle that goes nowhere, and the operator's intents re-posted at the frames they came
with. The session runs the tracker again on the very frames it saw, so its decisions
can be compared with the recorded ones (`retrack`).

    omniteleop replay FILE.mcap [--port 8080] [--speed 1.0]
"""

from __future__ import annotations

import base64
import bisect
import json
import math
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from app.session.intents import intent_from_dict
from drivers.base import Capabilities, Telemetry, Vehicle, VelocityCommand
from drivers.cameras.source import CameraSource, Frame, split_colour
from tracking.cameras import camera_from_dict
from tracking.errors import ConfigError
from tracking.frames import Pose


class ReplayError(ConfigError):
    """A file that cannot be replayed (not MCAP, no camera model, no raw frames)."""


@dataclass(eq=False)
class Recording:
    """What a recording holds, in frame order (stamps: the frames' clock, s)."""

    camera: object
    stamps_s: list[float]
    frames_png: list[bytes] = field(repr=False)
    telemetry: list[tuple[float, dict]] = field(repr=False)
    intents: list[tuple[float, dict]] = field(repr=False)
    tracks: list[tuple[float, dict]] = field(repr=False)
    cut_short: bool = False  # read up to a cut or a damaged record
    bad_messages: int = 0  # messages that did not decode, left out


def _records(f):
    """(topic, message) and (name, metadata) of an MCAP file, read as a stream from its
    start: a file a crash cut short (no summary, no footer) or one damaged further on
    gives up to the first record that does not read. Returns (items, cut_short)."""
    from mcap.records import Channel, Message, Metadata
    from mcap.stream_reader import StreamReader

    channels: dict[int, str] = {}
    items: list = []
    try:
        for r in StreamReader(f, skip_magic=False).records:
            if isinstance(r, Channel):
                channels[r.id] = r.topic
            elif isinstance(r, Message) and r.channel_id in channels:
                items.append(("message", channels[r.channel_id], r))
            elif isinstance(r, Metadata):
                items.append(("metadata", r.name, r))
    except Exception:  # noqa: BLE001 - a cut or a damaged record ends the readable part
        return items, True
    return items, False


def load_recording(path: str | Path) -> Recording:
    """Read a session recording; ReplayError with the reason if it cannot be replayed.

    A recording cut short by a crash (no summary) or damaged in the middle is read up to
    its last readable record (`cut_short`); a message that does not decode is counted
    (`bad_messages`) and left out."""
    p = Path(path)
    try:
        f = open(p, "rb")  # noqa: SIM115 - closed below
    except OSError as exc:
        raise ReplayError(f"cannot open {p}: {exc}") from exc
    with f:
        try:
            items, cut = _records(f)
        except Exception as exc:  # noqa: BLE001 - not even a stream of records
            raise ReplayError(f"{p} is not a readable MCAP recording: {exc}") from exc
    if not items and cut:
        raise ReplayError(f"{p} is not a readable MCAP recording")
    camera = None
    frames, telemetry, intents, tracks = [], [], [], []
    bad = 0
    for kind, name, r in items:
        try:
            if kind == "metadata":
                if name == "omniteleop.camera":
                    camera = camera_from_dict(json.loads(r.metadata["camera_json"]))
                continue
            stamp = r.publish_time / 1e9
            if name == "/camera/raw":
                d = json.loads(r.data)
                frames.append((float(d.get("stamp_s", stamp)), base64.b64decode(d["data"])))
            elif name == "/telemetry":
                telemetry.append((stamp, json.loads(r.data)))
            elif name == "/intent":
                intents.append((stamp, json.loads(r.data)))
            elif name == "/track":
                tracks.append((stamp, json.loads(r.data)))
        except (ValueError, KeyError, TypeError) as exc:
            if kind == "metadata":
                raise ReplayError(f"{p}: its camera model does not read: {exc}") from exc
            bad += 1
    if camera is None:
        raise ReplayError(f"{p} holds no camera model (not recorded by omniteleop)")
    if not frames:
        raise ReplayError(f"{p} holds no raw frames: record with --record-raw to replay")
    frames.sort(key=lambda x: x[0])
    return Recording(
        camera,
        [s for s, _ in frames],
        [b for _, b in frames],
        sorted(telemetry, key=lambda x: x[0]),
        sorted(intents, key=lambda x: x[0]),
        sorted(tracks, key=lambda x: x[0]),
        cut,
        bad,
    )


class ReplayCamera(CameraSource):
    """The recorded frames, in order. paused, speed (1.0 = as recorded; 0 = flat out)
    and seek(index) may be changed from any thread while the session reads."""

    def __init__(self, rec: Recording, speed: float = 1.0) -> None:
        self.rec = rec
        self.model = rec.camera
        self.speed = speed
        self.paused = False
        self._i = 0
        self._lock = threading.Lock()
        self._anchor: tuple[float, float] | None = None  # (wall s, stamp s)
        self._last: Frame | None = None
        self.bad_frames = 0

    def __len__(self) -> int:
        return len(self.rec.stamps_s)

    @property
    def index(self) -> int:
        return self._i

    @property
    def last_frame(self) -> Frame | None:
        """The frame read last (what the session is working on), None before the first."""
        return self._last

    def seek(self, index: int) -> None:
        with self._lock:
            self._i = max(0, min(len(self) - 1, int(index)))
            self._anchor = None

    def read(self) -> Frame:
        while True:
            held = None
            with self._lock:
                if self.paused and self._last is not None:
                    held = self._last  # the same frame again: the loop keeps cycling
                else:
                    if self._i >= len(self):
                        raise StopIteration
                    stamp = self.rec.stamps_s[self._i]
                    wait = 0.0
                    if self.speed > 0:
                        now = time.monotonic()
                        if self._anchor is None:
                            self._anchor = (now, stamp)
                        wait = self._anchor[0] + (stamp - self._anchor[1]) / self.speed - now
                    if wait <= 0:
                        png = np.frombuffer(self.rec.frames_png[self._i], np.uint8)
                        image = cv2.imdecode(png, cv2.IMREAD_UNCHANGED) if png.size else None
                        self._i += 1
                        shape = (self.model.height, self.model.width)
                        split = split_colour(image)
                        if split is None or split[0].shape != shape:
                            self.bad_frames += 1  # a damaged frame: left out, counted
                            continue
                        self._last = Frame(split[0], stamp, self._i - 1, split[1])
                        return self._last
            if held is not None:
                time.sleep(0.05)
                self._anchor = None  # resume from where it was paused
                return held
            time.sleep(min(wait, 0.05))


class ReplayVehicle(Vehicle):
    """A vehicle that goes nowhere: it takes commands (counted) and reports the
    telemetry recorded at the frame being replayed."""

    def __init__(self, rec: Recording, camera: ReplayCamera) -> None:
        super().__init__()
        self.rec = rec
        self.camera = camera
        self.kind = "replay://"
        self.capabilities = Capabilities("ground", 10.0, 10.0)
        self.commands: list[VelocityCommand] = []
        self._stamps = [s for s, _ in rec.telemetry]

    def _send(self, cmd: VelocityCommand) -> None:
        self.commands.append(cmd)
        if len(self.commands) > 10000:
            del self.commands[:5000]

    def telemetry(self) -> Telemetry:
        last = self.camera.last_frame
        stamp = last.stamp_s if last is not None else 0.0
        i = bisect.bisect_right(self._stamps, stamp + 1e-9) - 1
        if i < 0:
            return Telemetry(stamp, Pose())
        d = self.rec.telemetry[i][1]

        def num(k, default=0.0):
            v = d.get(k)
            return default if v is None else float(v)

        return Telemetry(
            stamp,
            Pose(
                num("x_m"),
                num("y_m"),
                num("z_m"),
                num("roll_rad"),
                num("pitch_rad"),
                num("yaw_rad"),
            ),
            forward_m_s=num("forward_m_s"),
            yaw_rate_rad_s=num("yaw_rate_rad_s"),
            lateral_m_s=num("lateral_m_s"),
            vertical_m_s=num("vertical_m_s"),
            battery_v=num("battery_v", math.nan),
            link_age_s=num("link_age_s"),
            mode="replay",
        )


def intent_from_record(d: dict):
    """The intent object a recorded /intent message describes, or None if it is not one
    (an unknown kind, malformed fields: counted out, the replay goes on)."""
    try:
        return intent_from_dict(d)
    except ConfigError:
        return None


class IntentFeeder:
    """Posts the recorded intents into a session's inbox when their frame comes up."""

    def __init__(self, rec: Recording) -> None:
        self.items = [(s, intent_from_record(d)) for s, d in rec.intents]
        self.items = [(s, i) for s, i in self.items if i is not None]
        self._next = 0

    def feed(self, session, stamp_s: float) -> None:
        while self._next < len(self.items) and self.items[self._next][0] <= stamp_s + 1e-9:
            session.replay_intent(self.items[self._next][1])
            self._next += 1

    def rewind(self, stamp_s: float) -> None:
        self._next = bisect.bisect_left([s for s, _ in self.items], stamp_s - 1e-9)


class ReplayingCamera(CameraSource):
    """The replay camera with the intent feeder in front: each frame read first posts
    the intents that came with it, so the session applies them to that very frame."""

    def __init__(self, camera: ReplayCamera, feeder: IntentFeeder, session_ref: list) -> None:
        self.camera = camera
        self.model = camera.model
        self.feeder = feeder
        self._session = session_ref

    def read(self) -> Frame:
        frame = self.camera.read()
        if self._session and not self.camera.paused:
            self.feeder.feed(self._session[0], frame.stamp_s)
        return frame


def retrack(path: str | Path) -> tuple[list[tuple[float, dict]], list[tuple[float, dict]]]:
    """Run the session again on a recording, flat out, with its intents; returns
    (recorded tracks, re-run tracks), each [(stamp, track dict)] as the recorder writes."""
    from app.recording.recorder import track_record
    from app.session.session import Session

    rec = load_recording(path)
    camera = ReplayCamera(rec, speed=0.0)
    ref: list = []
    source = ReplayingCamera(camera, IntentFeeder(rec), ref)
    vehicle = ReplayVehicle(rec, camera)
    session = Session(vehicle, source)
    ref.append(session)
    out = []
    try:
        while True:
            try:
                snap = session.step()
            except StopIteration:
                break
            if snap.track is not None:
                out.append((snap.frame.stamp_s, json.loads(json.dumps(track_record(snap.track)))))
    finally:
        session.close()
        vehicle.close()
    return rec.tracks, out


def main(argv: list[str]) -> int:
    """omniteleop replay FILE.mcap: the recording in the console, with pause, seek and speed."""
    import argparse

    from app.cli import serve_session
    from app.console.page import OperatorUI, console_gate
    from app.session.control import DEFAULT_DEADMAN_S
    from app.session.link import LocalLink
    from app.session.session import Session

    ap = argparse.ArgumentParser(prog="omniteleop replay", description=main.__doc__)
    ap.add_argument("file", help="a recording made with --record FILE.mcap --record-raw")
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=int, default=8080)
    ap.add_argument("--speed", type=float, default=1.0, help="1 = as recorded, 0 = flat out")
    args = ap.parse_args(argv)
    if not args.speed >= 0:
        raise ReplayError("--speed must be >= 0")
    rec = load_recording(args.file)
    camera = ReplayCamera(rec, speed=args.speed)
    ref: list = []
    feeder = IntentFeeder(rec)
    vehicle = ReplayVehicle(rec, camera)
    gate = console_gate(args.host, DEFAULT_DEADMAN_S)
    session = Session(vehicle, ReplayingCamera(camera, feeder, ref), control=gate, name=args.file)
    ref.append(session)
    ui = OperatorUI(LocalLink(session), host=args.host, port=args.port)
    add_replay_controls(ui.server.gui, camera, feeder)
    try:
        serve_session(
            session, ui, [f"omniteleop replay: {args.file} ({len(camera)} frames) — open {ui.url}"]
        )
    finally:
        vehicle.close()
    return 0


def add_replay_controls(gui, camera: ReplayCamera, feeder: IntentFeeder) -> None:
    """Pause, seek and speed in a "Replay" folder of the page."""
    with gui.add_folder("Replay"):
        pause = gui.add_checkbox("Pause", False)
        seek = gui.add_slider("Frame", min=0, max=max(1, len(camera) - 1), step=1, initial_value=0)
        speed = gui.add_dropdown(
            "Speed", ("0.25", "0.5", "1", "2", "4", "as fast as it goes"), initial_value="1"
        )

    @pause.on_update
    def _(_event) -> None:
        camera.paused = bool(pause.value)

    @seek.on_update
    def _(_event) -> None:  # the operator moved it: go there, with that frame's intents
        camera.seek(int(seek.value))
        feeder.rewind(camera.rec.stamps_s[camera.index])

    @speed.on_update
    def _(_event) -> None:
        camera.speed = 0.0 if speed.value.startswith("as fast") else float(speed.value)
