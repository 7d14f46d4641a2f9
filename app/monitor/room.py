"""The monitor room: a fixed camera watches an arm; the page shows the camera image with
the fitted wireframe, the recovered joint angles over time, the envelope and the fault
log; leaving the envelope stops the machine, and the operator may send it to the
recovery position (the last consistent state inside the envelope) once they choose to.

By default the simulated arm (drivers/sim/arm.py) is the machine and the camera; a real
camera beside a real arm comes in as a CameraWatch (app/arm_watch.py). Either way the
camera's pose is calibrated at start-up from the chessboard on the table, and the tracker
uses the calibrated camera, not the simulator's.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque

import cv2
import numpy as np
import viser.transforms as vtf
import viser.uplot as uplot

from app.monitor.envelope import Envelope, EnvelopeMonitor, MonitorState, StopAll, VehicleStop
from app.monitor.watch import SimulatedWatch
from app.web.page import Page
from app.workers import join_workers
from drivers.errors import CameraError
from drivers.sim.arm import arm_rig
from tracking.arm.model import ArmModel, link_transforms
from tracking.arm.tracker import ArmEstimate, ArmTracker

PLOT_S = 20.0  # seconds of joint angles shown
COLOURS = {"tracking": (40, 200, 40), "uncertain": (255, 160, 0), "fault": (230, 30, 30)}


class MonitorRoom:
    """Runs the watched arm, the camera and the tracker on one thread at rate_hz (the
    simulator's clock is the wall clock) and serves the page. `watch` is what is
    watched (app/arm_watch.py); by default the simulated arm of seed, duration_s and
    excursions."""

    def __init__(
        self,
        model: ArmModel,
        seed: int = 0,
        duration_s: float = 120.0,
        excursions: int = 2,
        host: str = "127.0.0.1",
        port: int = 8082,
        rate_hz: float = 15.0,
        stop_vehicle=None,
        watch=None,
    ) -> None:
        self.model = model
        self.envelope = Envelope.from_model(model)
        if watch is None:
            watch = SimulatedWatch(
                arm_rig(
                    model,
                    seed,
                    duration_s,
                    excursions,
                    inside=lambda q: self.envelope.contains(model, q, math.radians(3), 0.03),
                )
            )
        self.watch = watch
        self.arm, self.camera = watch.arm, watch.camera  # the camera calibrated at start-up
        self.tracker = ArmTracker(model, self.camera)
        # a fault stops the arm (when the room drives it) and, when one is attached, a
        # vehicle on its drive bus
        self.stop_vehicle = stop_vehicle
        parts = [m for m in (self.arm, stop_vehicle and VehicleStop(stop_vehicle)) if m]
        machine = None if not parts else parts[0] if len(parts) == 1 else StopAll(*parts)
        self.monitor = EnvelopeMonitor(model, self.envelope, machine=machine)
        self.ended = False  # a recording watched to its end
        self.rate_hz = rate_hz
        self._lock = threading.Lock()
        self._history: deque[tuple[float, np.ndarray, np.ndarray]] = deque(
            maxlen=int(PLOT_S * rate_hz)
        )
        self._image: np.ndarray | None = None
        self._estimate: ArmEstimate | None = None
        self._truth: np.ndarray | None = None
        self._t0 = time.monotonic()
        self._stop = threading.Event()
        self.frames = 0
        self.errors = 0
        self._motion_changed = threading.Event()
        self.frames_shown = 0
        self.log: list[str] = []
        # the loopback interface only
        self.page = Page("monitor room", host, port, control_width="large")
        self.server, self.url = self.page.server, self.page.url
        self._build()
        self._thread = threading.Thread(target=self._loop, name="monitor-room", daemon=True)
        self._drawer = threading.Thread(target=self._draw_loop, name="monitor-draw", daemon=True)

    # ---------------------------------------------------------------- page
    def _build(self) -> None:
        g = self.server.gui
        cam = self.camera
        self.image = g.add_image(
            np.zeros((cam.height, cam.width, 3), np.uint8),
            label="camera",
            format="jpeg",
            jpeg_quality=80,
        )
        self.status = g.add_markdown("starting…")
        self.angles = g.add_markdown("")
        names = [j.name for j in self.model.joints]
        empty = tuple(np.zeros(0) for _ in range(len(names) + 1))
        self.plot = g.add_uplot(
            empty,
            (uplot.Series(label="t (s)"),)
            + tuple(
                uplot.Series(label=f"{n} (°)", stroke=c, width=2)
                for n, c in zip(names, ("#1f77b4", "#2ca02c", "#d62728"), strict=False)
            ),
            title="joint angles",
            scales={"x": uplot.Scale(time=False, auto=True), "y": uplot.Scale(auto=True)},
            aspect=2.0,
        )
        self.stop_button = g.add_button("STOP the arm", color="red")
        self.ack_button = g.add_button("Acknowledge fault")
        self.recover_button = g.add_button("Go to the recovery position")
        self.stop_button.on_click(lambda _: self.stop_arm("operator"))
        self.ack_button.on_click(lambda _: self.acknowledge())
        self.recover_button.on_click(lambda _: self.go_to_recovery())
        lim = self.envelope.joint_limits_rad
        lo, hi = self.envelope.keep_in_lo_m, self.envelope.keep_in_hi_m
        rows = "\n".join(
            f"| {j.name} | {math.degrees(a):.0f}° | {math.degrees(b):.0f}° |"
            for j, (a, b) in zip(self.model.joints, lim, strict=True)
        )
        g.add_markdown(
            "**Envelope**\n\n| joint | low | high |\n|---|---|---|\n"
            + rows
            + f"\n\nend effector in x {lo[0]:.2f}..{hi[0]:.2f}, y {lo[1]:.2f}..{hi[1]:.2f},"
            f" z {lo[2]:.2f}..{hi[2]:.2f} m"
        )
        self.fault_log = g.add_markdown("**Fault log**\n\nno faults")
        self._build_scene()

    def _build_scene(self) -> None:
        """The arm in 3D: the estimate (orange; red in a fault) over the truth (grey),
        the keep-in box and the calibrated camera."""
        sc = self.server.scene
        sc.set_up_direction("+z")
        sc.add_grid("/table", 1.6, 1.6, cell_size=0.1)
        lo, hi = self.envelope.keep_in_lo_m, self.envelope.keep_in_hi_m
        sc.add_box(
            "/keep_in",
            (60, 160, 255),
            tuple(hi - lo),
            wireframe=True,
            position=tuple((lo + hi) / 2),
        )
        self._links_est, self._links_true = [], []
        kinds = [(self._links_est, "estimate", (255, 140, 0), None)]
        if self.watch.has_truth:
            kinds.insert(0, (self._links_true, "truth", (170, 170, 170), 0.35))
        for k, solid in enumerate(self.model.solids):
            tris = np.array(
                [(f[0], f[i], f[i + 1]) for f in solid.faces for i in range(1, len(f) - 1)]
            )
            for store, name, colour, opacity in kinds:
                store.append(
                    sc.add_mesh_simple(
                        f"/arm/{name}/{k}",
                        solid.vertices_m,
                        tris,
                        color=colour,
                        opacity=opacity,
                        flat_shading=True,
                    )
                )
        T = np.linalg.inv(self.camera.T_cam_base)  # base <- camera
        cam = self.camera
        sc.add_camera_frustum(
            "/camera",
            2 * math.atan(cam.height / 2 / cam.K[1, 1]),
            cam.width / cam.height,
            scale=0.15,
            color=(20, 20, 20),
            wxyz=vtf.SO3.from_matrix(T[:3, :3]).wxyz,
            position=tuple(T[:3, 3]),
        )

    def _draw_arm(self, handles, joints_rad, colour=None) -> None:
        T = link_transforms(self.model, joints_rad)
        for h, Tk in zip(handles, T, strict=True):
            h.wxyz = vtf.SO3.from_matrix(Tk[:3, :3]).wxyz
            h.position = tuple(Tk[:3, 3])
            if colour is not None:
                h.color = colour

    # ---------------------------------------------------------------- operator
    def now(self) -> float:
        return time.monotonic() - self._t0

    def stop_arm(self, why: str) -> None:
        """Stop the arm now (from any thread); the tracker hears of it on its next frame."""
        if self.monitor.machine is None:
            self._say(f"{self.now():.1f} s: STOP pressed, but no machine is attached to stop")
            return
        self.monitor.machine.stop(self.now())
        if self.arm is not None:  # the watched arm itself stopped: its motion changed
            self._motion_changed.set()
        what = "arm" if self.arm is not None else "machine"
        self._say(f"{self.now():.1f} s: {what} stopped ({why})")

    def acknowledge(self) -> bool:
        ok = self.monitor.acknowledge()
        self._say(
            f"{self.now():.1f} s: fault acknowledged"
            if ok
            else f"{self.now():.1f} s: cannot acknowledge: the arm is still outside the envelope"
        )
        return ok

    def go_to_recovery(self) -> np.ndarray | None:
        """Send the arm to the recovery position (a deliberate operator action)."""
        q = self.monitor.begin_recovery()
        if q is None:
            self._say(f"{self.now():.1f} s: no recovery position yet")
            return None
        where = ", ".join(f"{math.degrees(a):.1f}°" for a in q)
        if self.arm is None:  # only watched: the operator moves it with its own controls
            self._say(f"{self.now():.1f} s: recovery position {where}: move the arm there")
            return q
        self.arm.move_to(q, self.now())
        self._motion_changed.set()
        self._say(f"{self.now():.1f} s: to the recovery position {where}")
        return q

    def _say(self, text: str) -> None:
        with self._lock:
            self.log.append(text)

    # ---------------------------------------------------------------- loops
    def start(self) -> None:
        self._t0 = time.monotonic()
        self._thread.start()
        self._drawer.start()

    def stop(self) -> None:
        self._stop.set()
        join_workers(self._thread, self._drawer)
        self.watch.close()
        self.page.stop()

    def _loop(self) -> None:
        period = 1.0 / self.rate_hz
        next_t = time.monotonic()
        blind = False  # the camera is failing: said once, not every frame
        while not self._stop.is_set():
            try:
                self._cycle()
                blind = False
            except StopIteration:  # a recording watched to its end: nothing more to see
                self._halt("the camera's recording ended")
                self.ended = True
                return
            except CameraError as exc:
                self.errors += 1
                if not blind:
                    self._halt(f"camera: {exc}")
                blind = True
            except Exception as exc:  # noqa: BLE001 - the watcher must not die silently
                self.errors += 1
                self._halt(f"monitor error {exc!r}")
            self.frames += 1
            next_t += period
            self._stop.wait(max(0.0, next_t - time.monotonic()))
            next_t = max(next_t, time.monotonic() - period)  # never run to catch up

    def _halt(self, why: str) -> None:
        """A monitor that cannot see stops the machine."""
        stopped = self.monitor.machine is not None
        if stopped:
            self.monitor.machine.stop(self.now())
        tail = "machine stopped" if stopped else "no machine attached to stop"
        self._say(f"{self.now():.1f} s: FAULT: {why} — {tail}")

    def _cycle(self) -> None:
        if self._motion_changed.is_set():  # a stop or a move from the page: not predicted
            self._motion_changed.clear()
            self.tracker.machine_stopped()
        img, q, t = self.watch.frame(self.now())
        est = self.tracker.step(img, t)
        event = self.monitor.observe(t, est)
        if event is not None:
            if self.arm is not None:  # a stopped arm stops moving; one only watched may not
                self.tracker.machine_stopped()
            tail = (
                "arm stopped"
                if self.arm is not None
                else ("machine stopped" if event.stop_sent else "no machine attached to stop")
            )
            self._say(f"{t:.1f} s: FAULT: " + "; ".join(event.reasons) + f" — {tail}")
        with self._lock:
            self._image, self._estimate, self._truth = img, est, q
            truth = np.full(self.model.dof, np.nan) if q is None else q.copy()
            self._history.append((t, est.joints_rad.copy(), truth))

    def _draw_loop(self) -> None:
        while not self._stop.wait(0.1):
            self.draw()

    def draw(self) -> None:
        with self._lock:
            img, est, truth = self._image, self._estimate, self._truth
            hist = list(self._history)
            log = list(self.log)
        if img is None or est is None:
            return
        state = self.monitor.snapshot()
        self.image.image = overlay(img, est, state)
        self.frames_shown += 1
        self.status.content = _status(state, est, self.tracker) + f" · {self.watch.source_text}"
        self.angles.content = _angles(self.model, est, truth)
        self._draw_arm(
            self._links_est,
            est.joints_rad,
            (230, 30, 30) if state.status == "fault" else (255, 140, 0),
        )
        if truth is not None:
            self._draw_arm(self._links_true, truth)
        if hist:
            t = np.array([h[0] for h in hist])
            q = np.degrees(np.array([h[1] for h in hist]))
            self.plot.data = (t,) + tuple(q[:, k] for k in range(q.shape[1]))
        faults = [f"- {line}" for line in log[-12:]] or ["no faults"]
        self.fault_log.content = "**Fault log**\n\n" + "\n".join(faults)


def overlay(image: np.ndarray, est: ArmEstimate, state: MonitorState) -> np.ndarray:
    """The camera image (RGB) with the fitted wireframe, coloured by the state."""
    rgb = cv2.cvtColor(image, cv2.COLOR_GRAY2RGB)
    key = "fault" if state.status == "fault" else ("tracking" if est.consistent else "uncertain")
    if est.model_lines is not None:
        for a, b in est.model_lines.endpoints_px:
            cv2.line(
                rgb,
                tuple(int(round(v)) for v in a),
                tuple(int(round(v)) for v in b),
                COLOURS[key],
                2,
                cv2.LINE_AA,
            )
    return rgb


def _status(state: MonitorState, est: ArmEstimate, tracker: ArmTracker) -> str:
    word = {"fault": "**FAULT** — arm stopped", "watching": "watching", "no fix": "no fix"}[
        state.status
    ]
    return (
        f"{word} · fit {est.status}, {est.matched} lines matched, "
        f"{est.mean_error_px:.2f} px · re-acquired {tracker.reacquisitions}×"
    )


def _angles(model: ArmModel, est: ArmEstimate, truth: np.ndarray | None) -> str:
    rows = []
    for k, j in enumerate(model.joints):
        e = math.degrees(est.joints_rad[k])
        t = "" if truth is None else f" | {math.degrees(truth[k]):.1f}°"
        rows.append(f"| {j.name} | {e:.1f}°{t} |")
    head = (
        "| joint | estimate | truth |\n|---|---|---|"
        if truth is not None
        else "| joint | estimate |\n|---|---|"
    )
    return head + "\n" + "\n".join(rows)
