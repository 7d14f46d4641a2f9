"""open_camera: every kind of source with its calibration, colour kept for the operator
and grey for the tracker, and the mistakes an integrator makes refused at start-up."""

from __future__ import annotations

import json
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import cv2
import numpy as np
import pytest

from app.console.page import _rgb
from app.session.link import LocalLink
from app.session.session import Session
from drivers import open_vehicle
from drivers.cameras.opener import open_camera, parse_mount
from drivers.cameras.sequence import SequenceCamera
from drivers.cameras.video import VideoCamera
from drivers.errors import CameraError
from drivers.sim.record import record
from tracking.cameras import MountedCamera, UnifiedCamera
from tracking.errors import CameraModelError, ConfigError
from tracking.evaluation.reproject import reproject_sequence
from tracking.evaluation.sequence import load_sequence

EQUIRECT = {"model": "equirectangular", "width": 960, "height": 480}


@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    """A short recorded scene, and the same as a colour 360-degree camera's frames."""
    root = tmp_path_factory.mktemp("sources")
    omni = record("smooth_approach", root / "omni", duration_s=1.0, progress=False)
    from tracking.cameras import camera_from_dict

    pano = reproject_sequence(omni, root / "pano", camera_from_dict(EQUIRECT), colour=True)
    return root, omni, pano


def test_a_sequence_folder_carries_its_model(scenes):
    _, omni, _ = scenes
    cam = open_camera(str(omni), realtime=False)
    assert isinstance(cam, SequenceCamera) and isinstance(cam.model, UnifiedCamera)
    f = cam.read()
    assert f.image.ndim == 2 and f.colour is None  # the simulator's camera is grey
    with pytest.raises(ConfigError, match="carries its own camera.json"):
        open_camera(str(omni), calibration=str(omni / "camera.json"))
    turned = open_camera(str(omni), mount_rpy_deg=(0.0, 0.0, 30.0), realtime=False)
    assert isinstance(turned.model, MountedCamera)


def test_a_colour_sequence_keeps_its_colour(scenes):
    _, _, pano = scenes
    cam = open_camera(str(pano), realtime=False)
    f = cam.read()
    assert f.colour is not None and f.colour.shape == (480, 960, 3)
    assert np.array_equal(f.image, cv2.cvtColor(f.colour, cv2.COLOR_BGR2GRAY))


def test_an_image_sequence_with_a_calibration(scenes, tmp_path):
    _, _, pano = scenes
    pattern = str(pano / "frames" / "%06d.png")
    cam = open_camera(pattern, calibration="equirectangular")
    try:
        assert (cam.model.width, cam.model.height) == (960, 480)  # the size from the frames
        f = cam.read()
        assert f.colour is not None and f.picture is f.colour
        # a calibration for other frames is refused, naming both sizes
        (tmp_path / "camera.json").write_text(json.dumps(dict(EQUIRECT, width=1440, height=720)))
        with pytest.raises(CameraModelError, match="1440x720 frames, the camera gives 960x480"):
            open_camera(pattern, calibration=str(tmp_path / "camera.json"))
        with pytest.raises(ConfigError, match="needs --calibration"):
            open_camera(pattern)
    finally:
        cam.close()


def test_a_video_file(scenes, tmp_path):
    _, omni, _ = scenes
    seq = load_sequence(omni)
    path = tmp_path / "omni.avi"
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 15.0, (640, 640))
    for i in range(len(seq.frame_paths)):
        w.write(cv2.cvtColor(seq.image(i), cv2.COLOR_GRAY2BGR))
    w.release()
    cam = open_camera(str(path), calibration=str(omni / "camera.json"))
    try:
        f = cam.read()
        # a grey camera sent as BGR stays grey: nothing is gained by three equal channels
        assert f.colour is None and f.image.shape == (640, 640)
        assert isinstance(cam.model, UnifiedCamera)
    finally:
        cam.close()


def test_mount_strings():
    assert parse_mount("0,-90,180") == (0.0, -90.0, 180.0)
    for bad in ("1,2", "a,b,c", "0,0,1000", ""):
        with pytest.raises(ConfigError, match="ROLL,PITCH,YAW"):
            parse_mount(bad)


class _Mjpeg(BaseHTTPRequestHandler):
    frames: list[bytes] = []
    count = 600  # frames sent, then the stream ends

    def do_GET(self):  # noqa: N802 - the http.server API
        self.send_response(200)
        self.send_header("Content-Type", "multipart/x-mixed-replace; boundary=frame")
        self.end_headers()
        for k in range(self.count):
            jpg = self.frames[k % len(self.frames)]
            head = b"--frame\r\nContent-Type: image/jpeg\r\nContent-Length: %d\r\n\r\n"
            try:
                self.wfile.write(head % len(jpg) + jpg + b"\r\n")
            except OSError:
                return
            time.sleep(1 / 15)

    def log_message(self, *args):
        pass


def test_a_live_colour_stream_through_the_session(scenes, tmp_path):
    """An IP camera's MJPEG stream (a 360-degree camera): the session tracks on grey,
    the operator's panorama and view are in colour, with red where red is."""
    _, _, pano = scenes
    seq = load_sequence(pano)
    frames = []
    for i in range(len(seq.frame_paths)):
        img = seq.raw_image(i).copy()
        img[:20, :20] = (0, 0, 255)  # a red corner (BGR): the colours must not swap
        frames.append(cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 95])[1].tobytes())
    _Mjpeg.frames = frames
    srv = ThreadingHTTPServer(("127.0.0.1", 0), _Mjpeg)
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    cal = tmp_path / "camera.json"
    cal.write_text(json.dumps(EQUIRECT))
    camera = open_camera(f"http://127.0.0.1:{srv.server_port}/360.mjpg", calibration=str(cal))
    vehicle = open_vehicle("sim://skid-steer?realtime=1")
    session = Session(vehicle, camera)
    stop = threading.Event()
    loop = threading.Thread(target=session.run, args=(stop,), daemon=True)
    loop.start()
    try:
        link = LocalLink(session)
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and (
            session.snapshot is None or session.snapshot.frame is None
        ):
            time.sleep(0.05)
        snap = session.snapshot
        assert snap.frame.colour is not None and snap.frame.image.ndim == 2
        pano_img, view_img, _ = link.pictures(snap)
        assert pano_img.ndim == 3 and view_img.ndim == 3
        rgb = _rgb(link.raw(snap))
        r, g, b = rgb[5, 5]
        assert r > 200 and g < 60 and b < 60, rgb[5, 5]
    finally:
        stop.set()
        loop.join(timeout=5)
        session.close()
        camera.close()
        srv.shutdown()


class _Unplugged(_Mjpeg):
    """A stream that sends `count` frames, then hangs up (the camera unplugged)."""

    count = 20


def test_a_camera_unplugged_is_an_error_and_plugged_back_gives_frames_again():
    img = np.full((120, 160), 90, np.uint8)
    cv2.circle(img, (80, 60), 30, 200, -1)
    _Unplugged.frames = [cv2.imencode(".jpg", img)[1].tobytes()]
    srv = ThreadingHTTPServer(("127.0.0.1", 0), _Unplugged)
    port = srv.server_port
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    cam = VideoCamera(f"http://127.0.0.1:{port}/cam.mjpg", stale_s=1.0, reopen_s=0.5)
    try:
        assert cam.read().image.shape == (120, 160)
        srv.shutdown()  # unplugged: the stream ends and nothing answers on the port
        srv.server_close()
        with pytest.raises(CameraError, match="no frame"):
            for _ in range(100):
                cam.read()
        # plugged back in (the same address): the reader finds it and frames come again
        srv = ThreadingHTTPServer(("127.0.0.1", port), _Unplugged)
        _Unplugged.count = 600
        threading.Thread(target=srv.serve_forever, daemon=True).start()
        got = None
        deadline = time.monotonic() + 15
        while got is None and time.monotonic() < deadline:
            try:
                got = cam.read()
            except CameraError:
                pass
        assert got is not None and cam.reopens >= 1
        assert float(got.image[60, 80]) > 150  # the picture, not garbage
    finally:
        cam.close()
        srv.shutdown()
        srv.server_close()
