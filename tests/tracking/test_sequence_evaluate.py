"""Sequences on disk, the recorder's ground truth, and the evaluator end to end."""

import json
import shutil
import subprocess
import sys

import numpy as np
import pytest

from drivers.sim.record import record
from tracking.errors import SequenceError
from tracking.evaluate import main as evaluate_main
from tracking.evaluate import run_tracker, score_rows
from tracking.evaluation.sequence import load_sequence
from tracking.frames import direction_to_ray


@pytest.fixture(scope="module")
def smooth(tmp_path_factory):
    return record(
        "smooth_approach", tmp_path_factory.mktemp("seq") / "smooth", duration_s=3.0, progress=False
    )


def test_recorded_truth_matches_the_init_box(smooth):
    seq = load_sequence(smooth)
    assert len(seq.frame_paths) == 46 and seq.truth.visible.all()
    x, y, w, h = seq.init.box
    view = seq.init.view
    rays = view.pixel_to_ray(
        np.array([[x + w / 2, y + h / 2], [x, y], [x + w, y], [x + w, y + h], [x, y + h]])
    )
    truth = np.vstack([seq.truth.centre_deg[:1], seq.truth.corners_deg[0]])
    t = direction_to_ray(np.radians(truth[:, 0]), np.radians(truth[:, 1]))
    assert np.max(np.linalg.norm(rays - t, axis=1)) < 1e-6
    assert seq.truth.range_m[-1] < seq.truth.range_m[0] - 1.0  # it drove toward the target


def test_evaluator_tracks_the_smooth_approach(smooth, tmp_path, capsys):
    seq = load_sequence(smooth)
    rows = run_tracker(seq)
    s = score_rows(seq, rows)
    assert s.success_at_1_5 >= 0.9 and s.centre_error_mean_deg < 0.5
    out = tmp_path / "res.csv"
    assert evaluate_main([str(smooth), "--out", str(out), "--quiet"]) == 0
    assert out.read_text().splitlines()[0].startswith("frame,status,azimuth_deg")
    assert "success@1.5" in capsys.readouterr().out


def test_scores_fall_when_the_tracker_lies(smooth):
    seq = load_sequence(smooth)
    rows = run_tracker(seq)
    for r in rows[10:]:
        r["azimuth_deg"] = str(float(r["azimuth_deg"]) + 3.0)
        for k in ("c0_az", "c1_az", "c2_az", "c3_az"):
            r[k] = str(float(r[k]) + 3.0)
    s = score_rows(seq, rows)
    assert s.success_at_1_5 < 0.3


def _broken(smooth, tmp_path, how):
    d = tmp_path / "broken"
    shutil.copytree(smooth, d)
    how(d)
    return d


@pytest.mark.parametrize(
    "how,match",
    [
        (lambda d: (d / "camera.json").unlink(), "camera.json is missing"),
        (lambda d: (d / "camera.json").write_text("{"), "not valid JSON"),
        (lambda d: (d / "init.json").write_text(json.dumps({"frame": 0})), "init.json"),
        (lambda d: (d / "groundtruth.csv").write_text("frame,time_s\n0,0\n"), "missing columns"),
        (lambda d: (d / "frames" / "000003.png").unlink(), "expected 000003.png"),
        (
            lambda d: (d / "init.json").write_text(
                json.dumps(
                    {
                        "frame": 999,
                        "view": {"azimuth_deg": 0, "altitude_deg": 0},
                        "box": [1, 1, 9, 9],
                    }
                )
            ),
            "not among",
        ),
    ],
)
def test_malformed_sequences_give_clear_errors(smooth, tmp_path, how, match):
    with pytest.raises(SequenceError, match=match):
        load_sequence(_broken(smooth, tmp_path, how))


def test_corrupt_frame_is_a_one_line_error(smooth, tmp_path):
    d = _broken(smooth, tmp_path, lambda d: (d / "frames" / "000002.png").write_bytes(b"garbage"))
    r = subprocess.run(
        [sys.executable, "-m", "tracking.evaluate", str(d), "--quiet"],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "000002.png" in r.stderr


def test_other_cameras_and_views_work_unchanged(tmp_path):
    """A sequence from another camera (xi = 0.8, 800 px) designated in another view
    (f = 250, 240 x 180): the evaluator takes both from the files."""
    scen = tmp_path / "other.json"
    scen.write_text(
        json.dumps(
            {
                "world": "street.json",
                "rate_hz": 15,
                "duration_s": 3,
                "target": "poster-astronaut",
                "camera": {
                    "model": "unified",
                    "xi": 0.8,
                    "gamma": 230.0,
                    "cx": 401.0,
                    "cy": 397.5,
                    "width": 800,
                    "height": 800,
                    "min_elevation_deg": -50.0,
                    "max_elevation_deg": 30.0,
                },
                "script": [{"until_s": 3, "forward_m_s": 0.6, "yaw_rate_deg_s": 8}],
            }
        )
    )
    d = record(scen, tmp_path / "seq", progress=False)
    seq = load_sequence(d)
    # re-designate in a different view: the same target's corners, projected into it
    from tracking.views import VirtualView

    az, el = np.radians(seq.truth.centre_deg[0])
    view = VirtualView(float(az) + 0.05, float(el), 240, 180, 250.0)
    c = np.radians(seq.truth.corners_deg[0])
    px = view.ray_to_pixel(direction_to_ray(c[:, 0], c[:, 1]))
    (x0, y0), (x1, y1) = px.min(axis=0), px.max(axis=0)
    init = {"frame": 0, "view": view.to_dict(), "box": [x0, y0, x1 - x0, y1 - y0]}
    (d / "init.json").write_text(json.dumps(init))
    seq = load_sequence(d)
    s = score_rows(seq, run_tracker(seq))
    assert seq.camera.xi == 0.8 and seq.init.view.f == 250.0
    assert s.centre_error_median_deg < 0.5, s
    assert all(r["status"] == "tracking" for r in run_tracker(seq))
