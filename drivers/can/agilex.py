"""The AgileX UGV protocol V2 (Scout, Scout Mini, Bunker, Tracer) as a CanProfile.

static/can/agilex_v2.dbc describes the frames. The base boots in standby and ignores
motion commands until 0x421 puts it under CAN control; it stops by itself when no 0x111
arrives for 500 ms. Odometry integrates the base's reported motion state (0x221), as the
vendor's driver does; the cumulative wheel travel (0x311) is kept alongside.
"""

from __future__ import annotations

import math
from dataclasses import replace

from drivers.base import Capabilities, VelocityCommand
from drivers.can.skid_steer import BaseState, CanProfile, Frame, load_dbc

MOTION_COMMAND = 0x111
CONTROL_MODE = 0x421
ERROR_CLEAR = 0x441
SYSTEM_STATE = 0x211
MOTION_STATE = 0x221
ODOMETRY = 0x311
# sent by V2 bases, not used here: RC state, actuator states, lights, BMS
KNOWN_UNUSED = {0x241, 0x291, 0x361, 0x362, *range(0x251, 0x259), *range(0x261, 0x269)}

VEHICLE_STATES = {0: "normal", 1: "emergency stop", 2: "exception"}
CONTROL_MODES = {0: "standby", 1: "can", 2: "uart", 3: "remote"}
REENABLE_PERIOD_S = 1.0


class AgilexProfile(CanProfile):
    name = "agilex"
    default_bitrate = 500_000
    rate_hz = 50.0  # the vendor SDK sends motion commands at >= 50 Hz
    options = ("max_forward_m_s", "max_yaw_rate_rad_s")

    def __init__(
        self, max_forward_m_s: float | str = 1.5, max_yaw_rate_rad_s: float | str = 1.0
    ) -> None:
        super().__init__()
        self.db = load_dbc("agilex_v2.dbc")
        self._motion = self.db.get_message_by_frame_id(MOTION_COMMAND)
        self._mode = self.db.get_message_by_frame_id(CONTROL_MODE)
        self._clear = self.db.get_message_by_frame_id(ERROR_CLEAR)
        self.max_forward_m_s = float(max_forward_m_s)
        self.max_yaw_rate_rad_s = float(max_yaw_rate_rad_s)
        if not (0 < self.max_forward_m_s <= 32 and 0 < self.max_yaw_rate_rad_s <= 32):
            raise ValueError("agilex limits must be in (0, 32] (int16 thousandths)")
        self._state = BaseState(mode="unknown")
        self._last_motion_s: float | None = None
        self._control_mode: int | None = None
        self._last_enable_s = -math.inf
        self.wheel_travel_m = (0.0, 0.0)
        self.error_code = 0

    def capabilities(self, command_timeout_s: float) -> Capabilities:
        return Capabilities(
            "ground",
            self.max_forward_m_s,
            self.max_yaw_rate_rad_s,
            command_timeout_s=min(command_timeout_s, 0.5),  # the base's own is 500 ms
        )

    def _enable(self) -> Frame:
        return CONTROL_MODE, self._mode.encode({"control_mode": 1})

    def startup_frames(self) -> list[Frame]:
        self._last_enable_s = -math.inf
        return [self._enable()]

    def motion_frames(self, cmd: VelocityCommand) -> list[Frame]:
        data = self._motion.encode(
            {
                "linear_velocity": cmd.forward_m_s,
                "angular_velocity": cmd.yaw_rate_rad_s,
                "lateral_velocity": 0.0,
                "steering_angle": 0.0,
            }
        )
        return [(MOTION_COMMAND, data)]

    def periodic_frames(self, now_s: float) -> list[Frame]:
        # a base that fell back to standby (after its own timeout or a reboot) is put
        # under CAN control again; remote control (3) and another host on UART (2) win
        mode = self._control_mode
        if mode == 0 and now_s - self._last_enable_s > REENABLE_PERIOD_S:
            self._last_enable_s = now_s
            self.counters["reenables"] += 1
            return [self._enable()]
        return []

    def clear_fault_frames(self) -> list[Frame]:
        return [(ERROR_CLEAR, self._clear.encode({"error_clear_code": 0})), self._enable()]

    def handle(self, arbitration_id: int, data: bytes, remote: bool, now_s: float) -> bool:
        if arbitration_id in KNOWN_UNUSED:
            return True
        if arbitration_id not in (SYSTEM_STATE, MOTION_STATE, ODOMETRY):
            return False
        if len(data) != 8 or remote:
            raise ValueError(f"0x{arbitration_id:03x}: expected 8 data bytes")
        sig = self.db.decode_message(arbitration_id, data, decode_choices=False)
        with self.lock:
            st = self._state
            if arbitration_id == SYSTEM_STATE:
                vs, cm = int(sig["vehicle_state"]), int(sig["control_mode"])
                self._control_mode = cm
                self.error_code = int(sig["error_code"])
                faults = []
                if vs != 0:
                    faults.append(f"base reports {VEHICLE_STATES.get(vs, f'state {vs}')}")
                if cm == 3:
                    faults.append("remote control has the base")
                elif cm != 1:
                    faults.append(f"base not under CAN control ({CONTROL_MODES.get(cm, cm)})")
                if self.error_code:
                    faults.append(f"base error code 0x{self.error_code:04x}")
                self._state = replace(
                    st,
                    battery_v=float(sig["battery_voltage"]),
                    enabled=cm == 1 and vs == 0,
                    mode=CONTROL_MODES.get(cm, f"mode {cm}"),
                    faults=tuple(faults),
                )
            elif arbitration_id == MOTION_STATE:
                v, w = float(sig["linear_velocity"]), float(sig["angular_velocity"])
                odo = st.odometry
                if self._last_motion_s is not None:
                    dt = min(now_s - self._last_motion_s, 0.2)  # a gap is not motion
                    odo = odo.velocities(
                        0.5 * (v + st.forward_m_s), 0.5 * (w + st.yaw_rate_rad_s), dt
                    )
                self._last_motion_s = now_s
                self._state = replace(st, forward_m_s=v, yaw_rate_rad_s=w, odometry=odo)
            else:
                self.wheel_travel_m = (float(sig["left_wheel"]), float(sig["right_wheel"]))
        return True

    def state(self) -> BaseState:
        with self.lock:
            return self._state
