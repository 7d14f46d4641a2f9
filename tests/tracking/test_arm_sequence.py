"""The watched-arm sequence format: the recorder writes it, `python -m
tracking.arm_evaluate` reads it (the arm and the installation from the sequence), the
scores are the format's, bad sequences are clear errors, and the board step finds small,
soft and partly hidden boards."""

from __future__ import annotations

import csv
import json
import math
import shutil
import subprocess
import sys

import cv2
import numpy as np
import pytest

from drivers.sim.arm import BOARD_INNER, ArmScene, board_points_base, render_arm
from drivers.sim.arm_record import SCENARIOS, record_arm
from tracking.arm.model import (
    camera_from_chessboard,
    find_chessboard,
    load_arm_model,
    look_at_camera,
)
from tracking.arm.sequence import load_arm_sequence
from tracking.arm_evaluate import run_arm_tracker, score_rows
from tracking.errors import CalibrationError, SequenceError
from tracking.evaluation.arm_scores import LOST, TRACKING, UNTRUSTED, score_arm

MODEL = load_arm_model()


@pytest.fixture(scope="module")
def plain(tmp_path_factory):
    return record_arm(tmp_path_factory.mktemp("arm") / "plain", frames=90, seed=5)


def test_the_recorder_writes_the_format(plain):
    for name in ("arm.json", "install.json", "groundtruth.csv", "init.json"):
        assert (plain / name).is_file(), name
    rows = list(csv.DictReader((plain / "groundtruth.csv").open()))
    assert list(rows[0]) == ["frame", "time_s", "joint0_deg", "joint1_deg", "joint2_deg"]
    assert len(rows) == 90 == len(list((plain / "frames").glob("*.png")))
    park = [float(rows[0][f"joint{k}_deg"]) for k in range(3)]
    assert np.allclose(park, np.degrees(MODEL.park_rad))  # frame 0: parked, board clear
    d = json.loads((plain / "install.json").read_text())
    assert d["board"]["inner"] == list(BOARD_INNER) and len(d["camera"]["distortion"]) == 5


def test_the_evaluator_end_to_end(plain, tmp_path):
    out = tmp_path / "results.csv"
    done = subprocess.run(
        [sys.executable, "-m", "tracking.arm_evaluate", str(plain), "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    head = out.read_text().splitlines()[0]
    assert head == "frame,status,joint0_deg,joint1_deg,joint2_deg,time_ms"
    assert "coverage" in done.stdout
    seq = load_arm_sequence(plain)
    s = score_rows(seq, run_arm_tracker(seq))
    assert s.frames == 90 and s.coverage >= 0.9 and s.false_trust == 0.0
    assert max(s.rms_tracking_deg) < 0.5, s.rms_tracking_deg
    by_hand = score_rows(seq, run_arm_tracker(seq, start_by_hand=True))
    assert by_hand.coverage >= s.coverage - 0.02


def test_another_arm_comes_from_the_sequence(tmp_path):
    seq_dir = record_arm(tmp_path / "long", frames=45, seed=2, scenario="long_reach")
    seq = load_arm_sequence(seq_dir)
    assert seq.arm.name == "long_reach"
    s = score_rows(seq, run_arm_tracker(seq))
    assert s.coverage > 0.8 and max(s.rms_tracking_deg) < 0.6


def test_scores_as_the_format_defines_them():
    truth = np.zeros((10, 3))
    est = np.zeros((10, 3))
    est[1] = [359.5, 0.0, 0.0]  # wraps: 0.5 degrees off
    est[2] = [0.0, 6.0, 0.0]  # trusted but wrong: false trust
    status = [TRACKING] * 8 + [UNTRUSTED, LOST]
    est[9] = np.nan
    s = score_arm(status, est, truth, np.arange(10.0))
    assert s.coverage == pytest.approx(0.8)
    assert s.false_trust == pytest.approx(1 / 8)
    assert s.success_at[0.5] == pytest.approx(0.7)  # 7 trusted within 0.5 degrees
    assert s.success_at[0.0] == pytest.approx(0.6)
    assert s.rms_tracking_deg[1] == pytest.approx(math.sqrt(36 / 8))
    assert 0.6 < s.auc < 0.8 and s.time_ms_median == pytest.approx(4.5)


def test_a_missing_row_counts_as_lost(plain):
    seq = load_arm_sequence(plain)
    rows = run_arm_tracker(seq)
    full = score_rows(seq, rows)
    cut = score_rows(seq, rows[:45])
    assert cut.coverage < full.coverage and cut.coverage <= 0.5 + 1e-9


def _copy(src, dst):
    shutil.copytree(src, dst)
    return dst


def test_bad_sequences_are_clear_errors(plain, tmp_path):
    # a truth with fewer columns than the arm's joints
    a = _copy(plain, tmp_path / "a")
    rows = list(csv.reader((a / "groundtruth.csv").open()))
    with (a / "groundtruth.csv").open("w", newline="") as f:
        csv.writer(f).writerows([r[:-1] for r in rows])
    with pytest.raises(SequenceError, match="one per joint"):
        load_arm_sequence(a)
    # the installation names a board that is not in the images
    b = _copy(plain, tmp_path / "b")
    inst = json.loads((b / "install.json").read_text())
    inst["board"]["inner"] = [9, 6]
    (b / "install.json").write_text(json.dumps(inst))
    with pytest.raises(SequenceError, match="no 9x6 board"):
        run_arm_tracker(load_arm_sequence(b))
    # the installation's camera is another size than the frames
    c = _copy(plain, tmp_path / "c")
    inst = json.loads((c / "install.json").read_text())
    inst["camera"]["width"] = 800
    (c / "install.json").write_text(json.dumps(inst))
    with pytest.raises(SequenceError, match="install.json's camera is 800x480"):
        run_arm_tracker(load_arm_sequence(c))
    d = _copy(plain, tmp_path / "d")
    (d / "init.json").unlink()
    with pytest.raises(SequenceError, match="needs init.json"):
        run_arm_tracker(load_arm_sequence(d), start_by_hand=True)
    bad = subprocess.run(
        [sys.executable, "-m", "tracking.arm_evaluate", str(b)], capture_output=True, text=True
    )
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1


def _pose_error(cam, truth):
    dT = cam.T_cam_base @ np.linalg.inv(truth.T_cam_base)
    angle = math.degrees(math.acos(min(1.0, (np.trace(dT[:3, :3]) - 1) / 2)))
    return angle, float(np.linalg.norm(dT[:3, 3]))


def test_a_small_soft_board_and_a_hidden_margin_are_found():
    # squares of about 12 px under a soft lens (blur sigma 1.2 px)
    far = look_at_camera([1.8, -1.35, 1.15], [0.35, -0.3, 0.0], 560.0)
    img = render_arm(MODEL, ArmScene(far, seed=3), MODEL.park_rad, np.random.default_rng(3))
    assert not cv2.findChessboardCorners(img, BOARD_INNER)[0]  # the classic detector alone fails
    corners = find_chessboard(img, BOARD_INNER)
    step = np.median(np.linalg.norm(np.diff(corners.reshape(6, 7, 2), axis=1), axis=2))
    assert step < 12, step
    angle, dist = _pose_error(
        camera_from_chessboard(img, far.K, BOARD_INNER, board_points_base()), far
    )
    assert angle < 0.3 and dist < 0.015, (angle, dist)
    # a box on the board's white margin
    near = look_at_camera([1.25, -0.95, 0.75], [0.15, -0.05, 0.25], 560.0)
    img = render_arm(MODEL, ArmScene(near, seed=4), MODEL.park_rad, np.random.default_rng(4))
    c = find_chessboard(img, BOARD_INNER).reshape(6, 7, 2)
    edge = c[-1]  # the last row: cover the margin beyond it, not the squares
    beyond = edge + 0.9 * (c[-1] - c[-2])
    box = np.vstack([edge + 0.55 * (c[-1] - c[-2]), beyond]).astype(np.int32)
    cv2.fillConvexPoly(img, cv2.convexHull(box[[0, 3, 6, 13, 10, 7]]), 60)
    angle, dist = _pose_error(
        camera_from_chessboard(img, near.K, BOARD_INNER, board_points_base()), near
    )
    assert angle < 0.2 and dist < 0.01, (angle, dist)
    with pytest.raises(CalibrationError, match="7x6"):
        find_chessboard(np.full((480, 640), 90, np.uint8), BOARD_INNER)


def test_every_scenario_records():
    assert {"plain", "occluded", "wide_distorted_lens", "long_reach"} <= set(SCENARIOS)
