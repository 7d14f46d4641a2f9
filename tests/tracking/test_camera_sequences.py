"""The tracker through other cameras: a recorded scene resampled into the format v1.1
cameras (a mirror camera with distortion, a 360-degree equirectangular camera in colour,
its seam straight ahead) runs through `python -m tracking.evaluate` as well as on the
ideal paraboloid."""

from __future__ import annotations

import subprocess
import sys

import cv2
import pytest

from drivers.sim.record import record
from tests.tracking.boards import SPEC_EQUIRECT as EQUIRECT
from tests.tracking.boards import SPEC_MEI as MEI
from tracking.cameras import camera_from_dict, mounted
from tracking.evaluate import run_tracker, score_rows
from tracking.evaluation.reproject import reproject_sequence
from tracking.evaluation.sequence import load_sequence


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    root = tmp_path_factory.mktemp("cams")
    src = record("smooth_approach", root / "omni", duration_s=3.0, progress=False)
    seq = load_sequence(src)
    return root, src, score_rows(seq, run_tracker(seq))


@pytest.mark.parametrize(
    "name,camera,colour",
    [
        ("mei", camera_from_dict(MEI), False),
        ("equirect", camera_from_dict(EQUIRECT), True),
        # turned half round: the target straight ahead sits on the frame's seam
        ("seam", mounted(camera_from_dict(EQUIRECT), (0.0, 0.0, 180.0)), True),
    ],
)
def test_the_tracker_holds_through_other_cameras(scene, name, camera, colour):
    root, src, ideal = scene
    dst = reproject_sequence(src, root / name, camera, colour=colour)
    img = cv2.imread(str(dst / "frames" / "000000.png"), cv2.IMREAD_UNCHANGED)
    assert img.shape == (
        (camera.height, camera.width, 3) if colour else (camera.height, camera.width)
    )
    out = root / f"{name}.csv"
    done = subprocess.run(
        [sys.executable, "-m", "tracking.evaluate", str(dst), "--out", str(out), "--quiet"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    seq = load_sequence(dst)
    s = score_rows(seq, run_tracker(seq))
    print(name, s.success_at_1_5, s.centre_error_mean_deg, "ideal", ideal.centre_error_mean_deg)
    assert s.visible_frames == ideal.visible_frames
    assert s.success_at_1_5 >= 0.95
    assert s.centre_error_mean_deg < max(0.3, 2.0 * ideal.centre_error_mean_deg)
