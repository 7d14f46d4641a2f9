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

from app.recording.recorder import SessionRecorder
from app.session.intents import Designate, SetSpeedLimit
from app.session.session import Session
from drivers import open_vehicle
from tracking.views import Panorama


def record(path, before, after, speed_limit=None, panorama_width=None, **options):
    """A loopback session recorded to path (raw frames, camera model): `before` cycles,
    a designation, `after` cycles. Returns (session, panorama or None)."""
    vehicle = open_vehicle("sim://skid-steer?scenario=smooth_approach")
    session = Session(vehicle, vehicle.camera)
    pano = Panorama(vehicle.camera.model, panorama_width) if panorama_width else None
    session.recorder = SessionRecorder(
        path, pano, raw=True, camera_model=vehicle.camera.model, **options
    )
    try:
        for _ in range(before):
            session.step()
        if speed_limit is not None:
            session.inbox.put(SetSpeedLimit(speed_limit))
        session.inbox.put(Designate(np.radians([[10, 5], [-10, 5], [-10, -5], [10, -5]])))
        for _ in range(after):
            session.step()
    finally:
        session.recorder.close()
        vehicle.close()
    return session, pano


def test_a_session_is_recorded_and_reads_back(tmp_path):
    path = tmp_path / "session.mcap"
    session, pano = record(path, 0, 40, speed_limit=0.3, panorama_width=512, image_rate_hz=5.0)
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
    assert len(by_topic["/camera/raw"]) == 40  # every frame, for a replay to re-track
    kinds = [d["kind"] for _, d in by_topic["/intent"]]
    assert kinds == ["SetSpeedLimit", "Designate"]
    # log time is the wall clock, publish time the frame's stamp
    m0 = by_topic["/command"][0][0]
    assert abs(m0.log_time / 1e9 - time.time()) < 600
    assert session.recorder.dropped == 0


def recording_app(path, seconds_s: float) -> subprocess.Popen:
    """`python -m app --record path` on the simulator, once it has recorded for about
    seconds_s (after its first 20 kB)."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "app", "--port", "0", "--record", str(path)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and (not path.exists() or path.stat().st_size < 20_000):
        time.sleep(0.2)
    time.sleep(seconds_s)
    return proc


def test_a_recording_killed_mid_run_keeps_all_but_its_last_second(tmp_path):
    path = tmp_path / "crash.mcap"
    proc = recording_app(path, 3.0)
    try:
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


def test_a_second_ctrl_c_in_the_shutdown_still_finishes_the_recording(tmp_path):
    path = tmp_path / "impatient.mcap"
    proc = recording_app(path, 2.0)
    try:
        proc.send_signal(signal.SIGINT)
        time.sleep(0.02)  # the shutdown under way (it takes about 0.1 s): an impatient press
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    # 0, or killed by the press once the interpreter's own teardown had begun
    assert proc.returncode in (0, -signal.SIGINT), err
    with open(path, "rb") as f:  # a whole file: the summary and footer were written
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics.message_count > 100, err


def test_a_replay_re_tracks_the_recorded_decisions(tmp_path):
    from app.recording.replay import retrack

    path = tmp_path / "replayable.mcap"
    session, _ = record(path, 5, 45, queue_max=10_000)
    assert session.recorder.dropped == 0
    recorded, again = retrack(path)
    assert len(recorded) == len(again) >= 40
    # the same frames, the same designation on the same frame: the same decisions
    for (s0, a), (s1, b) in zip(recorded, again, strict=True):
        assert abs(s0 - s1) < 1e-6 and a["status"] == b["status"]
        assert a["azimuth_rad"] == b["azimuth_rad"] and a["correlation"] == b["correlation"]


def test_replay_refuses_what_it_cannot_replay(tmp_path):
    vehicle = open_vehicle("sim://skid-steer")
    session = Session(vehicle, vehicle.camera)
    path = tmp_path / "no_raw.mcap"
    session.recorder = SessionRecorder(path, None, raw=False, camera_model=vehicle.camera.model)
    for _ in range(3):
        session.step()
    session.recorder.close()
    vehicle.close()
    (tmp_path / "junk.mcap").write_bytes(b"not an mcap file at all")
    for f, match in ((path, "--record-raw"), (tmp_path / "junk.mcap", "not a readable MCAP")):
        r = subprocess.run(
            [sys.executable, "-m", "app", "replay", str(f), "--port", "0"],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert r.returncode == 2 and match in r.stderr, r.stderr
        assert len(r.stderr.strip().splitlines()) == 1
