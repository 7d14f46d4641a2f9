"""The pose room in Debian's chromium: the operator clicks the box's five corners on the
camera image; POSIT's pose of the quadrotor is drawn beside the true one and reaches a
MAVLink autopilot as VISION_POSITION_ESTIMATE; the detector does it without clicks."""

import socket
import time

import numpy as np
import pytest

from app.pose.room import PoseRoom
from drivers import open_vehicle
from drivers.sim.mavlink_peer import MavlinkQuadrotorPeer
from tests.browser.gestures import close_notifications, scene_box, screen_of, wait_for
from tests.drivers.helpers import free_port
from tracking.frames import Pose
from tracking.pose.box_target import load_box_target, vehicle_from_cv_camera

pytestmark = pytest.mark.browser


@pytest.fixture
def room():
    vehicle = open_vehicle("sim://quadrotor?scenario=posit_lab&camera=forward&realtime=1")
    r = PoseRoom(vehicle, vehicle.camera, load_box_target(), port=0)
    r.start()
    vehicle.arm()
    vehicle.takeoff(0.6)
    try:
        yield r
    finally:
        r.stop()
        vehicle.close()


def true_corners_px(room, truth: Pose) -> np.ndarray:
    """Where the five clicked corners are in the image, from the true pose."""
    t = room.target
    world = t.clicked_points_m @ t.world_from_box[:3, :3].T + t.world_from_box[:3, 3]
    T = np.linalg.inv(vehicle_from_cv_camera(Pose()))  # camera <- vehicle
    cam = (truth.to_body(world) @ T[:3, :3].T) + T[:3, 3]
    m = room.model
    return np.stack([m.cx + m.fx * cam[:, 0] / cam[:, 2], m.cy + m.fy * cam[:, 1] / cam[:, 2]], 1)


def test_clicked_corners_give_the_pose_drawn_and_sent(room, open_page):
    assert wait_for(lambda: room.vehicle.telemetry().pose.z_m > 0.5, 20)  # airborne
    page, client = open_page(room)
    assert wait_for(lambda: room.frames_shown > 5, 30)
    time.sleep(1.0)
    close_notifications(page)
    page.get_by_role("button", name="Freeze frame").click()
    assert wait_for(lambda: room.still is not None, 5)
    corners = true_corners_px(room, room.still.truth)
    box = scene_box(page)
    rng = np.random.default_rng(2)
    for i, (x, y) in enumerate(corners + rng.normal(0, 1.0, corners.shape)):  # a hand's 1 px
        sx, sy = screen_of(room, client, room.plane, x, y, box)
        for _ in range(3):  # wait for each click to arrive (the page throttles pointers)
            page.mouse.click(sx, sy)
            if wait_for(lambda i=i: len(room.clicks) > i or room.estimate is not None, 3.0):
                break
        assert len(room.clicks) == i + 1, (i, room.clicks)
    assert wait_for(lambda: room.estimate is not None, 5)
    e = room.estimate
    dp, da = e.errors()
    assert np.linalg.norm(dp) < 0.06 and np.degrees(np.abs(da)).max() < 2.0, (dp, da)
    assert np.abs(np.array(room.clicks) - corners).max() < 4.0  # the clicks landed right
    # drawn: the estimated camera beside the true one in the diorama
    assert wait_for(lambda: room.est_frustum.visible and room.true_frustum.visible, 3)
    assert np.linalg.norm(np.array(room.est_frustum.position) - room.true_frustum.position) < 0.1
    assert wait_for(lambda: "error" in room.result.content, 3)
    # a sixth click starts again; off the image, nothing happens
    n = len(room.clicks)
    page.mouse.click(box["x"] + box["width"] - 5, box["y"] + 5)
    time.sleep(1.0)
    assert len(room.clicks) == n


def test_detected_corners_reach_a_mavlink_autopilot():
    port = free_port(socket.SOCK_DGRAM)
    peer = MavlinkQuadrotorPeer(f"udpout:127.0.0.1:{port}", "ardupilot").start()
    sim = open_vehicle("sim://quadrotor?scenario=posit_lab&camera=forward")
    try:
        with open_vehicle(f"mavlink://udpin:127.0.0.1:{port}") as mav:
            # the simulated quadrotor's camera, the MAVLink vehicle's link: the room sends
            # what it estimates to whichever vehicle it drives
            sim.arm()
            sim.takeoff(0.6)
            for _ in range(60):
                sim.camera.read()
            room = PoseRoom(mav, sim.camera, load_box_target(), port=0)
            try:
                room.live = room.live or _still(sim)
                est = room.detect_corners()
                assert est is not None, room.messages
                assert wait_for(lambda: peer.counters["vision_estimates"] == 1, 3.0)
                m = peer.last_vision
                assert abs(m.x - est.pose.x_m) < 1e-4 and abs(-m.y - est.pose.y_m) < 1e-4
                truth = sim.telemetry().pose
                assert np.linalg.norm(est.pose.position_m - truth.position_m) < 0.1
            finally:
                room.stop()
    finally:
        sim.close()
        peer.close()


def _still(sim):
    from app.pose.room import Still

    f = sim.camera.read()
    return Still(f.image, sim.telemetry().pose, f.stamp_s)
