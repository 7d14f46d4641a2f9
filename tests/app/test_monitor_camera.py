"""The monitor room on a real camera source: frames through OpenCV's VideoCapture (a
Motion-JPEG file, and a Motion-JPEG stream over HTTP that dies mid-run), with lens
distortion undone by the installation's calibration, the camera's pose found on the
table's board, the arm tracked, and a fault stopping a vehicle on a real CAN bus.

The frames are the simulated arm's, spoiled by a known lens distortion and JPEG, so the
truth is known and the room must not know it."""

from __future__ import annotations

import json
import math
import time

import can
import cv2
import numpy as np
import pytest

from app.monitor.cli import main as monitor_main
from app.monitor.envelope import Envelope
from app.monitor.room import MonitorRoom
from app.monitor.watch import CameraWatch
from drivers import VelocityCommand, open_vehicle
from drivers.cameras.video import VideoCamera
from drivers.errors import CameraError
from drivers.sim.arm import BOARD_INNER, BOARD_ORIGIN_M, BOARD_SQUARE_M, arm_rig, render_arm
from drivers.sim.can_peers import AgilexBasePeer
from tests.drivers.helpers import drive_for, wait_for
from tests.mjpeg_stream import SilentMjpegStream
from tracking.arm.install import Undistorter, load_installation
from tracking.arm.model import load_arm_model
from tracking.errors import ConfigError, InstallationError

FPS = 15.0
DISTORTION = [-0.18, 0.05, 0.0008, -0.0005, 0.0]  # a wide-ish lens: ~6 px at the corners


def _install_doc(K) -> dict:
    return {
        "camera": {
            "width": 640,
            "height": 480,
            "K": np.asarray(K).tolist(),
            "distortion": DISTORTION,
        },
        "board": {
            "inner": list(BOARD_INNER),
            "square_m": BOARD_SQUARE_M,
            "origin_m": BOARD_ORIGIN_M.tolist(),
            "row_dir": [1, 0, 0],
            "column_dir": [0, -1, 0],
        },
    }


def _distorter(K, size):
    """Maps that turn an ideal pinhole image into what the distorting lens shows."""
    w, h = size
    u, v = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    pts = np.stack([u, v], axis=-1).reshape(-1, 1, 2)
    ideal = cv2.undistortPoints(pts, K, np.array(DISTORTION), P=K).reshape(h, w, 2)
    return ideal[..., 0].copy(), ideal[..., 1].copy()


class ArmFilm:
    """The simulated arm on a plan that leaves its envelope once, as a lens would show
    it: frame 0 with the arm parked (the board clear), then the plan at FPS."""

    def __init__(self, seconds: float = 8.0, seed: int = 3) -> None:
        self.model = load_arm_model()
        env = Envelope.from_model(self.model)
        self.envelope = env
        self.rig = arm_rig(
            self.model,
            seed,
            seconds,
            1,
            inside=lambda q: env.contains(self.model, q, math.radians(3), 0.03),
        )
        K = self.rig.scene.camera.K
        self.K = K
        self.maps = _distorter(K, (640, 480))
        self.truth = [self.rig.arm.joints_at(k / FPS) for k in range(int(seconds * FPS))]

    def frames(self, lens: bool = True):
        """The film's frames; lens=False: as the ideal pinhole camera K sees them."""
        park = render_arm(self.model, self.rig.scene, self.model.park_rad, self.rig.rng)
        for img in [park] + [
            render_arm(self.model, self.rig.scene, q, self.rig.rng) for q in self.truth
        ]:
            if not lens:
                yield img
                continue
            yield cv2.remap(img, *self.maps, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)

    def first_exit(self) -> int:
        return next(k for k, q in enumerate(self.truth) if self.envelope.violations(self.model, q))


@pytest.fixture(scope="module")
def film():
    return ArmFilm()


@pytest.fixture(scope="module")
def recording(film, tmp_path_factory):
    d = tmp_path_factory.mktemp("armcam")
    path = d / "arm.avi"
    out = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), FPS, (640, 480), False)
    assert out.isOpened()
    for img in film.frames():
        out.write(img)
    out.release()
    install = d / "install.json"
    install.write_text(json.dumps(_install_doc(film.K)))
    return path, install


@pytest.fixture
def agilex():
    bus = can.Bus(interface="virtual", channel="omniteleop-armcam")
    peer = AgilexBasePeer(bus).start()
    vehicle = open_vehicle("can://virtual/omniteleop-armcam?profile=agilex")
    try:
        yield vehicle, peer
    finally:
        vehicle.close()
        peer.close()
        bus.shutdown()


def _rotation_deg(Ra, Rb) -> float:
    c = (np.trace(Ra.T @ Rb) - 1) / 2
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def test_a_recorded_camera_is_calibrated_tracked_and_its_exit_stops_the_vehicle(
    film, recording, agilex
):
    path, install_path = recording
    vehicle, peer = agilex
    watch = CameraWatch(VideoCamera(str(path)), load_installation(install_path))
    # the pose from the board, through the undone distortion and the JPEG
    true_T = film.rig.scene.camera.T_cam_base
    assert _rotation_deg(watch.camera.T_cam_base[:3, :3], true_T[:3, :3]) < 0.3
    assert np.linalg.norm(watch.camera.T_cam_base[:3, 3] - true_T[:3, 3]) < 0.01
    room = MonitorRoom(film.model, port=0, rate_hz=60.0, stop_vehicle=vehicle, watch=watch)
    assert room.arm is None  # only watched: the room drives no arm
    drive_for(vehicle, VelocityCommand(0.5), 0.6)
    assert peer.plant.state.forward_m_s > 0.4
    room.start()
    try:
        assert wait_for(lambda: room.ended, 60)
        hist = list(room._history)
        # every frame of the recording was watched, in order, on the camera's own clock
        assert len(hist) == len(film.truth)
        stamps = np.array([h[0] for h in hist])
        assert np.allclose(np.diff(stamps), 1 / FPS, atol=1e-6)
        est = np.array([h[1] for h in hist])
        assert np.all(np.isnan([h[2] for h in hist]))  # no truth from a real camera
        err = np.degrees(np.abs(est - np.array(film.truth)))
        print(
            "camera room: joint error median",
            np.median(err, axis=0).round(2),
            "deg, RMS",
            np.sqrt(np.mean(err**2, axis=0)).round(2),
        )
        assert np.all(np.median(err, axis=0) < 1.0), np.median(err, axis=0)
        # the exit is a fault within two frames, and the stop reached the bus
        faults = room.monitor.faults
        assert faults and faults[0].stop_sent
        k_fault = int(round((faults[0].stamp_s - stamps[0]) * FPS))
        assert film.first_exit() <= k_fault + 1 and k_fault <= film.first_exit() + 2
        assert wait_for(lambda: peer.plant.state.forward_m_s == 0, 1.0)
        recovery = room.monitor.recovery_position()
        assert recovery is not None and not room.envelope.violations(room.model, recovery)
        assert room.go_to_recovery() is not None  # offered; the operator moves the arm
        assert any("recording ended" in line for line in room.log)
    finally:
        room.stop()


def test_a_live_stream_that_goes_silent_stops_the_vehicle(film, recording, agilex):
    _, install_path = recording
    vehicle, peer = agilex
    with SilentMjpegStream(list(film.frames())[:40], cut_after=30, fps_hz=FPS) as stream:
        camera = VideoCamera(stream.url, stale_s=0.5)
        try:
            assert camera.live
            room = MonitorRoom(
                film.model,
                port=0,
                stop_vehicle=vehicle,
                watch=CameraWatch(camera, load_installation(install_path)),
            )
            room.start()
            try:
                assert wait_for(lambda: room.frames > 10, 20)
                drive_for(vehicle, VelocityCommand(0.5), 0.6)
                # the link goes silent at frame 30: within the stale time the room says so
                # and the stop is on the bus
                assert wait_for(lambda: any("camera:" in line for line in room.log), 10)
                assert wait_for(lambda: peer.plant.state.forward_m_s == 0, 1.0)
                line = next(line for line in room.log if "camera:" in line)
                assert "FAULT" in line and "machine stopped" in line
                n = len([line for line in room.log if "camera:" in line])
                time.sleep(1.0)  # said once per outage, not once per frame
                assert len([line for line in room.log if "camera:" in line]) == n
                assert camera.frames_read <= 30
            finally:
                room.stop()
        finally:
            camera.close()


def test_the_undistortion_puts_the_board_back_on_the_pinhole(film, recording):
    _, install_path = recording
    install = load_installation(install_path)
    und = Undistorter(install)
    raw = next(film.frames())
    pattern = BOARD_INNER

    def corners(img):
        ok, c = cv2.findChessboardCorners(img, pattern)
        assert ok
        crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 40, 0.01)
        return cv2.cornerSubPix(img, c, (5, 5), (-1, -1), crit)

    # where the ideal pinhole camera (the undistorted images' K, the true pose) puts them
    T = film.rig.scene.camera.T_cam_base
    pts = install.board.points_base() @ T[:3, :3].T + T[:3, 3]

    def worst(c, K):  # OpenCV may start from any corner of the grid
        ideal = (pts[:, :2] / pts[:, 2:]) * [K[0, 0], K[1, 1]] + K[:2, 2]
        g = c.reshape(pattern[1], pattern[0], 2)
        orders = (g, g[::-1], g[:, ::-1], g[::-1, ::-1])
        return min(np.abs(o.reshape(-1, 2) - ideal).max() for o in orders)

    e, e_raw = worst(corners(und(raw)), und.K), worst(corners(raw), und.K)
    # the floor: the detector on the frame the ideal camera K saw (blur, noise)
    e_floor = worst(corners(next(film.frames(lens=False))), film.K)
    print(
        f"board corners off the pinhole: raw {e_raw:.2f} px, undistorted {e:.2f} px,"
        f" ideal camera {e_floor:.2f} px"
    )
    assert e < e_floor + 0.15 and e_raw > 2 * e


def test_bad_installation_files_are_refused_with_the_reason(tmp_path, film):
    def write(doc) -> str:
        p = tmp_path / "install.json"
        p.write_text(doc if isinstance(doc, str) else json.dumps(doc))
        return str(p)

    good = _install_doc(film.K)
    assert load_installation(write(good)).board.inner == BOARD_INNER
    with pytest.raises(InstallationError, match="not JSON"):
        load_installation(write("{nope"))
    with pytest.raises(InstallationError, match="cannot read"):
        load_installation(tmp_path / "missing.json")

    def spoiled(section, key, value):  # the good file with one field changed (None: gone)
        doc = json.loads(json.dumps(good))
        if key is None:
            del doc[section]
        else:
            doc[section][key] = value
        return doc

    for section, key, value, reason in (
        ("camera", "K", [[0, 0, 320], [0, 0, 240], [0, 0, 1]], "fx, fy > 0"),
        ("camera", "distortion", [0.1, 0.2, 0.3], "coefficients"),
        ("board", None, None, "board"),
        ("board", "column_dir", [1, 1, 0], "perpendicular"),
    ):
        with pytest.raises(InstallationError, match=reason):
            load_installation(write(spoiled(section, key, value)))


def test_intrinsics_from_an_opencv_calibration_file(tmp_path, film):
    yml = tmp_path / "intrinsics.yml"
    fs = cv2.FileStorage(str(yml), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", 640)
    fs.write("image_height", 480)
    fs.write("camera_matrix", np.asarray(film.K))
    fs.write("distortion_coefficients", np.array(DISTORTION).reshape(5, 1))
    fs.release()
    doc = _install_doc(film.K)
    doc["camera"] = {"opencv_file": "intrinsics.yml"}
    (tmp_path / "install.json").write_text(json.dumps(doc))
    install = load_installation(tmp_path / "install.json")
    assert np.allclose(install.K, film.K) and np.allclose(install.distortion, DISTORTION)
    assert (install.width, install.height) == (640, 480)


def test_cameras_that_cannot_be_had(tmp_path, recording, capsys):
    with pytest.raises(ConfigError, match="no such video file"):
        VideoCamera(str(tmp_path / "none.avi"))
    junk = tmp_path / "junk.avi"
    junk.write_bytes(b"\x00garbage" * 100)
    with pytest.raises(CameraError, match="cannot open"):
        VideoCamera(str(junk))
    _, install_path = recording
    assert monitor_main(["--camera", str(junk), "--install", str(install_path)]) == 2
    assert "cannot open" in capsys.readouterr().err
    # a video without the board cannot place the camera
    blank = tmp_path / "blank.avi"
    out = cv2.VideoWriter(str(blank), cv2.VideoWriter_fourcc(*"MJPG"), FPS, (640, 480), False)
    for _ in range(5):
        out.write(np.full((480, 640), 90, np.uint8))
    out.release()
    assert monitor_main(["--camera", str(blank), "--install", str(install_path)]) == 2
    assert "board" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        monitor_main(["--camera", str(blank)])  # the installation is needed
