"""The loopback world in motion: a skid-steer vehicle, its omnicam, a clock.

Time is simulated: each step advances it by 1/rate_hz, whatever the wall clock does, so
tests run faster than real time and the app paces it to real time.
"""

from __future__ import annotations

import math
import threading

import numpy as np

from drivers.base import STOP, VelocityCommand
from drivers.sim.kinematics import SkidSteerBody, SkidSteerParams
from drivers.sim.render import ImagingEffects, RayCaster
from drivers.sim.scenario import Scenario
from tracking.frames import Pose
from tracking.omnicam import ray_to_direction


class Simulation:
    """State of one simulated run; thread-safe between the camera and the vehicle side."""

    def __init__(
        self,
        scenario: Scenario,
        params: SkidSteerParams | None = None,
        command_timeout_s: float = 0.5,
        seed: int = 0,
        body=None,
    ) -> None:
        self.scenario = scenario
        self.world = scenario.world
        # the body: SkidSteerBody (default) or QuadrotorBody; anything with initial/step/pose
        self.body = body or SkidSteerBody(
            params or SkidSteerParams(camera_height_m=scenario.camera_height_m)
        )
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
            self.state = self.body.step(self.state, cmd, self.dt_s)
            self.t_s += self.dt_s
            self.frame_index += 1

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
        fx = ImagingEffects(noise_std=s.noise_std, gain=s.gain(self.t_s), blooming=s.blooming)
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
