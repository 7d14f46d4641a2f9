"""Session recording: a loopback session written to MCAP and read back with the mcap
reader (what Foxglove reads); a recording killed mid-run keeps all but its last second."""

import base64
import json
import os
import signal
import subprocess
import sys
import time

import cv2
import numpy as np
from mcap.reader import make_reader
from mcap.records import Message
from mcap.stream_reader import StreamReader

from app.intents import Designate, SetSpeedLimit
from app.recorder import SessionRecorder
from app.session import Session
from drivers import open_vehicle
from tracking.omnicam import Panorama


def test_a_session_is_recorded_and_reads_back(tmp_path):
    vehicle = open_vehicle("sim://skid-steer?scenario=smooth_approach")
    session = Session(vehicle, vehicle.camera)
    pano = Panorama(vehicle.camera.model, 512)
    path = tmp_path / "session.mcap"
    session.recorder = SessionRecorder(path, pano, image_rate_hz=5.0, raw=True)
    try:
        session.inbox.put(SetSpeedLimit(0.3))
        corners = np.radians([[10, 5], [-10, 5], [-10, -5], [10, -5]])
        session.inbox.put(Designate(corners))
        for _ in range(40):
            session.step()
    finally:
        session.recorder.close()
        vehicle.close()
    by_topic: dict[str, list] = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        schemas = {s.name for s in summary.schemas.values()}
        assert {"foxglove.CompressedImage", "foxglove.Log", "omniteleop.VelocityCommand"} <= schemas
        for _, channel, message in reader.iter_messages():
            by_topic.setdefault(channel.topic, []).append((message, json.loads(message.data)))
    # every cycle's command, as the session sent it
    commands = [d for _, d in by_topic["/command"]]
    assert len(commands) == 40
    sent = [c for _, c in session.sent[-40:]]
    assert [c["forward_m_s"] for c in commands] == [c.forward_m_s for c in sent]
    assert len(by_topic["/telemetry"]) == 40 and len(by_topic["/session"]) == 40
    assert by_topic["/track"], "the designated target's track"
    # images at the chosen rate over the frames' own clock, decodable
    frames = by_topic["/camera/panorama"]
    stamps = [m.publish_time / 1e9 for m, _ in by_topic["/session"]]
    expected = (stamps[-1] - stamps[0]) * 5.0 + 1
    assert abs(len(frames) - expected) <= 1.5
    img = cv2.imdecode(np.frombuffer(base64.b64decode(frames[0][1]["data"]), np.uint8), 0)
    assert img.shape == (pano.height, pano.width)
    assert len(by_topic["/camera/raw"]) == len(frames)
    kinds = [d["kind"] for _, d in by_topic["/intent"]]
    assert kinds == ["SetSpeedLimit", "Designate"]
    # log time is the wall clock, publish time the frame's stamp
    m0 = by_topic["/command"][0][0]
    assert abs(m0.log_time / 1e9 - time.time()) < 600
    assert session.recorder.dropped == 0


def test_a_recording_killed_mid_run_keeps_all_but_its_last_second(tmp_path):
    path = tmp_path / "crash.mcap"
    proc = subprocess.Popen(
        [sys.executable, "-m", "app", "--port", "0", "--record", str(path)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and (not path.exists() or path.stat().st_size < 20_000):
            time.sleep(0.2)
        time.sleep(3.0)
        killed_at = time.time()
        os.kill(proc.pid, signal.SIGKILL)  # no close, no summary, no footer
    finally:
        proc.wait(timeout=10)
    # the file ends mid-record (no summary, no footer): read its chunks as a stream, the
    # way `mcap recover` does, until the cut
    times = []
    with open(path, "rb") as f:
        try:
            for record in StreamReader(f, skip_magic=False).records:  # chunks opened
                if isinstance(record, Message):
                    times.append(record.log_time)
        except Exception:  # noqa: BLE001 - the cut itself
            pass
    assert len(times) > 100, "the recording was not kept"
    assert killed_at - max(times) / 1e9 < 1.5  # at most about a second (0.5 s flushes) lost
