"""Envelope monitoring of a watched arm: a state outside the safe envelope (joint limits
and a Cartesian keep-in box for the watched points) is a fault: an event, an alarm, and
a stop sent to the machine when one is attached. From the history of states the monitor
offers a recovery position: the last state that was inside the envelope and consistent
(the seed's point: resume from a known good position, not from the start).

Angles in radians, positions in metres in the arm's base frame (tracking/arm_model.py).
"""

from __future__ import annotations

import math
import threading
from collections import deque
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from tracking.arm_model import ArmModel, end_effector_m, link_transforms
from tracking.arm_tracker import ArmEstimate


class Machine(Protocol):
    """What the monitor needs of the watched machine's driver."""

    def stop(self, t_s: float) -> None: ...


@dataclass(frozen=True, eq=False)
class Envelope:
    """Safe joint ranges (J, 2) rad and a keep-in box [lo, hi] (3,) m for the watched
    points (the end effector and/or link origins, by name)."""

    joint_limits_rad: np.ndarray
    keep_in_lo_m: np.ndarray
    keep_in_hi_m: np.ndarray
    watched: tuple[str, ...] = ("end_effector",)

    @classmethod
    def from_model(cls, model: ArmModel) -> Envelope:
        """The envelope the model file declares (its joints' own limits if none)."""
        env = model.envelope
        if "joint_limits_deg" in env:
            lim = np.radians(np.asarray(env["joint_limits_deg"], dtype=np.float64))
        else:
            lim = np.array([j.limits_rad for j in model.joints])
        if lim.shape != (model.dof, 2) or np.any(lim[:, 0] >= lim[:, 1]):
            raise ValueError(f"joint_limits_deg must be {model.dof} [low, high] pairs")
        box = np.asarray(env.get("keep_in_box_m", [[-math.inf] * 3, [math.inf] * 3]), float)
        watched = tuple(env.get("watched_points", ["end_effector"]))
        for w in watched:
            if w != "end_effector" and w not in model.link_names:
                raise ValueError(f"unknown watched point {w!r}")
        return cls(lim, box[0], box[1], watched)

    def points_m(self, model: ArmModel, joints_rad) -> dict[str, np.ndarray]:
        T = link_transforms(model, joints_rad)
        out = {}
        for w in self.watched:
            if w == "end_effector":
                out[w] = end_effector_m(model, joints_rad)
            else:
                out[w] = T[model.link_names.index(w)][:3, 3].copy()
        return out

    def contains(
        self, model: ArmModel, joints_rad, margin_rad: float = 0.0, margin_m: float = 0.0
    ) -> bool:
        """Inside the envelope with margins to spare (rad on the joints, m on the box)."""
        q = np.asarray(joints_rad, dtype=np.float64)
        lim = self.joint_limits_rad
        if np.any(q < lim[:, 0] + margin_rad) or np.any(q > lim[:, 1] - margin_rad):
            return False
        return all(
            np.all(p >= self.keep_in_lo_m + margin_m) and np.all(p <= self.keep_in_hi_m - margin_m)
            for p in self.points_m(model, q).values()
        )

    def violations(self, model: ArmModel, joints_rad) -> tuple[str, ...]:
        """What is outside the envelope at joints_rad; empty when inside."""
        q = np.asarray(joints_rad, dtype=np.float64)
        out = []
        for k, j in enumerate(model.joints):
            lo, hi = self.joint_limits_rad[k]
            if q[k] < lo:
                out.append(f"{j.name} {math.degrees(q[k]):.1f}° below {math.degrees(lo):.0f}°")
            elif q[k] > hi:
                out.append(f"{j.name} {math.degrees(q[k]):.1f}° above {math.degrees(hi):.0f}°")
        for name, p in self.points_m(model, q).items():
            if np.any(p < self.keep_in_lo_m) or np.any(p > self.keep_in_hi_m):
                out.append(
                    f"{name} at ({p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f}) m leaves the keep-in box"
                )
        return tuple(out)


@dataclass(frozen=True, eq=False)
class FaultEvent:
    stamp_s: float
    reasons: tuple[str, ...]
    joints_rad: np.ndarray = field(repr=False)
    stop_sent: bool


@dataclass(frozen=True, eq=False)
class MonitorState:
    """A snapshot for the UI and recordings."""

    stamp_s: float
    joints_rad: np.ndarray | None
    status: str  # "watching", "fault", "no fix" (estimate not trusted)
    reasons: tuple[str, ...]
    recovery_rad: np.ndarray | None
    faults: tuple[FaultEvent, ...]


class EnvelopeMonitor:
    """Feeds on the tracker's estimates; raises a fault on the first trusted estimate
    outside the envelope, stops the machine, and keeps the recovery position.

    An estimate the tracker does not trust is neither a fault nor a recovery candidate:
    an alarm on a bad fit would be a false alarm, a recovery to one could be anywhere.
    A fault stays latched until acknowledge() is called with the arm back inside."""

    def __init__(
        self,
        model: ArmModel,
        envelope: Envelope | None = None,
        machine: Machine | None = None,
        history: int = 3000,
    ) -> None:
        self.model = model
        self.envelope = envelope or Envelope.from_model(model)
        self.machine = machine
        self._lock = threading.Lock()
        self._history: deque[tuple[float, np.ndarray, bool]] = deque(maxlen=history)
        self._faults: list[FaultEvent] = []
        self._latched: FaultEvent | None = None
        self._last: tuple[float, np.ndarray | None, str, tuple[str, ...]] = (
            0.0,
            None,
            "no fix",
            (),
        )

    def observe(self, stamp_s: float, estimate: ArmEstimate) -> FaultEvent | None:
        """Check one estimate; returns the new fault event, if this one raised one."""
        q = np.asarray(estimate.joints_rad, dtype=np.float64)
        with self._lock:
            if not estimate.consistent:
                self._last = (stamp_s, q, "fault" if self._latched else "no fix", ())
                return None
            reasons = self.envelope.violations(self.model, q)
            self._history.append((stamp_s, q.copy(), not reasons))
            event = None
            if reasons and self._latched is None:
                stop_sent = False
                if self.machine is not None:
                    self.machine.stop(stamp_s)
                    stop_sent = True
                event = FaultEvent(stamp_s, reasons, q.copy(), stop_sent)
                self._faults.append(event)
                self._latched = event
            status = "fault" if self._latched else "watching"
            self._last = (stamp_s, q, status, reasons)
            return event

    def recovery_position(self) -> np.ndarray | None:
        """The last consistent state inside the envelope before the latched fault (or
        the latest one when there is no fault); None if there never was one."""
        with self._lock:
            before = self._latched.stamp_s if self._latched else math.inf
            for stamp, q, inside in reversed(self._history):
                if inside and stamp < before:
                    return q.copy()
            return None

    def acknowledge(self) -> bool:
        """Clear the latched fault if the latest trusted state is inside the envelope."""
        with self._lock:
            if self._latched is None:
                return True
            if (
                self._history
                and self._history[-1][2]
                and self._history[-1][0] > self._latched.stamp_s
            ):
                self._latched = None
                return True
            return False

    @property
    def faults(self) -> tuple[FaultEvent, ...]:
        with self._lock:
            return tuple(self._faults)

    def snapshot(self) -> MonitorState:
        rec = self.recovery_position()
        with self._lock:
            stamp, q, status, reasons = self._last
            if self._latched is not None:
                status = "fault"
            elif status == "fault":
                status = "watching"
            return MonitorState(stamp, q, status, reasons, rec, tuple(self._faults))
