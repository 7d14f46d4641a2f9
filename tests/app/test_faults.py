"""Faults during a drive: the camera unplugged and back, the disk full while recording,
the app killed with a base on its drive bus. Each time the vehicle stops, what was
recorded reads back, and the vehicle stays stopped until the operator resumes. (A CAN
bus-off and a MAVLink link lost and back: tests/drivers.)"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import threading
import time

import numpy as np
import pytest

from app.recording.recorder import SessionRecorder
from app.recording.replay import load_recording
from app.session.intents import Designate, Resume, TakeControl
from app.session.session import Session
from drivers import open_vehicle
from drivers.cameras import CameraSource
from drivers.errors import CameraError
from drivers.sim.can_peers import AgilexBasePeer, SerialFramedSocket
from tests.drivers.helpers import wait_for
from tests.fleet.helpers import AgentProcess, Operator, console_link
from tests.sessions import poster_designation


class FlakyCamera(CameraSource):
    """A camera that goes silent (CameraError, as a live source's 1 s of silence) while
    `unplugged` is set, and comes back."""

    def __init__(self, inner) -> None:
        self.inner, self.model = inner, inner.model
        self.unplugged = threading.Event()

    def read(self):
        if self.unplugged.is_set():
            time.sleep(0.05)
            raise CameraError("no frame for 1.0 s (unplugged?)")
        return self.inner.read()


def _running(session):
    stop = threading.Event()
    loop = threading.Thread(target=session.run, args=(stop,), daemon=True)
    loop.start()
    return stop, loop


def moving(vehicle) -> bool:
    return vehicle.sim.last_command.forward_m_s > 0.05


def test_a_camera_unplugged_and_back_stops_the_vehicle_until_resumed():
    vehicle = open_vehicle("sim://skid-steer?realtime=1")
    camera = FlakyCamera(vehicle.camera)
    session = Session(vehicle, camera)
    stop, loop = _running(session)
    try:
        session.post(Designate(poster_designation(vehicle.sim, "poster-astronaut")))
        assert wait_for(lambda: moving(vehicle), 10), session.mode_status
        camera.unplugged.set()
        assert wait_for(lambda: vehicle.sim.last_command.is_zero and session.estopped, 1.0)
        time.sleep(1.0)
        assert loop.is_alive() and session.camera_faults > 3  # it keeps trying
        camera.unplugged.clear()  # back
        time.sleep(1.0)
        assert session.estopped and vehicle.sim.last_command.is_zero  # stays stopped
        assert any("camera lost" in t for t in session.notices_since(0)[1])
        session.post(Resume())
        assert wait_for(lambda: not session.estopped, 2)
        session.post(Designate(poster_designation(vehicle.sim, "poster-astronaut")))
        assert wait_for(lambda: moving(vehicle), 10)
    finally:
        stop.set()
        loop.join(timeout=5)
        vehicle.close()


@pytest.fixture
def small_disk(tmp_path):
    """A 4 MB filesystem (tmpfs): a raw recording fills it within seconds."""
    if os.geteuid() != 0:
        pytest.skip("mounting a small filesystem needs root")
    d = tmp_path / "disk"
    d.mkdir()
    subprocess.run(["mount", "-t", "tmpfs", "-o", "size=4m", "tmpfs", str(d)], check=True)
    yield d
    subprocess.run(["umount", "-l", str(d)], check=False)


def test_a_full_disk_while_recording_stops_the_vehicle_and_the_recording_reads_back(small_disk):
    vehicle = open_vehicle("sim://skid-steer?realtime=1")
    session = Session(vehicle, vehicle.camera)
    path = small_disk / "session.mcap"
    session.recorder = SessionRecorder(path, raw=True, camera_model=vehicle.camera.model)
    stop, loop = _running(session)
    try:
        session.post(Designate(poster_designation(vehicle.sim, "poster-astronaut")))
        assert wait_for(lambda: session.recorder.error is not None, 30)
        assert wait_for(lambda: session.estopped and vehicle.sim.last_command.is_zero, 1.0)
        assert any("recording stopped" in t for t in session.notices_since(0)[1])
        assert "No space" in str(session.recorder.error)
        time.sleep(0.5)
        assert loop.is_alive() and session.estopped  # the loop goes on, stopped
    finally:
        stop.set()
        loop.join(timeout=5)
        session.recorder.close()
        vehicle.close()
    rec = load_recording(path)  # what reached the disk, up to its last whole chunk
    assert rec.cut_short and len(rec.stamps_s) >= 3


def test_the_app_killed_mid_drive_the_base_stops_by_itself(tmp_path):
    """An agent drives an AgileX base on a CAN bus (python-can's serial framing over
    TCP) from a recorded camera; killed (SIGKILL), nothing stops the stream but the
    base's own 500 ms timeout, which does: within it."""
    from drivers.sim.record import record

    seq = record("street", tmp_path / "seq", duration_s=12.0, progress=False)
    server = socket.create_server(("127.0.0.1", 0))
    port = server.getsockname()[1]
    peers = []

    def accept():
        conn, _ = server.accept()
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        peers.append(AgilexBasePeer(SerialFramedSocket(conn)).start())

    threading.Thread(target=accept, daemon=True).start()
    agent = AgentProcess(
        "base-1",
        "--vehicle",
        f"can://serial/socket://127.0.0.1:{port}?profile=agilex",
        "--camera",
        str(seq),
    )
    try:
        assert wait_for(lambda: peers, 10)
        peer = peers[0]
        with console_link(agent.endpoint, "base-1", "desk") as link:
            op = Operator(link)
            link.post(TakeControl(op.name, agent.token))
            assert wait_for(lambda: link.snapshot().control.owner == op.name, 5)
            link.post(Designate(_init_corners(seq), operator=op.name))
            assert wait_for(lambda: peer.plant.state.forward_m_s > 0.05, 10), (
                link.snapshot().mode_status
            )
            os.kill(agent.proc.pid, signal.SIGKILL)
            t0 = time.monotonic()
            # the base's own deadman: its command to the wheels is zero within its timeout
            assert wait_for(lambda: peer.plant.cmd.is_zero, 1.0)
            assert time.monotonic() - t0 < 0.5 + 0.1  # the timeout and a tick (100 Hz)
            assert wait_for(lambda: abs(peer.plant.state.forward_m_s) < 1e-6, 2.0)  # at rest
            op.stop()
    finally:
        agent.stop()
        server.close()
        for p in peers:
            p.close()


def _init_corners(seq) -> np.ndarray:
    """The designated box of a sequence's init.json as corner directions (rad)."""
    from tracking.evaluation.sequence import load_sequence
    from tracking.frames import ray_to_direction

    s = load_sequence(seq)
    x, y, w, h = s.init.box
    px = np.array([[x, y], [x + w, y], [x + w, y + h], [x, y + h]])
    az, el = ray_to_direction(s.init.view.pixel_to_ray(px))
    return np.stack([az, el], axis=-1)
