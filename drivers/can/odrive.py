"""Two ODrive axes (CANSimple, firmware 0.5.x) driving a differential base, as a CanProfile.

static/can/odrive_cansimple.dbc describes node 0; node n's identifiers are n << 5 | cmd.
Each axis gets velocity control and closed loop at start-up, a Set_Input_Vel per tick
(which also feeds the axis watchdog where it is enabled in the axis configuration) and
goes back to idle on close. Encoder estimates give the odometry.
"""

from __future__ import annotations

import math
from dataclasses import replace

from drivers.base import Capabilities, VelocityCommand
from drivers.can.skid_steer import BaseState, CanProfile, Frame, load_dbc
from drivers.odometry import wheel_speeds

HEARTBEAT, ESTOP, SET_AXIS_STATE, ENCODER_ESTIMATES = 0x01, 0x02, 0x07, 0x09
SET_CONTROLLER_MODE, SET_INPUT_VEL, GET_VBUS_VOLTAGE, CLEAR_ERRORS = 0x0B, 0x0D, 0x17, 0x18
AXIS_IDLE, AXIS_CLOSED_LOOP = 1, 8
CONTROL_VELOCITY, INPUT_PASSTHROUGH, INPUT_VEL_RAMP = 2, 1, 2
AXIS_ERRORS = {0x1: "invalid state", 0x800: "watchdog timer expired"}  # same in all 0.5.x
VBUS_PERIOD_S = 1.0
AXIS_FEEDBACK_TIMEOUT_S = 0.3  # estimates come every 10 ms, heartbeats every 100 ms


def can_id(node: int, cmd: int) -> int:
    return node << 5 | cmd


class ODriveProfile(CanProfile):
    name = "odrive"
    default_bitrate = 250_000  # the firmware's default
    rate_hz = 50.0
    options = (
        "left_node",
        "right_node",
        "left_sign",
        "right_sign",
        "wheel_radius_m",
        "track_m",
        "max_forward_m_s",
        "max_yaw_rate_rad_s",
        "input_mode",
    )

    def __init__(
        self,
        left_node: int | str = 0,
        right_node: int | str = 1,
        left_sign: int | str = 1,
        right_sign: int | str = 1,
        wheel_radius_m: float | str = 0.08,
        track_m: float | str = 0.45,
        max_forward_m_s: float | str = 1.0,
        max_yaw_rate_rad_s: float | str = 2.0,
        input_mode: str = "ramp",
    ) -> None:
        super().__init__()
        self.db = load_dbc("odrive_cansimple.dbc")
        self.nodes = (int(left_node), int(right_node))
        if not all(0 <= n <= 63 for n in self.nodes) or self.nodes[0] == self.nodes[1]:
            raise ValueError("left_node and right_node must be distinct, in 0..63")
        self.signs = (int(left_sign), int(right_sign))
        if not all(s in (-1, 1) for s in self.signs):
            raise ValueError("left_sign and right_sign must be 1 or -1")
        self.wheel_radius_m = float(wheel_radius_m)
        self.track_m = float(track_m)
        self.max_forward_m_s = float(max_forward_m_s)
        self.max_yaw_rate_rad_s = float(max_yaw_rate_rad_s)
        for k in ("wheel_radius_m", "track_m", "max_forward_m_s", "max_yaw_rate_rad_s"):
            v = getattr(self, k)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{k} must be a positive number, got {v}")
        modes = {"ramp": INPUT_VEL_RAMP, "passthrough": INPUT_PASSTHROUGH}
        if input_mode not in modes:
            raise ValueError("input_mode must be ramp or passthrough")
        self.input_mode = modes[input_mode]
        self._msg = {
            cmd: self.db.get_message_by_frame_id(cmd)
            for cmd in (SET_AXIS_STATE, SET_CONTROLLER_MODE, SET_INPUT_VEL)
        }
        self._axis_state = [0, 0]
        self._axis_error = [0, 0]
        self._pos_rev: list[float | None] = [None, None]
        self._vel_rev_s = [0.0, 0.0]
        self._state = BaseState(mode="unknown")
        self._last_vbus_s = -math.inf
        self._fed_s = [-math.inf, -math.inf]  # last heartbeat or estimate, per axis

    def capabilities(self, command_timeout_s: float) -> Capabilities:
        return Capabilities(
            "ground",
            self.max_forward_m_s,
            self.max_yaw_rate_rad_s,
            command_timeout_s=command_timeout_s,
        )

    def _axis_frames(self, cmd: int, **signals) -> list[Frame]:
        data = self._msg[cmd].encode(signals) if signals else b""
        return [(can_id(n, cmd), data) for n in self.nodes]

    def startup_frames(self) -> list[Frame]:
        return self._axis_frames(
            SET_CONTROLLER_MODE, control_mode=CONTROL_VELOCITY, input_mode=self.input_mode
        ) + self._axis_frames(SET_AXIS_STATE, axis_requested_state=AXIS_CLOSED_LOOP)

    def motion_frames(self, cmd: VelocityCommand) -> list[Frame]:
        speeds = wheel_speeds(cmd.forward_m_s, cmd.yaw_rate_rad_s, self.track_m)
        per_rev = 2 * math.pi * self.wheel_radius_m
        msg = self._msg[SET_INPUT_VEL]
        return [
            (
                can_id(n, SET_INPUT_VEL),
                msg.encode({"input_vel": sign * v / per_rev, "input_torque_ff": 0.0}),
            )
            for n, sign, v in zip(self.nodes, self.signs, speeds, strict=True)
        ]

    def periodic_frames(self, now_s: float) -> list[Frame]:
        if now_s - self._last_vbus_s > VBUS_PERIOD_S:
            self._last_vbus_s = now_s
            return [(can_id(self.nodes[0], GET_VBUS_VOLTAGE), b"", True)]  # an RTR request
        return []

    def clear_fault_frames(self) -> list[Frame]:
        return self._axis_frames(CLEAR_ERRORS) + self.startup_frames()

    def shutdown_frames(self) -> list[Frame]:
        return self._axis_frames(SET_AXIS_STATE, axis_requested_state=AXIS_IDLE)

    def handle(self, arbitration_id: int, data: bytes, remote: bool, now_s: float) -> bool:
        node, cmd = arbitration_id >> 5, arbitration_id & 0x1F
        if node not in self.nodes:
            return False
        side = self.nodes.index(node)
        if remote or cmd not in (HEARTBEAT, ENCODER_ESTIMATES, GET_VBUS_VOLTAGE):
            return True  # another host's command to our axes, or a request: not feedback
        if cmd != GET_VBUS_VOLTAGE:
            self._fed_s[side] = now_s
        if cmd == GET_VBUS_VOLTAGE:
            if not data:
                return True  # a request seen on the bus
            sig = self.db.decode_message(cmd, data[:4], decode_choices=False)
        else:  # firmware before 0.5.2 sends 5-byte heartbeats: the flags read as 0
            if len(data) < (5 if cmd == HEARTBEAT else 8):
                raise ValueError(f"0x{arbitration_id:03x}: short frame")
            sig = self.db.decode_message(cmd, data[:8].ljust(8, b"\0"), decode_choices=False)
        with self.lock:
            st = self._state
            if cmd == HEARTBEAT:
                self._axis_state[side] = int(sig["axis_state"])
                self._axis_error[side] = int(sig["axis_error"])
                self._state = replace(st, **self._status())
            elif cmd == GET_VBUS_VOLTAGE:
                self._state = replace(st, battery_v=float(sig["vbus_voltage"]))
            else:
                pos = self.signs[side] * float(sig["pos_estimate"])
                vel = self.signs[side] * float(sig["vel_estimate"])
                if not (math.isfinite(pos) and math.isfinite(vel)):
                    raise ValueError("non-finite encoder estimate")
                per_rev = 2 * math.pi * self.wheel_radius_m
                odo = st.odometry
                last = self._pos_rev[side]
                if last is not None:
                    d = (pos - last) * per_rev
                    odo = (
                        odo.wheels(d, 0.0, self.track_m)
                        if side == 0
                        else odo.wheels(0.0, d, self.track_m)
                    )
                self._pos_rev[side] = pos
                self._vel_rev_s[side] = vel
                vl, vr = (v * per_rev for v in self._vel_rev_s)
                self._state = replace(
                    st,
                    odometry=odo,
                    forward_m_s=0.5 * (vl + vr),
                    yaw_rate_rad_s=(vr - vl) / self.track_m,
                )
        return True

    def _status(self) -> dict:
        faults = []
        for n, state, err in zip(self.nodes, self._axis_state, self._axis_error, strict=True):
            if err:
                names = [t for bit, t in AXIS_ERRORS.items() if err & bit]
                rest = err & ~sum(AXIS_ERRORS)
                if rest:
                    names.append(f"0x{rest:x}")
                faults.append(f"axis {n} error: {', '.join(names)}")
            if state != AXIS_CLOSED_LOOP:
                faults.append(f"axis {n} not in closed-loop control (state {state})")
        closed = all(s == AXIS_CLOSED_LOOP for s in self._axis_state)
        return {
            "enabled": closed and not any(self._axis_error),
            "faults": tuple(faults),
            "mode": "closed loop" if closed else "idle",
        }

    def ready_to_move(self, now_s: float) -> bool:
        """Both axes heard lately, in closed loop, without errors: one wheel never drives
        alone."""
        with self.lock:
            fresh = all(now_s - t < AXIS_FEEDBACK_TIMEOUT_S for t in self._fed_s)
            return fresh and self._state.enabled

    def state(self) -> BaseState:
        with self.lock:
            return self._state
