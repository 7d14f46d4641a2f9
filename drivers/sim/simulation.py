"""The loopback world in motion: a skid-steer vehicle, its omnicam, a clock.

Time is simulated: each step advances it by 1/rate_hz, whatever the wall clock does, so
tests run faster than real time and the app paces it to real time.
"""

from __future__ import annotations

import math
import threading

import numpy as np

from drivers.base import STOP, RangeScan, VelocityCommand
from drivers.odometry import Odometry2D
from drivers.sim.kinematics import SkidSteerBody, SkidSteerParams
from drivers.sim.quadrotor import QuadrotorBody, QuadrotorParams
from drivers.sim.range_sensor import PlanarScanner
from drivers.sim.render import ImagingEffects, RayCaster
from drivers.sim.scenario import Scenario
from tracking.frames import Pose, ray_to_direction


def body_for(kind: str, scenario: Scenario) -> SkidSteerBody | QuadrotorBody:
    """The simulated body of that kind ("skid-steer" or "quadrotor") for a scenario."""
    if kind == "quadrotor":
        accel = scenario.max_accel_m_s2
        return QuadrotorBody(
            QuadrotorParams() if accel is None else QuadrotorParams(max_accel_m_s2=accel)
        )
    return SkidSteerBody(SkidSteerParams(camera_height_m=scenario.camera_height_m))


class Simulation:
    """State of one simulated run; thread-safe between the camera and the vehicle side."""

    def __init__(
        self,
        scenario: Scenario,
        params: SkidSteerParams | None = None,
        command_timeout_s: float = 0.5,
        seed: int = 0,
        body=None,
        slip: float = 0.0,
        footprint_radius_m: float = 0.35,
    ) -> None:
        self.scenario = scenario
        self.world = scenario.world
        # the body: the scenario's (skid-steer by default) or any with initial/step/pose
        if body is None and params is not None:
            body = SkidSteerBody(params)
        self.body = body or body_for(scenario.body, scenario)
        self.params = self.body.params
        self.dt_s = 1.0 / scenario.rate_hz
        self.command_timeout_s = command_timeout_s
        self.renderer = RayCaster(self.world, scenario.camera, seed=seed)
        self._lock = threading.Lock()
        self.t_s = 0.0
        self.frame_index = 0
        self.state = self.body.initial(
            scenario.start_xy_m[0], scenario.start_xy_m[1], scenario.start_yaw_rad
        )
        self._command = STOP
        self._command_stamp_s = -math.inf
        self.commands_received = 0
        self.last_command = STOP
        self.timeouts = 0
        # dead reckoning with wheel slip: a scale and a turn-rate error drawn per run, and
        # noise per step; slip = 0 reports the true pose
        self.slip = float(slip)
        slip_rng = np.random.default_rng(seed + 7919)
        self._slip_rng = slip_rng
        self._slip_bias = (slip_rng.normal(0, slip), slip_rng.normal(0, 2 * slip))
        self.odometry = Odometry2D(self.state.x_m, self.state.y_m, self.state.yaw_rad)
        # ground bodies stop at walls (they do not drive through them); each new contact
        # is counted: the evaluation's collisions
        self.footprint_radius_m = footprint_radius_m
        self.collisions = 0
        self._in_contact = False
        self.scanner = PlanarScanner(seed=seed + 1)
        self._scan: RangeScan | None = None
        self._scan_frame = -1

    # vehicle side -------------------------------------------------------------
    def set_command(self, cmd: VelocityCommand) -> None:
        with self._lock:
            self._command = cmd
            self._command_stamp_s = self.t_s
            self.commands_received += 1
            self.last_command = cmd

    def active_command(self) -> VelocityCommand:
        """The command in force now: zero once it is older than the timeout."""
        with self._lock:
            if self.t_s - self._command_stamp_s > self.command_timeout_s:
                if not self._command.is_zero:
                    self.timeouts += 1
                    self._command = STOP
                return STOP
            return self._command

    # world side ----------------------------------------------------------------
    def step(self) -> None:
        cmd = self.active_command()
        with self._lock:
            old = self.state
            new = self.body.step(old, cmd, self.dt_s)
            if self.body.kind == "skid-steer":
                new = self._against_walls(old, new)
            self.state = new
            self._dead_reckon(old, new)
            self.t_s += self.dt_s
            self.frame_index += 1

    def _against_walls(self, old, new):
        xy = np.array([new.x_m, new.y_m])
        clear = self.world.clearance(xy, self.t_s)
        touching = clear < self.footprint_radius_m
        if touching and not self._in_contact:
            self.collisions += 1
        self._in_contact = touching
        if touching and clear < self.world.clearance(np.array([old.x_m, old.y_m]), self.t_s):
            # the wall holds the body where it was; it may still turn or back away
            return type(new)(old.x_m, old.y_m, new.yaw_rad, 0.0, new.yaw_rate_rad_s)
        return new

    def _dead_reckon(self, old, new) -> None:
        if not self.slip:
            return
        ds = math.hypot(new.x_m - old.x_m, new.y_m - old.y_m)
        if (new.x_m - old.x_m) * math.cos(old.yaw_rad) + (new.y_m - old.y_m) * math.sin(
            old.yaw_rad
        ) < 0:
            ds = -ds
        dyaw = math.atan2(math.sin(new.yaw_rad - old.yaw_rad), math.cos(new.yaw_rad - old.yaw_rad))
        r = self._slip_rng
        ds_m = ds * (1 + self._slip_bias[0]) + r.normal(0, self.slip * abs(ds) + 1e-12)
        dyaw_m = dyaw * (1 + self._slip_bias[1]) + r.normal(
            0, self.slip * (abs(dyaw) + 0.2 * abs(ds)) + 1e-12
        )
        self.odometry = self.odometry.moved(ds_m, dyaw_m)

    def odometry_pose(self) -> Pose:
        """What the vehicle believes: dead reckoning in x, y, yaw (the true pose when
        there is no slip); height, roll and pitch from its IMU, taken as true."""
        true = self.pose()
        if not self.slip:
            return true
        o = self.odometry
        return Pose(o.x_m, o.y_m, true.z_m, true.roll_rad, true.pitch_rad, o.yaw_rad)

    def scan(self) -> RangeScan:
        """The range sweep of the current frame (taken once per frame)."""
        if self._scan_frame != self.frame_index:
            pose = self.pose()
            ground = float(self.world.ground_height(np.array([pose.x_m, pose.y_m])))
            self._scan = self.scanner.scan(self.world, pose, ground, self.t_s)
            self._scan_frame = self.frame_index
        return self._scan

    def pose(self) -> Pose:
        """True pose of the vehicle frame (camera viewpoint) in the world."""
        return self.body.pose(self.state, self.world.ground_height)

    def apply(self, action) -> None:
        """Replace the state by action(state) under the lock (flight actions: arm, land...).

        action may raise ValueError to refuse; the state is then unchanged.
        """
        with self._lock:
            self.state = action(self.state)

    def render(self) -> np.ndarray:
        s = self.scenario
        blur = math.degrees(abs(self.state.yaw_rate_rad_s)) * s.exposure_s
        fx = ImagingEffects(
            s.noise_std, s.gain(self.t_s), s.blooming, blur, s.gamma, s.jpeg_quality
        )
        return self.renderer.render(self.camera_pose(), self.t_s, fx)

    def camera_pose(self) -> Pose:
        """World pose of the camera: the vehicle pose and the scenario's camera mount."""
        mount = self.scenario.camera_mount
        return self.pose() if mount == Pose() else self.pose().compose(mount)

    def direction_of(self, points_world: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(azimuth_rad, elevation_rad, range_m) of world points in the vehicle frame now."""
        body = self.pose().to_body(points_world)
        az, el = ray_to_direction(body)
        return az, el, np.linalg.norm(body, axis=-1)

    def visible(self, point_world: np.ndarray) -> bool:
        """True when nothing hides the point and the camera images its direction."""
        pose = self.pose()
        body = pose.to_body(point_world)
        rng = float(np.linalg.norm(body))
        if rng < 1e-6 or not bool(self.scenario.camera.imaged(body)):
            return False
        ray_w = (point_world - pose.position_m) / rng
        t, _ = self.world.first_hit(pose.position_m, ray_w, self.t_s)
        return t >= rng - 0.05  # the point's own surface is allowed
