"""The vehicle agent: a session on the robot (camera, tracker, modes, driver, deadman,
control ownership), served over Eclipse Zenoh under omniteleop/v1/vehicles/<id>/
(app/fleet/keys.py). It keeps the vehicle safe on its own: with no console heard, the
session's deadman ends every drive, and the drivers' own watchdogs stop the vehicle.

    omniteleop agent --vehicle URL --id NAME (--zenoh-listen EP | --zenoh-connect EP)

What arrives is checked before it acts: an E-stop latches on any payload (a malformed
one too); an intent must parse, and the state its operator acted on must be younger than
its time to live (so nothing decided before a partition runs after it); a heartbeat
counts from the state its operator had seen. Everything refused is counted in the
telemetry (`agent.counters`). Publishing runs on its own thread, from the snapshots: the
control loop never waits for the network.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import threading
import time
from collections import Counter

import zenoh

from app.fleet import keys, zconfig
from app.fleet.codec import (
    info_to_json,
    jpeg,
    map_to_npz,
    open_envelope,
    snapshot_to_json,
    view_to_json,
)
from app.session.intents import EStop, Heartbeat, ReleaseControl, TakeControl
from app.session.link import LocalLink
from app.workers import join_workers
from tracking.errors import ConfigError, OmniteleopError

INTENT_TTL_S = 1.0  # an intent acting on a state older than this is refused
PANORAMA_HZ = 5.0
MAP_HZ = 1.0
JPEG_QUALITY = 75
MAX_ECHOED_OPERATORS = 8  # heartbeat round trips echoed in telemetry (newest first)
# intents that act whatever the age of what their operator saw: stopping is always safe,
# and a stale take is harmless (the drive it would end is ended by the deadman already)
AGELESS_INTENTS = (EStop, ReleaseControl, TakeControl)


class Agent:
    """One session served over a Zenoh session as vehicle `vehicle_id`."""

    def __init__(
        self,
        session,
        zsession: zenoh.Session,
        vehicle_id: str,
        panorama_hz: float = PANORAMA_HZ,
        map_hz: float = MAP_HZ,
        intent_ttl_s: float = INTENT_TTL_S,
        panorama_width: int = 1024,
    ) -> None:
        self.session = session
        self.z = zsession
        self.id = keys.check_id(vehicle_id)
        self.link = LocalLink(session, panorama_width)  # renders the panorama and the view
        self.panorama_period_s = 1.0 / panorama_hz
        self.map_period_s = 1.0 / map_hz
        self.intent_ttl_s = intent_ttl_s
        self.counters: Counter[str] = Counter()
        self._echo_lock = threading.Lock()
        self._heartbeats: dict[str, float] = {}  # operator -> its clock at sending (RTT echo)
        self._estop_echo: dict | None = None
        self._latest = None
        self._new = threading.Event()
        self._stop = threading.Event()
        self._pub = {
            n: keys.publisher(zsession, self.id, n)
            for n in ("telemetry", "panorama", "view", "map")
        }
        self._subs = [
            zsession.declare_subscriber(keys.key(self.id, "estop"), self._on_estop),
            zsession.declare_subscriber(keys.key(self.id, "intents"), self._on_intent),
            zsession.declare_subscriber(keys.key(self.id, "heartbeat"), self._on_heartbeat),
        ]
        token_required = session.control is not None and session.control.token is not None
        self._info = info_to_json(session.info, token_required)
        self._queryable = zsession.declare_queryable(keys.key(self.id, "info"), self._on_info)
        self._alive = zsession.liveliness().declare_token(keys.key(self.id, "alive"))
        self._thread = threading.Thread(target=self._publish_loop, name="agent-pub", daemon=True)
        session.readers.append(self)
        self._thread.start()

    # ------------------------------------------------------------- arriving
    def _on_estop(self, sample) -> None:
        """Any payload latches the E-stop, at once, on this thread."""
        t_ns = time.monotonic_ns()
        source, sent_ns = "fleet", None
        try:
            d = json.loads(sample.payload.to_bytes())
            if isinstance(d, dict):
                source = f"fleet: {str(d.get('operator', ''))[:64]}"
                sent_ns = d.get("sent_ns")
        except (ValueError, UnicodeDecodeError):
            self.counters["estop_malformed"] += 1  # latched all the same
        self.session.emergency_stop(source)
        self.counters["estops"] += 1
        with self._echo_lock:
            self._estop_echo = {"sent_ns": sent_ns, "latched_ns": t_ns}

    def _on_intent(self, sample) -> None:
        try:
            intent, seen = open_envelope(sample.payload.to_bytes())
        except ConfigError:
            self.counters["intents_malformed"] += 1
            return
        if isinstance(intent, Heartbeat):
            self.counters["intents_malformed"] += 1  # heartbeats have a key of their own
            return
        if seen is not None and not self._seen_ok(seen):  # not a time we ever sent
            self.counters["intents_malformed"] += 1
            return
        if not isinstance(intent, AGELESS_INTENTS) and not self._fresh(seen):
            self.counters["intents_stale"] += 1
            # told to its operator alone, so a click lost to a slow link is clicked again
            age = "unknown" if seen is None else f"{time.monotonic() - seen:.1f} s"
            self.session.notice(
                f"Not done: what you saw was {age} old (limit {self.intent_ttl_s:.1f} s); "
                "check the link and try again.",
                to=str(getattr(intent, "operator", "")),
            )
            return
        self.counters["intents"] += 1
        self.session.post(intent)

    def _on_heartbeat(self, sample) -> None:
        try:
            d = json.loads(sample.payload.to_bytes())
            op, seen = str(d["operator"]), d.get("seen_agent_s")
            seen = None if seen is None else float(seen)
            sent = float(d.get("sent_s", math.nan))
        except (ValueError, KeyError, TypeError, UnicodeDecodeError):
            self.counters["heartbeats_malformed"] += 1
            return
        if seen is None:  # a console that saw nothing of us yet feeds no deadman
            self.counters["heartbeats_blind"] += 1
            return
        if not self._seen_ok(seen):  # a state from the future would hold off the deadman
            self.counters["heartbeats_malformed"] += 1
            return
        self.session.post(Heartbeat(op, seen))
        self.counters["heartbeats"] += 1
        with self._echo_lock:
            self._heartbeats.pop(op, None)
            self._heartbeats[op] = sent
            while len(self._heartbeats) > MAX_ECHOED_OPERATORS:  # names cost nothing to make
                self._heartbeats.pop(next(iter(self._heartbeats)))

    @staticmethod
    def _seen_ok(seen_agent_s: float) -> bool:
        """A state's agent time we could have sent: finite and not in the future."""
        return math.isfinite(seen_agent_s) and seen_agent_s <= time.monotonic()

    def _fresh(self, seen_agent_s: float | None) -> bool:
        return (
            seen_agent_s is not None
            and self._seen_ok(seen_agent_s)
            and time.monotonic() - seen_agent_s <= self.intent_ttl_s
        )

    def _on_info(self, query) -> None:
        with query:
            query.reply(keys.key(self.id, "info"), self._info)

    # ------------------------------------------------------------- publishing
    def record_cycle(self, snap) -> None:
        """From the control loop: keep the newest snapshot (never blocks)."""
        self._latest = snap
        self._new.set()

    def record_intent(self, stamp_s, intent) -> None:
        pass

    def _publish_loop(self) -> None:
        next_pano = next_map = 0.0
        while not self._stop.is_set():
            if not self._new.wait(0.5):
                continue
            self._new.clear()
            snap = self._latest
            if snap is None:
                continue
            now = time.monotonic()
            try:
                self._pub["telemetry"].put(snapshot_to_json(snap, now, self._extra()))
                if now >= next_pano and snap.frame is not None:
                    # on the rate's own grid (a cycle a little early is not a skipped one)
                    next_pano = max(
                        next_pano + self.panorama_period_s, now - 0.5 * self.panorama_period_s
                    )
                    pano, view_img, view = self.link.pictures(snap)
                    att = json.dumps(
                        {
                            "stamp_s": snap.stamp_s,
                            "agent_time_s": now,
                            "frame_index": snap.frame_index,
                            "view": view_to_json(view),
                        }
                    )
                    self._pub["panorama"].put(jpeg(pano, JPEG_QUALITY), attachment=att)
                    self._pub["view"].put(jpeg(view_img, JPEG_QUALITY), attachment=att)
                if now >= next_map:
                    next_map = now + self.map_period_s
                    state = self.session.localiser.state()
                    if state is not None:
                        self._pub["map"].put(map_to_npz(state))
            except zenoh.ZError:  # the session is closing, or the link is gone: next cycle
                self.counters["publish_failed"] += 1
            except Exception as exc:  # one bad cycle (a value that will not encode) must
                # not end the telemetry for good: counted, said once, next cycle
                self.counters["publish_errors"] += 1
                if self.counters["publish_errors"] == 1:
                    print(f"omniteleop agent: a cycle not published: {exc!r}", file=sys.stderr)

    def _extra(self) -> dict:
        with self._echo_lock:
            beats = dict(self._heartbeats)
            estop = self._estop_echo
        return {
            "vehicle_id": self.id,
            "agent": {"counters": dict(self.counters)},
            "heartbeat_echo": {op: (s if math.isfinite(s) else None) for op, s in beats.items()},
            "estop_echo": estop,
        }

    def close(self) -> None:
        self._stop.set()
        self._new.set()
        join_workers(self._thread)  # (a JPEG in progress)
        if self in self.session.readers:
            self.session.readers.remove(self)
        for s in self._subs:
            s.undeclare()
        self._queryable.undeclare()
        self._alive.undeclare()


# ------------------------------------------------------------------ omniteleop agent
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="omniteleop agent",
        description="The vehicle agent: a session on the robot served over Eclipse Zenoh"
        " (docs/fleet.md).",
    )
    p.add_argument("--vehicle", default="sim://skid-steer", help="vehicle URL (%(default)s)")
    from app.cli import add_camera_arguments

    add_camera_arguments(p)
    p.add_argument("--id", required=True, help="the vehicle's name in the fleet's keys")
    zconfig.add_arguments(p, "listen, e.g. tcp/0.0.0.0:7447", "connect, e.g. tcp/router:7447")
    p.add_argument(
        "--deadman",
        type=float,
        default=1.0,
        help="s without the owner's heartbeat before a drive ends (%(default)s; longer than"
        " run's 0.5 s: the heartbeat crosses the network)",
    )
    p.add_argument("--speed-limit", type=float, default=0.5, help="m/s (%(default)s)")
    p.add_argument("--token", default=None, help="the session token (default: a new one)")
    p.add_argument(
        "--panorama-rate", type=float, default=PANORAMA_HZ, help="JPEGs per second (%(default)s)"
    )
    p.add_argument(
        "--intent-ttl",
        type=float,
        default=INTENT_TTL_S,
        help="s: an intent acting on an older state is refused (%(default)s)",
    )
    return p


def main(argv: list[str] | None = None) -> int:
    from app.cli import open_camera, wait_for_the_end
    from app.session.control import ControlGate
    from app.session.session import Session
    from drivers import open_vehicle

    args = build_parser().parse_args(argv)
    try:
        keys.check_id(args.id)
        if not (args.deadman > 0 and math.isfinite(args.deadman)):
            raise ConfigError("--deadman must be a finite number > 0 s")
        if not (args.panorama_rate > 0 and math.isfinite(args.panorama_rate)):
            raise ConfigError("--panorama-rate must be a finite number > 0")
        if not (args.intent_ttl > 0 and math.isfinite(args.intent_ttl)):
            raise ConfigError("--intent-ttl must be a finite number > 0 s")
        conf, connect = zconfig.config_from_args(args)
    except (ValueError, OmniteleopError) as exc:
        print(f"omniteleop agent: error: {exc}", file=sys.stderr)
        return 2
    url = args.vehicle
    if url.startswith("sim://") and "realtime=" not in url:
        url += ("&" if "?" in url else "?") + "realtime=1"
    try:
        vehicle = open_vehicle(url)
    except OmniteleopError as exc:
        print(f"omniteleop agent: error: {exc}", file=sys.stderr)
        return 2
    z = None
    try:
        camera = open_camera(args, vehicle)
        if camera is None:
            raise ConfigError(f"{args.vehicle} has no camera of its own: pass --camera")
        gate = ControlGate(args.deadman, token=args.token or ControlGate.new_token())
        session = Session(
            vehicle, camera, speed_limit_m_s=args.speed_limit, control=gate, name=args.id
        )
        z = zconfig.open_session(conf, connect, "omniteleop agent")
        agent = Agent(
            session, z, args.id, panorama_hz=args.panorama_rate, intent_ttl_s=args.intent_ttl
        )
        stop = threading.Event()
        loop = threading.Thread(target=session.run, args=(stop,), name="control", daemon=True)
        loop.start()
        where = zconfig.shown(args.zenoh_listen or args.zenoh_connect)
        print(f"omniteleop agent: {args.id} ({args.vehicle}) on {where}", flush=True)
        print(f"omniteleop agent: session token (needed to take control): {gate.token}", flush=True)
        wait_for_the_end(stop, loop.is_alive)
        session.emergency_stop("shutdown")
        loop.join()
        agent.close()
    except (OmniteleopError, zenoh.ZError) as exc:
        print(f"omniteleop agent: error: {exc}", file=sys.stderr)
        return 2
    finally:
        vehicle.close()
        if z is not None:
            z.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
