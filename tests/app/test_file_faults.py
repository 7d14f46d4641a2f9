"""Bad files given to the product: recordings cut short or damaged (replay), sequence
folders with broken files (the evaluator). Each is a clear error or is read up to what
can be read; nothing crashes, nothing hangs."""

from __future__ import annotations

import json
import random
import shutil
import time

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from app.recording.recorder import SessionRecorder
from app.recording.replay import ReplayCamera, ReplayError, load_recording
from app.session.session import Session
from drivers import open_vehicle
from tracking.cameras import UnifiedCamera
from tracking.errors import ConfigError
from tracking.evaluate import run_tracker
from tracking.evaluation.sequence import InitSpec, SequenceWriter, load_sequence
from tracking.views import VirtualView


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    path = tmp_path_factory.mktemp("rec") / "session.mcap"
    with open_vehicle("sim://skid-steer") as v:
        session = Session(v, v.camera)
        session.recorder = SessionRecorder(path, raw=True, camera_model=v.camera.model)
        for _ in range(12):
            session.step()
        session.recorder.close()
    return path.read_bytes()


def _replay_all(path) -> tuple[int, int]:
    """Load and read every frame; (frames read, frames left out). Raises ReplayError."""
    rec = load_recording(path)
    cam = ReplayCamera(rec, speed=0.0)
    n = 0
    while True:
        try:
            cam.read()
        except StopIteration:
            return n, cam.bad_frames
        n += 1


def test_the_whole_recording_replays(recording, tmp_path):
    p = tmp_path / "ok.mcap"
    p.write_bytes(recording)
    n, bad = _replay_all(p)
    assert n == 12 and bad == 0 and not load_recording(p).cut_short


@settings(
    max_examples=40,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
@given(
    cut=st.floats(0.0, 1.0),
    flips=st.lists(st.tuples(st.floats(0, 1), st.integers(1, 255)), max_size=6),
)
def test_a_cut_or_damaged_recording_replays_what_it_holds_or_says_why(
    recording, tmp_path, cut, flips
):
    data = bytearray(recording[: int(len(recording) * cut)])
    for where, xor in flips:
        if data:
            data[int(where * (len(data) - 1))] ^= xor
    p = tmp_path / "bad.mcap"
    p.write_bytes(bytes(data))
    t0 = time.monotonic()
    try:
        n, bad = _replay_all(p)
        assert 0 <= n <= 12 and n + bad <= 12
    except ReplayError as exc:
        assert str(p) in str(exc)
    assert time.monotonic() - t0 < 10  # never hangs


def test_a_recording_cut_by_a_crash_replays_up_to_its_last_chunk(recording, tmp_path):
    p = tmp_path / "cut.mcap"
    p.write_bytes(recording[: int(len(recording) * 0.7)])
    rec = load_recording(p)
    assert rec.cut_short and 0 < len(rec.stamps_s) < 12


def test_files_that_are_not_recordings_are_refused(tmp_path):
    for name, data in (
        ("empty.mcap", b""),
        ("text.mcap", b"hello"),
        ("png.mcap", cv2.imencode(".png", np.zeros((4, 4), np.uint8))[1].tobytes()),
    ):
        p = tmp_path / name
        p.write_bytes(data)
        with pytest.raises(ReplayError):
            load_recording(p)
    with pytest.raises(ReplayError, match="cannot open"):
        load_recording(tmp_path / "missing.mcap")


@pytest.fixture(scope="module")
def sequence(tmp_path_factory):
    root = tmp_path_factory.mktemp("seq") / "s"
    cam = UnifiedCamera()
    w = SequenceWriter(root, cam, InitSpec(0, VirtualView(0.0, 0.0), (130, 80, 40, 40)))
    rng = np.random.default_rng(0)
    from tracking.frames import Pose

    for i in range(4):
        img = cv2.GaussianBlur(rng.integers(0, 255, (640, 640), dtype=np.uint8), (0, 0), 2)
        w.add(img, i / 15, True, (0.0, 0.0), 5.0, np.zeros((4, 2)), Pose())
    w.close()
    return root


BREAKAGES = {
    "camera.json garbage": lambda r: (r / "camera.json").write_bytes(b"\xff{not json"),
    "camera.json unknown model": lambda r: (r / "camera.json").write_text('{"model": "fish"}'),
    "camera.json negative gamma": lambda r: (r / "camera.json").write_text(
        json.dumps({**json.loads((r / "camera.json").read_text()), "gamma": -1})
    ),
    "init.json wrong types": lambda r: (r / "init.json").write_text(
        '{"frame": "x", "view": 1, "box": []}'
    ),
    "init.json missing": lambda r: (r / "init.json").unlink(),
    "groundtruth cut mid-row": lambda r: (r / "groundtruth.csv").write_text(
        (r / "groundtruth.csv").read_text()[:-20]
    ),
    "groundtruth a word for a number": lambda r: (r / "groundtruth.csv").write_text(
        (r / "groundtruth.csv").read_text().replace("0.000000", "zero", 1)
    ),
    "a frame of garbage bytes": lambda r: (r / "frames" / "000002.png").write_bytes(b"garbage"),
    "a frame of another size": lambda r: cv2.imwrite(
        str(r / "frames" / "000001.png"), np.zeros((10, 10), np.uint8)
    ),
    "a frame missing": lambda r: (r / "frames" / "000001.png").unlink(),
}


@pytest.mark.parametrize("breakage", sorted(BREAKAGES))
def test_a_broken_sequence_folder_is_a_clear_error(sequence, tmp_path, breakage):
    root = tmp_path / "s"
    shutil.copytree(sequence, root)
    BREAKAGES[breakage](root)
    with pytest.raises(ConfigError) as e:
        seq = load_sequence(root)
        run_tracker(seq)
    assert str(root) in str(e.value), e.value


def test_random_bytes_in_any_file_of_a_sequence_are_a_clear_error_or_harmless(sequence, tmp_path):
    rng = random.Random(4)
    files = sorted(p.relative_to(sequence) for p in sequence.rglob("*") if p.is_file())
    for trial in range(30):
        root = tmp_path / f"s{trial}"
        shutil.copytree(sequence, root)
        victim = root / rng.choice(files)
        data = bytearray(victim.read_bytes())
        for _ in range(rng.randint(1, 8)):
            data[rng.randrange(len(data))] = rng.randrange(256)
        victim.write_bytes(bytes(data))
        try:
            run_tracker(load_sequence(root))
        except ConfigError:
            pass  # a clear error; anything else fails the test
