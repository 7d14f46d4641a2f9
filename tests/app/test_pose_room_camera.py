"""The pose room's camera failing: a live stream that goes silent mid-nudge stops the
vehicle, says so once on the page, leaves no stale frame to take a pose from, and the room
goes on (no browser: tests/browser/test_pose_room.py drives the page)."""

from __future__ import annotations

import time

import app.pose.room as room_module
from app.pose.room import PoseRoom
from drivers import open_vehicle
from drivers.cameras.video import VideoCamera
from tests.drivers.helpers import wait_for
from tests.mjpeg_stream import SilentMjpegStream
from tracking.pose.box_target import load_box_target


def test_a_silent_camera_stops_the_nudge_says_so_once_and_the_room_goes_on(monkeypatch):
    monkeypatch.setattr(room_module, "NUDGE_S", 30.0)  # a nudge that outlasts the outage
    source = open_vehicle("sim://skid-steer?scenario=posit_lab&camera=forward")
    frames = [source.camera.read().image for _ in range(30)]
    # the vehicle's simulated clock stands (its own camera is not read), so its deadman
    # never fires: only the room stops it
    vehicle = open_vehicle("sim://skid-steer?scenario=posit_lab&camera=forward")
    with SilentMjpegStream(frames, cut_after=20) as stream:
        camera = VideoCamera(stream.url, model=source.camera.model, stale_s=0.5)
        room = PoseRoom(vehicle, camera, load_box_target(), port=0)
        room.start()
        try:
            assert wait_for(lambda: room.live is not None, 10)
            room.nudge("forward")
            assert wait_for(lambda: vehicle.sim.active_command().forward_m_s > 0, 5)
            assert wait_for(lambda: any("camera:" in m for m in room.messages), 10)
            said = [m for m in room.messages if "camera:" in m]
            assert said == [said[0]] and "vehicle stopped" in said[0], room.messages
            assert vehicle.sim.active_command().is_zero
            assert room.live is None and room.freeze_frame() is None  # nothing stale to use
            time.sleep(1.5)  # failed reads go on: counted, not said again, the room alive
            assert room.camera_faults >= 2 and room._thread.is_alive()
            assert [m for m in room.messages if "camera:" in m] == said
            assert vehicle.sim.active_command().is_zero
        finally:
            room.stop()
            camera.close()
            vehicle.close()
            source.close()
