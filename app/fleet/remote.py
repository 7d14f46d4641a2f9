"""A vehicle's session seen from a console, over Zenoh: the same SessionLink the console's
page uses in one process (app/session/link.py), fed by the agent's keys.

Snapshots come from the telemetry (the map from its own key), the pictures from the
agent's JPEGs; intents go out in envelopes that carry the agent time of the newest
state this console had seen, heartbeats likewise, the E-stop on its own key first of
all. What does not parse is counted and dropped. When the telemetry stops, the snapshot
says so in its status ("link lost"), and the page keeps drawing the last state.
"""

from __future__ import annotations

import dataclasses
import json
import threading
import time
from collections import Counter

import numpy as np
import zenoh

from app.fleet import keys
from app.fleet.codec import (
    envelope,
    info_from_json,
    map_from_npz,
    snapshot_from_json,
    unjpeg,
    view_from_json,
)
from app.session.intents import EStop, Heartbeat
from app.session.link import DEFAULT_VIEW
from app.session.snapshot import SessionInfo, Snapshot
from tracking.errors import ConfigError, OmniteleopError
from tracking.views import Panorama, VirtualView

STALE_S = 1.0  # telemetry older than this: the link is shown lost


class VehicleUnreachable(OmniteleopError, TimeoutError):
    """No agent answered for this vehicle."""


def fetch_info(z: zenoh.Session, vehicle_id: str, timeout_s: float = 10.0):
    """(SessionInfo, token_required) of a vehicle, asked of its agent; waits up to
    timeout_s for one to answer."""
    deadline = time.monotonic() + timeout_s
    while True:
        for reply in z.get(keys.key(vehicle_id, "info"), timeout=min(2.0, timeout_s)):
            if reply.ok is not None:
                return info_from_json(reply.ok.payload.to_bytes())
        if time.monotonic() >= deadline:
            raise VehicleUnreachable(f"no agent answered for vehicle {vehicle_id!r}")
        time.sleep(0.2)


class RemoteLink:
    """A vehicle's session through its agent's keys (see the module's docstring)."""

    gated = True

    def __init__(
        self,
        z: zenoh.Session,
        vehicle_id: str,
        panorama_width: int = 1024,
        info: tuple[SessionInfo, bool] | None = None,
        console: str = "console",
    ) -> None:
        self.z = z
        self.console = console  # this console's operators are "<console>/page-N"
        self.id = keys.check_id(vehicle_id)
        self.info, self.control_token_required = info or fetch_info(z, vehicle_id)
        self.panorama = Panorama(self.info.camera, panorama_width)
        self.counters: Counter[str] = Counter()
        self.bytes_in: Counter[str] = Counter()
        self._lock = threading.Lock()
        self._snap: Snapshot | None = None
        self._msg: dict = {}
        self._received_s = -1e18
        self._grid: dict | None = None
        self._images: dict[str, tuple[bytes, dict, int]] = {}
        self._decoded: dict[str, tuple[int, np.ndarray]] = {}
        self._rtt_s: float | None = None
        self._pub = {n: keys.publisher(z, self.id, n) for n in ("estop", "intents", "heartbeat")}
        self._subs = [
            z.declare_subscriber(keys.key(self.id, "telemetry"), self._on_telemetry),
            z.declare_subscriber(keys.key(self.id, "map"), self._on_map),
            z.declare_subscriber(keys.key(self.id, "panorama"), self._on_image),
            z.declare_subscriber(keys.key(self.id, "view"), self._on_image),
        ]

    # ------------------------------------------------------------- arriving
    def _on_telemetry(self, sample) -> None:
        payload = sample.payload.to_bytes()
        self.bytes_in["telemetry"] += len(payload)
        try:
            snap, msg = snapshot_from_json(payload, self._grid)
        except ConfigError:
            self.counters["telemetry_malformed"] += 1
            return
        now = time.monotonic()
        with self._lock:
            if self._snap is not None and snap.cycles > self._snap.cycles + 1:
                self.counters["telemetry_missed"] += snap.cycles - self._snap.cycles - 1
            self._snap, self._msg, self._received_s = snap, msg, now
            # the round trip of this console's heartbeats: sent here, echoed by the agent
            echoes = msg.get("heartbeat_echo") or {}
            mine = [v for op, v in echoes.items() if op.startswith(self.console + "/") and v]
            if mine:
                self._rtt_s = now - max(mine)
        self.counters["telemetry"] += 1

    def _on_map(self, sample) -> None:
        payload = sample.payload.to_bytes()
        self.bytes_in["map"] += len(payload)
        try:
            self._grid = map_from_npz(payload)
            self.counters["map"] += 1
        except ConfigError:
            self.counters["map_malformed"] += 1

    def _on_image(self, sample) -> None:
        name = str(sample.key_expr).rsplit("/", 1)[-1]
        payload = sample.payload.to_bytes()
        self.bytes_in[name] += len(payload)
        try:
            att = json.loads(sample.attachment.to_bytes()) if sample.attachment else {}
            if not isinstance(att, dict):
                raise ValueError("attachment")
        except (ValueError, UnicodeDecodeError):
            self.counters[f"{name}_malformed"] += 1
            return
        with self._lock:
            self.counters[name] += 1
            self._images[name] = (payload, att, self.counters[name])

    # ------------------------------------------------------------- the link
    def message(self) -> dict:
        """The newest telemetry message, as sent."""
        with self._lock:
            return dict(self._msg)

    def age_s(self) -> float:
        """Seconds since the newest telemetry arrived."""
        with self._lock:
            return time.monotonic() - self._received_s

    def snapshot(self) -> Snapshot | None:
        with self._lock:
            snap, grid, age = self._snap, self._grid, time.monotonic() - self._received_s
        if snap is None:
            return None
        if grid is not None and snap.nav is not None and snap.nav.occupancy is None:
            snap = dataclasses.replace(
                snap,
                nav=dataclasses.replace(
                    snap.nav,
                    occupancy=grid["occupancy"],
                    risk=grid["risk"],
                    keep_out=grid["keep_out"],
                    grid_origin_m=grid["origin_m"],
                    grid_resolution_m=grid["resolution_m"],
                ),
            )
        if age > STALE_S:
            snap = dataclasses.replace(
                snap, mode_status=f"link lost: no telemetry for {age:.1f} s", driving=False
            )
        return snap

    def _seen_agent_s(self) -> float | None:
        with self._lock:
            return self._msg.get("agent_time_s")

    def post(self, intent) -> None:
        """The E-stop on its own key (blocking, express, first of all); heartbeats on
        theirs; every other intent in an envelope with the agent time of the newest
        state seen here, which the agent checks against the intent's time to live."""
        try:
            if isinstance(intent, EStop):
                body = {"source": intent.source, "operator": intent.operator}
                body["sent_ns"] = time.monotonic_ns()
                self._pub["estop"].put(json.dumps(body))
            elif isinstance(intent, Heartbeat):
                body = {
                    "operator": intent.operator,
                    "seen_agent_s": self._seen_agent_s(),
                    "sent_s": time.monotonic(),
                }
                self._pub["heartbeat"].put(json.dumps(body))
            else:
                self._pub["intents"].put(envelope(intent, self._seen_agent_s()))
        except zenoh.ZError:  # the session is closing: nothing more goes out
            self.counters["post_failed"] += 1

    def pictures(self, snap: Snapshot) -> tuple[np.ndarray, np.ndarray, VirtualView]:
        pano = self._picture("panorama", (self.panorama.height, self.panorama.width))
        view = self._view_of() or DEFAULT_VIEW
        img = self._picture("view", (view.height, view.width))
        return pano, img, view

    def _view_of(self) -> VirtualView | None:
        with self._lock:
            att = self._images.get("view", (b"", {}, 0))[1]
        try:
            return view_from_json(att.get("view"))
        except (KeyError, TypeError, ValueError):
            return None

    def _picture(self, name: str, shape) -> np.ndarray:
        with self._lock:
            payload, _, key = self._images.get(name, (b"", {}, 0))
        cached = self._decoded.get(name)
        if cached is not None and cached[0] == key:
            return cached[1]
        try:
            img = unjpeg(payload) if payload else np.zeros(shape, np.uint8)
        except ConfigError:
            self.counters[f"{name}_malformed"] += 1
            img = np.zeros(shape, np.uint8)
        self._decoded[name] = (key, img)
        return img

    def raw(self, snap: Snapshot) -> np.ndarray | None:
        return None  # the raw camera image stays on the robot

    def frame_age_s(self) -> float | None:
        """How old the panorama shown is, in the agent's time, estimated from the newest
        telemetry (no synchronised clocks needed)."""
        with self._lock:
            att = self._images.get("panorama", (b"", {}, 0))[1]
            msg, received = self._msg, self._received_s
        if "agent_time_s" not in att or "agent_time_s" not in msg:
            return None
        agent_now = msg["agent_time_s"] + (time.monotonic() - received)
        return agent_now - float(att["agent_time_s"])

    def status_line(self) -> str:
        """The link's health for the operator: frame age, heartbeat round trip, the share
        of telemetry messages that arrived."""
        age = self.frame_age_s()
        with self._lock:
            rtt = self._rtt_s
        got, missed = self.counters["telemetry"], self.counters["telemetry_missed"]
        quality = got / (got + missed) if got + missed else 0.0
        parts = [
            f"link to {self.id}: frame age {age * 1000:.0f} ms"
            if age is not None
            else f"link to {self.id}: no picture yet",
            f"round trip {rtt * 1000:.0f} ms" if rtt is not None else "round trip —",
            f"telemetry {quality:.0%}",
        ]
        return " · ".join(parts)

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()
