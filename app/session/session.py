"""The session: one control loop at the camera rate owns the vehicle.

Each cycle: read a frame, apply the operator's intents, let every mode observe, ask the
active mode for a command while a drive is on, send it (a stop when there is nothing to
do), take the scan into the map, publish a snapshot. Readers (the UI, the recorder, the
fleet's agent) read snapshots and post intents (`post`); nothing else of the session is
theirs. The one exception to "the loop acts" is the E-stop: it latches and stops the
vehicle at once from the poster's thread, and the loop sends nothing but stops until a
deliberate Resume. Control intents (take, release, heartbeat) also act at once, on the
control gate, which is lock-protected: the deadman must see a heartbeat when it comes.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace

import numpy as np

from app.modes import MODES, Applied, Cycle, IntentContext, IntentRefused, ModeServices
from app.modes.map_nav import MapParams
from app.modes.servo import ServoParams
from app.modes.waypoints import WaypointParams
from app.session.control import NO_CONTROL_GATE, ControlGate
from app.session.intents import (
    CONTROL_INTENTS,
    Cancel,
    EStop,
    FlightCommand,
    Heartbeat,
    Inbox,
    PaintArea,
    ReleaseControl,
    Resume,
    SetMode,
    SetSpeedLimit,
    TakeControl,
)
from app.session.localiser import Localiser, LocaliserParams
from app.session.snapshot import NavView, Notice, SessionInfo, Snapshot
from drivers.base import FLIGHT_COMMANDS, STOP, Vehicle, VelocityCommand
from drivers.cameras import CameraSource, Frame
from drivers.errors import CameraError
from tracking.errors import ConfigError
from tracking.frames import Pose
from tracking.template import TrackerParams
from tracking.views import ViewBank

TRAIL_STEP_M = 0.1  # the trail on the map: a point every this far
TRAIL_POINTS = 3000
POSE_HISTORY_S = 3.0  # clicks are back-projected from the pose of the frame they were made on
RECENT_NOTICES = 32  # numbered notices each snapshot carries


def check_speed_limit(v: float) -> float:
    v = float(v)
    if not math.isfinite(v) or v < 0:
        raise ConfigError(f"speed limit must be a finite number >= 0 m/s, got {v}")
    return v


class Session:
    def __init__(
        self,
        vehicle: Vehicle,
        camera: CameraSource,
        speed_limit_m_s: float = 0.5,
        servo: ServoParams | None = None,
        tracker: TrackerParams | None = None,
        bank: ViewBank | None = None,
        control: ControlGate | None = None,
        waypoints: WaypointParams | None = None,
        map_params: MapParams | None = None,
        camera_height_m: float = 0.6,
        localiser: LocaliserParams | None = None,
        name: str = "",
    ) -> None:
        self.vehicle = vehicle
        # with a gate (the console), nothing drives unless its controlling page is heard;
        # without one (headless scripts and tests) the caller is the operator
        self.control = control
        self.camera = camera
        self.inbox = Inbox()
        self._own = Inbox()  # the session's own intents (a drive ended by a handover)
        self.speed_limit_m_s = min(
            check_speed_limit(speed_limit_m_s), vehicle.capabilities.max_forward_m_s
        )
        self.localiser = Localiser(localiser or LocaliserParams())
        tracker = tracker or TrackerParams()
        services = ModeServices(
            camera.model,
            vehicle.capabilities.kind == "air",
            camera_height_m,
            self.localiser,
            bank if bank is not None else ViewBank(camera.model),
            {"servo": servo, "tracker": tracker, "waypoints": waypoints, "map": map_params},
        )
        self.modes = {name: cls.build(services) for name, cls in MODES.items()}
        self.mode = next(iter(self.modes))
        self.info = SessionInfo(
            name or type(vehicle).__name__,
            vehicle.capabilities.kind,
            vehicle.capabilities.max_forward_m_s,
            tuple(c for c in vehicle.capabilities.commands if c in FLIGHT_COMMANDS),
            camera.model,
            camera_height_m,
            tuple(self.modes),
            tracker.max_residual,
            tracker.min_correlation,
        )
        self._poses: deque[tuple[float, Pose, Frame]] = deque()  # (stamp, odometry pose, frame)
        self._trail: deque[tuple[float, float]] = deque(maxlen=TRAIL_POINTS)
        self.driving = False
        self.mode_status = "idle"
        self.cycles = 0
        self.failure: BaseException | None = None
        self._estop = threading.Event()
        self._send_lock = threading.Lock()  # E-stop and the loop's send never interleave
        self._snapshot: Snapshot | None = None
        self._snap_lock = threading.Lock()
        self._notices: list[str] = []
        self._notice_lock = threading.Lock()
        self._notice_log: deque[Notice] = deque(maxlen=1000)
        self._notice_count = 0
        self.sent: list[tuple[float, VelocityCommand]] = []  # (stamp, command), bounded
        # flight commands wait for the autopilot's answer (seconds): never in the loop
        self._flight = ThreadPoolExecutor(max_workers=1, thread_name_prefix="flight")
        # a SessionRecorder (app/recording/recorder.py) or None, and other readers (the
        # fleet's agent): each is handed every cycle's snapshot and every intent, and only
        # queues them; none may block the loop
        self._recorder = None
        self.readers: list = []
        self.camera_faults = 0

    @property
    def recorder(self):
        return self._recorder

    @recorder.setter
    def recorder(self, rec) -> None:
        """A recorder that fails to write (a full disk) stops the vehicle: the operator
        resumes once they know the session is no longer recorded."""
        self._recorder = rec
        if rec is not None:
            rec.on_error = lambda exc: self.fault(f"recording stopped: {exc}")

    def fault(self, text: str) -> None:
        """Something the session cannot go on without: the E-stop latches (safe from any
        thread), the operator is told; Resume, deliberately, clears it."""
        self.emergency_stop(text)
        self.notice(f"E-STOP: {text} (resume to drive again)")

    @property
    def estopped(self) -> bool:
        return self._estop.is_set()

    @property
    def active(self):
        """The mode the operator chose."""
        return self.modes[self.mode]

    def emergency_stop(self, source: str = "ui") -> None:
        """Latch the E-stop and stop the vehicle now; safe from any thread."""
        with self._send_lock:
            self._estop.set()
            self.vehicle.stop()

    def post(self, intent) -> None:
        """An operator's intent, from any thread. The E-stop and the control intents act
        at once; the rest wait in the inbox for the next cycle."""
        if isinstance(intent, EStop):
            self.emergency_stop(intent.source)
            if self.recorder is not None:
                self.recorder.record_intent(self._stamp(), intent)
        elif isinstance(intent, CONTROL_INTENTS):
            self._control_intent(intent)
        else:
            self.inbox.put(intent)

    def replay_intent(self, intent) -> None:
        """An intent recorded earlier, replayed: applied next cycle whoever controls now
        (app/recording/replay.py)."""
        self._own.put(intent)

    def _stamp(self) -> float:
        snap = self.snapshot
        return snap.stamp_s if snap is not None else 0.0

    # ------------------------------------------------------------------ loop
    def step(self) -> Snapshot:
        t0 = time.perf_counter()
        try:
            frame = self.camera.read()
        except (StopIteration, CameraError):
            self.vehicle.stop()
            raise
        t_frame = time.perf_counter()
        telemetry = self.vehicle.telemetry()
        self._poses.append((frame.stamp_s, telemetry.pose, frame))
        while self._poses[0][0] < frame.stamp_s - POSE_HISTORY_S:
            self._poses.popleft()
        for intent in self._own.drain():
            self._apply(intent, frame, checked=False)
        for intent in self.inbox.drain():
            self._apply(intent, frame)
        # the pose in the map frame (odometry corrected by scan matching): waypoints and
        # goals live there, so wheel slip does not carry them away
        in_map = replace(telemetry, pose=self.localiser.map_pose(telemetry.pose))
        previous = self.sent[-1][1] if self.sent else STOP
        cycle = Cycle(frame, in_map, self.speed_limit_m_s, previous)
        for mode in self.modes.values():
            mode.observe(cycle)
        cmd = STOP
        if self.estopped:
            self.mode_status = "E-STOP"
            self.driving = False
        elif self.driving and self.control is not None and not self.control.live():
            self._end_drive()
            self.notice(
                "stopped: the controlling operator's page is not heard "
                f"(no heartbeat for {self.control.deadman_s:.1f} s)"
            )
        elif self.driving:
            out = self.active.command(cycle)
            cmd, self.mode_status = out.command, out.status
            if out.done:
                self.driving = False
        with self._send_lock:
            if self.estopped:
                cmd = STOP
            sent = self.vehicle.send(cmd)
        glass_to_command_s = time.perf_counter() - t_frame
        # the map takes the scan after the command is out: mapping and scan matching cost
        # milliseconds no command should wait for (the modes steer by last cycle's map)
        self.localiser.observe(telemetry)
        self.sent.append((frame.stamp_s, sent))
        if len(self.sent) > 10000:
            del self.sent[:5000]
        self.cycles += 1
        pose = self.localiser.map_pose(telemetry.pose)  # after this cycle's scan matching
        views = {name: m.view(pose) for name, m in self.modes.items()}
        here = (pose.x_m, pose.y_m)
        if not self._trail or math.dist(self._trail[-1], here) > TRAIL_STEP_M:
            self._trail.append(here)
        servo = views["servo"]
        snap = Snapshot(
            frame,
            servo.track,
            servo.view,
            self.mode_status,
            self.estopped,
            sent,
            telemetry,
            self.speed_limit_m_s,
            time.perf_counter() - t0,
            glass_to_command_s,
            self.cycles,
            self._take_notices(),
            self.mode,
            NavView.of(
                pose,
                servo,
                views["waypoints"],
                views["map"],
                self.localiser.state(),
                np.array(self._trail).reshape(-1, 2),
            ),
            self.driving,
            self.control.view() if self.control is not None else NO_CONTROL_GATE,
            tuple(self._recent_notices()),
            frame.stamp_s,
            frame.index,
        )
        with self._snap_lock:
            self._snapshot = snap
        if self.recorder is not None:
            self.recorder.record_cycle(snap)
        for reader in self.readers:
            reader.record_cycle(snap)
        return snap

    def seen_at(self, stamp_s: float) -> tuple[Pose, Frame] | None:
        """The odometry pose and the frame of this stamp (kept POSE_HISTORY_S), or None."""
        for t, pose, frame in reversed(self._poses):
            if abs(t - stamp_s) < 1e-6:
                return pose, frame
        return None

    def run(self, stop: threading.Event) -> None:
        """Run cycles until `stop` is set or the camera ends; always leaves the vehicle stopped.

        A fault in a cycle latches the E-stop, is kept in `failure`, and ends the loop.
        """
        try:
            while not stop.is_set():
                try:
                    self.step()
                except CameraError as exc:
                    # no picture, no driving: stopped and latched; the camera is read
                    # again (a live source reopens itself), Resume drives again
                    self.camera_faults += 1
                    if not self.estopped:
                        self.fault(f"camera lost: {exc}")
                    stop.wait(0.2)
        except StopIteration:
            pass
        except Exception as exc:  # kept for the caller (the CLI exits non-zero)
            self.failure = exc
            self.notice(f"control loop stopped by a fault: {exc!r}")
        finally:
            if self.failure is not None:
                self._estop.set()
            self.vehicle.stop()

    @property
    def snapshot(self) -> Snapshot | None:
        with self._snap_lock:
            return self._snapshot

    # --------------------------------------------------------------- notices
    def notice(self, text: str, to: str = "") -> None:
        """Tell the operators (or one of them) something; safe from any thread."""
        with self._notice_lock:
            self._notices.append(text)
            self._notice_count += 1
            self._notice_log.append(Notice(self._notice_count, text, to))

    def _take_notices(self) -> tuple[str, ...]:
        with self._notice_lock:
            out = tuple(self._notices)
            self._notices.clear()
        return out

    def _recent_notices(self) -> list[Notice]:
        with self._notice_lock:
            return list(self._notice_log)[-RECENT_NOTICES:]

    def notices_since(self, seen: int) -> tuple[int, list[str]]:
        """(newest number, texts numbered above `seen`)."""
        with self._notice_lock:
            log = list(self._notice_log)
        return (log[-1].number if log else seen), [n.text for n in log if n.number > seen]

    def stop_driving(self, reason: str) -> None:
        """Ask the loop to end the current drive (not latched, unlike the E-stop)."""
        self._own.put(Cancel(reason))

    # --------------------------------------------------------------- intents
    def _control_intent(self, intent) -> None:
        gate = self.control
        if gate is None:
            return  # no gate: whoever runs the session is the operator
        op = intent.operator
        if isinstance(intent, Heartbeat):
            gate.beat(op, intent.seen_s)
        elif isinstance(intent, ReleaseControl):
            if gate.release(op):
                self.stop_driving("the controlling page closed")
        elif isinstance(intent, TakeControl):
            if intent.token:
                if not gate.authorise(op, intent.token):
                    self.notice("Wrong token.", to=op)
                    return
                self.notice("Token accepted.", to=op)
            if intent.only_if_free and gate.controller is not None:
                return
            try:
                previous = gate.take(op)
            except PermissionError as exc:
                self.notice(str(exc), to=op)
                return
            if previous is not None and previous != op:
                # the new operator did not designate the current drive: end it
                self.stop_driving("control passed to another page")
                self.notice("Another page took control: you are watching.", to=previous)

    def _apply(self, intent, frame: Frame, checked: bool = True) -> None:
        if self.recorder is not None:
            self.recorder.record_intent(frame.stamp_s, intent)
        if checked and self.control is not None and not self.control.is_controller(intent.operator):
            self.notice("You are watching: take control first.", to=intent.operator)
            return
        if isinstance(intent, EStop):
            self.emergency_stop(intent.source)
        elif isinstance(intent, Resume):
            self.vehicle.clear_faults()  # the operator's deliberate act clears driver latches
            if self.estopped:
                self._estop.clear()
                self.mode_status = "idle"
                self.notice("E-STOP released: designate a target to drive")
        elif isinstance(intent, Cancel):
            if intent.reason:
                self.notice(f"stopped: {intent.reason}")
            self._end_drive()
        elif isinstance(intent, SetSpeedLimit):
            try:
                v = check_speed_limit(intent.speed_m_s)
            except ConfigError as exc:
                self.notice(f"speed limit ignored: {exc}")
                return
            self.speed_limit_m_s = min(v, self.vehicle.capabilities.max_forward_m_s)
        elif isinstance(intent, FlightCommand):
            self._flight_command(intent)
        elif isinstance(intent, SetMode):
            self._set_mode(intent.name)
        elif isinstance(intent, PaintArea):
            try:
                n = self.localiser.paint(
                    intent.kind, (intent.x0_m, intent.y0_m), (intent.x1_m, intent.y1_m)
                )
            except ValueError as exc:
                self.notice(f"painting ignored: {exc}")
                return
            self.notice(f"{intent.kind} area painted ({n} cells)")
        else:
            self._mode_intent(intent, frame)

    def _mode_intent(self, intent, frame: Frame) -> None:
        """An intent a mode takes: the active mode's, or a notice naming the modes that
        would take it."""
        if not isinstance(intent, self.active.intents):
            takers = [n for n, m in self.modes.items() if isinstance(intent, m.intents)]
            what = type(intent).__name__
            if takers:
                self.notice(
                    f"{what} ignored: the mode is {self.mode} (switch to {' or '.join(takers)})"
                )
            else:
                self.notice(f"{what} ignored: no mode takes it")
            return
        ctx = IntentContext(frame, self.seen_at, self.localiser.map_pose)
        try:
            done: Applied = self.active.apply(intent, ctx)
        except IntentRefused as exc:
            if exc.ends_drive and self.driving:
                self.driving = False
                self.mode_status = "idle"
            self.notice(str(exc))
            return
        self.notice(done.notice)
        if done.drive:
            self.driving = not self.estopped
            self.mode_status = "driving" if self.driving else "E-STOP"

    def _end_drive(self) -> None:
        self.driving = False
        for mode in self.modes.values():
            mode.clear()
        self.mode_status = "idle"

    def _set_mode(self, name: str) -> None:
        if name not in self.modes:
            self.notice(f"unknown mode {name!r} (modes: {', '.join(self.modes)})")
            return
        if name != self.mode:
            # a mode change ends the drive in hand: the new mode starts from a click
            self._end_drive()
            self.mode = name
            self.notice(f"mode: {name}")

    def _flight_command(self, intent: FlightCommand) -> None:
        if intent.name not in FLIGHT_COMMANDS:
            self.notice(f"unknown flight command {intent.name!r}")
            return
        if intent.name not in self.vehicle.capabilities.commands:
            self.notice(f"{intent.name}: this vehicle does not take it")
            return
        if self.estopped and intent.name in ("arm", "takeoff"):
            self.notice(f"{intent.name} ignored: release the E-STOP first")
            return

        def run() -> None:
            try:
                fn = getattr(self.vehicle, intent.name)
                fn(intent.alt_m) if intent.name == "takeoff" else fn()
                self.notice(f"{intent.name}: done")
            except Exception as exc:  # refused, timed out: the operator is told
                self.notice(f"{intent.name} failed: {exc}")

        self._flight.submit(run)

    def close(self) -> None:
        self._flight.shutdown(wait=True, cancel_futures=True)
        self.vehicle.close()
        self.camera.close()
