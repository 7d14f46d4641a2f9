"""POSIT's pose of the vehicle, from the rendered image of the known box, reaches a MAVLink
autopilot as VISION_POSITION_ESTIMATE in its own frame (NED), close to the true pose."""

from __future__ import annotations

import math
import socket

import numpy as np

from drivers import open_vehicle
from drivers.sim.mavlink_peer import MavlinkQuadrotorPeer
from drivers.sim.render import ImagingEffects, RayCaster
from drivers.sim.world import load_world
from tests.bench.pose_experiment import CORNERS_5, F_PX, R_PIN_CV, TARGET, H, W
from tests.drivers.helpers import free_port, wait_for
from tracking.cameras import PinholeCamera
from tracking.frames import Pose
from tracking.pose.box_target import refine_clicks, vehicle_from_cv_camera, vehicle_pose


def test_posit_pose_goes_out_as_vision_position_estimate():
    truth = Pose(1.8, 0.3, 0.7, math.radians(2), math.radians(6), math.radians(-8))
    rc = RayCaster(
        load_world("posit_lab.json"), PinholeCamera(F_PX, F_PX, (W - 1) / 2, (H - 1) / 2, W, H)
    )
    T_wb = TARGET.world_from_box
    corners_w = (T_wb[:3, :3] @ CORNERS_5.T).T + T_wb[:3, 3]
    cvp = truth.to_body(corners_w) @ R_PIN_CV
    truth_px = F_PX * cvp[:, :2] / cvp[:, 2:3]
    img = rc.render(truth, 0.0, ImagingEffects(noise_std=2.0, blooming=False))
    rng = np.random.default_rng(5)
    clicks = truth_px + rng.normal(0, 1.0, truth_px.shape) + [(W - 1) / 2, (H - 1) / 2]
    camera = PinholeCamera(F_PX, F_PX, (W - 1) / 2, (H - 1) / 2, W, H)
    estimate, _ = vehicle_pose(
        TARGET, CORNERS_5, refine_clicks(img, clicks), camera, vehicle_from_cv_camera(Pose())
    )

    port = free_port(socket.SOCK_DGRAM)
    peer = MavlinkQuadrotorPeer(f"udpout:127.0.0.1:{port}", "ardupilot").start()
    try:
        with open_vehicle(f"mavlink://udpin:127.0.0.1:{port}") as vehicle:
            vehicle.send_vision_pose(estimate)
            assert wait_for(lambda: peer.counters["vision_estimates"] == 1, 2.0)
    finally:
        peer.close()
    m = peer.last_vision
    # what arrived is our estimate in NED (x north = world x, y east = -world y, z down =
    # -world z; pitch and yaw flip), to float32 precision
    got = np.array([m.x, -m.y, -m.z, m.roll, -m.pitch, -m.yaw])
    sent = np.array([*estimate.position_m, estimate.roll_rad, estimate.pitch_rad, estimate.yaw_rad])
    assert np.allclose(got, sent, atol=1e-5)
    assert math.isnan(m.covariance[0])  # sent as unknown
    # and the estimate is where the vehicle is (1 px clicks at 1.5 m: the seed's < 7 cm, < 4 deg)
    assert np.linalg.norm(sent[:3] - truth.position_m) < 0.06
    for a, b in zip(sent[3:], (truth.roll_rad, truth.pitch_rad, truth.yaw_rad), strict=True):
        assert abs(math.degrees(a - b)) < 2.0
