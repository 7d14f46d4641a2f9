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
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from tracking.arm.model import (
    HARD_MARGIN_RAD,
    ArmModel,
    end_effector_m,
    envelope_joint_limits,
    link_transforms,
)
from tracking.arm.tracker import ArmEstimate


class Machine(Protocol):
    """What the monitor needs of the watched machine's driver."""

    def stop(self, t_s: float) -> None: ...


class StopAll:
    """Several machines stopped as one: the watched arm and, where one is attached, a
    vehicle on its drive bus (drivers.Vehicle, whose stop() sends zero velocity)."""

    def __init__(self, *machines) -> None:
        self.machines = machines

    def stop(self, t_s: float) -> None:
        for m in self.machines:
            try:
                m.stop(t_s)
            except Exception:  # noqa: BLE001 - one failing stop must not keep the others moving
                continue


class VehicleStop:
    """A drivers.Vehicle as a Machine: a fault sends it a stop."""

    def __init__(self, vehicle) -> None:
        self.vehicle = vehicle

    def stop(self, t_s: float) -> None:
        del t_s
        self.vehicle.stop()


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
        """The envelope the model file declares (its joints' own limits, 2° in, if none)."""
        env = model.envelope
        lim = envelope_joint_limits(model)
        if lim.shape != (model.dof, 2) or np.any(lim[:, 0] >= lim[:, 1]):
            raise ValueError(f"joint_limits_deg must be {model.dof} [low, high] pairs")
        # the tracker never reports a joint past its mechanical limit: an envelope limit
        # there could never be seen crossed
        hard = np.array([j.limits_rad for j in model.joints])
        if np.any(lim[:, 0] < hard[:, 0] + HARD_MARGIN_RAD) or np.any(
            lim[:, 1] > hard[:, 1] - HARD_MARGIN_RAD
        ):
            raise ValueError("the envelope's joint limits must lie inside the joints' own by 1°")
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

    def exceedance_rad(self, joints_rad) -> float:
        """How far (rad) the furthest joint is beyond its envelope limit; 0 inside."""
        q = np.asarray(joints_rad, dtype=np.float64)
        lim = self.joint_limits_rad
        return float(max(0.0, np.max(lim[:, 0] - q), np.max(q - lim[:, 1])))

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
        if not np.all(np.isfinite(q)):
            return ("the joint angles are not finite",)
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
    kind: str  # "envelope": a trusted state outside; "blind": no trusted state for too long
    reasons: tuple[str, ...]
    joints_rad: np.ndarray | None = field(repr=False)
    stop_sent: bool
    recovery_rad: np.ndarray | None = field(repr=False)  # kept when the fault happened


@dataclass(frozen=True, eq=False)
class MonitorState:
    """A snapshot for the UI and recordings."""

    stamp_s: float
    joints_rad: np.ndarray | None
    status: str  # "watching", "fault", "no fix" (this frame's estimate is not trusted)
    reasons: tuple[str, ...]
    recovery_rad: np.ndarray | None
    faults: tuple[FaultEvent, ...]
    recovering: bool


RECOVERY_MARGIN_RAD = math.radians(2.0)  # a recovery position keeps this far from the limits
RECOVERY_MARGIN_M = 0.02
WORSE_RAD = math.radians(1.0)  # a recovery move that goes this much further out is stopped


class EnvelopeMonitor:
    """Feeds on the tracker's estimates; a trusted estimate outside the envelope is a
    fault: an event on each exit, and a stop to the machine on every trusted frame
    outside (a stop is idempotent), so nothing outside keeps moving. Losing sight of the
    arm for longer than max_blind_s is a fault too: what cannot be seen cannot be known
    to be safe.

    An estimate the tracker does not trust is neither an envelope fault nor a recovery
    candidate: an alarm on a bad fit would be a false alarm, a recovery to one could be
    anywhere. The recovery position (the last trusted state inside the envelope with a
    margin, before the fault) is kept with the fault. A fault stays latched until
    acknowledge() finds the latest estimate trusted and inside. During an operator's
    recovery move (begin_recovery) the arm may be outside on its way back; it is
    stopped if it goes further out instead."""

    def __init__(
        self,
        model: ArmModel,
        envelope: Envelope | None = None,
        machine: Machine | None = None,
        max_blind_s: float = 1.0,
    ) -> None:
        self.model = model
        self.envelope = envelope or Envelope.from_model(model)
        self.machine = machine
        self.max_blind_s = max_blind_s
        self._lock = threading.Lock()
        self._faults: list[FaultEvent] = []
        self._latched: FaultEvent | None = None
        self._good: np.ndarray | None = None  # last trusted state inside, with the margin
        self._last_trusted_s: float | None = None
        self._was_inside = True
        self._recovering: float | None = None  # the exceedance when the move began
        self._last: tuple[float, np.ndarray | None, bool, bool, tuple[str, ...]] = (
            0.0,
            None,
            False,
            True,
            (),
        )

    def observe(self, stamp_s: float, estimate: ArmEstimate) -> FaultEvent | None:
        """Check one estimate (stamp_s: the frame's time, s); returns the fault event
        this frame raised, if any."""
        q = np.asarray(estimate.joints_rad, dtype=np.float64)
        with self._lock:
            if self._last_trusted_s is None:
                self._last_trusted_s = stamp_s  # the blind clock starts with the first frame
            if not estimate.consistent:
                self._last = (stamp_s, q, False, False, ())
                if stamp_s - self._last_trusted_s > self.max_blind_s:
                    blind = f"no trusted view of the arm for {stamp_s - self._last_trusted_s:.1f} s"
                    self._stop(stamp_s)
                    if self._latched is None or self._latched.kind != "blind":
                        return self._raise(stamp_s, "blind", (blind,), None)
                return None
            self._last_trusted_s = stamp_s
            reasons = self.envelope.violations(self.model, q)
            inside = not reasons
            self._last = (stamp_s, q, True, inside, reasons)
            if inside:
                self._was_inside = True
                self._recovering = None
                if self.envelope.contains(self.model, q, RECOVERY_MARGIN_RAD, RECOVERY_MARGIN_M):
                    self._good = q.copy()
                return None
            if self._recovering is not None:
                if self.envelope.exceedance_rad(q) <= self._recovering + WORSE_RAD:
                    return None  # on its way back in, as the operator asked
                self._recovering = None
                reasons = ("the recovery move went further out",) + reasons
            self._stop(stamp_s)
            if self._was_inside or self._latched is None or self._latched.kind != "envelope":
                self._was_inside = False
                return self._raise(stamp_s, "envelope", reasons, q.copy())
            return None

    def _stop(self, stamp_s: float) -> None:
        if self.machine is not None:
            self.machine.stop(stamp_s)

    def _raise(self, stamp_s, kind, reasons, q) -> FaultEvent:
        rec = self._good.copy() if self._good is not None else None
        if self._latched is not None and self._latched.recovery_rad is not None:
            rec = self._latched.recovery_rad  # still the position from before the first fault
        event = FaultEvent(stamp_s, kind, reasons, q, self.machine is not None, rec)
        self._faults.append(event)
        self._latched = event
        return event

    def recovery_position(self) -> np.ndarray | None:
        """The latched fault's recovery position, else the last trusted state inside the
        envelope (with the margin); None if there never was one."""
        with self._lock:
            if self._latched is not None:
                r = self._latched.recovery_rad
            else:
                r = self._good
            return None if r is None else r.copy()

    def begin_recovery(self) -> np.ndarray | None:
        """The operator sends the arm to the recovery position: until it is back inside,
        being outside does not stop it unless it goes further out. Returns the position."""
        rec = self.recovery_position()
        with self._lock:
            q = self._last[1]
            if rec is not None and q is not None:
                self._recovering = self.envelope.exceedance_rad(q)
        return rec

    def acknowledge(self) -> bool:
        """Clear the latched fault if the latest estimate is trusted and inside."""
        with self._lock:
            if self._latched is None:
                return True
            _, _, trusted, inside, _ = self._last
            if trusted and inside:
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
            stamp, q, trusted, _, reasons = self._last
            if self._latched is not None:
                status = "fault"
            else:
                status = "watching" if trusted else "no fix"
            return MonitorState(
                stamp, q, status, reasons, rec, tuple(self._faults), self._recovering is not None
            )
