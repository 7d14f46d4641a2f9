"""The automatic box-corner detector: silhouette, sub-pixel corners, labels, pose."""

import math

import numpy as np
import pytest

from drivers.sim.render import ImagingEffects, RayCaster
from drivers.sim.world import load_world
from tracking.cameras import PinholeCamera
from tracking.errors import CornersNotFound
from tracking.frames import Pose
from tracking.pose.box_corners import (
    ViewPrior,
    box_corners,
    detect_corners,
    label_corners,
    silhouette_aspects,
)

F, W, H = 500.0, 640, 480
C = ((W - 1) / 2, (H - 1) / 2)
R_PIN_CV = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
# posit_lab.json's target box in world axes: x 3.6..4.0 (depth), y -0.25..0.25, z 0..0.3
BOX = box_corners((0.4, 0.5, 0.3))
ORIGIN = np.array([3.6, -0.25, 0.0])
IN_FRONT = ViewPrior(toward_camera=(-1.0, 0.0, 0.3), up=(0.0, 0.0, 1.0))


def test_a_box_shows_26_silhouettes_and_fewer_from_in_front():
    every = silhouette_aspects(BOX)
    assert len(every) == 26  # 6 faces alone, 12 edges' pairs, 8 corners' triples
    assert sorted({len(a) for a in every}) == [4, 6]
    front = silhouette_aspects(BOX, IN_FRONT)
    assert 1 <= len(front) < 12 and set(front) <= set(every)


def _views(n, seed):
    """Random places in front of the box, as the POSIT experiment flies them."""
    rng = np.random.default_rng(seed)
    while n:
        x, y, z = rng.uniform(1.0, 2.4), rng.uniform(-0.8, 0.8), rng.uniform(0.2, 1.2)
        yaw = math.atan2(-y, 3.8 - x) + math.radians(rng.uniform(-6, 6))
        pose = Pose(
            x, y, z, math.radians(rng.uniform(-8, 8)), math.radians(rng.uniform(-5, 15)), yaw
        )
        cvp = pose.to_body(BOX + ORIGIN) @ R_PIN_CV
        truth = F * cvp[:, :2] / cvp[:, 2:3] + C
        if np.any(cvp[:, 2] < 0.3) or np.any(truth < 12) or np.any(truth > [W - 12, H - 12]):
            continue
        n -= 1
        yield pose, truth


def test_exact_silhouette_corners_are_labelled_and_give_the_pose():
    for pose, truth in _views(20, 3):
        det = label_corners(truth[_hull(truth)], BOX, F, C, IN_FRONT)
        assert np.abs(det.corners_px - truth[det.labels]).max() < 1e-6  # labels right
        cam = pose.to_body(BOX + ORIGIN) @ R_PIN_CV  # the box's corners in the camera
        assert np.abs(BOX @ det.pose.R.T + det.pose.t - cam).max() < 1e-4  # the pose, m


def _hull(p):
    import cv2

    return cv2.convexHull(p.astype(np.float32), returnPoints=False).ravel()


def test_rendered_boxes_are_found_to_sub_pixel_or_refused():
    """On grazing views (the top face edge-on) the detector may refuse; what it returns
    must be right: corners to sub-pixel, the box where it is."""
    world = load_world("posit_lab.json")
    rc = RayCaster(world, PinholeCamera(F, F, *C, W, H))
    found, errors = 0, []
    for pose, truth in _views(16, 11):
        img = rc.render(pose, 0.0, ImagingEffects(noise_std=2.0, blooming=False))
        try:
            det = detect_corners(img, BOX, F, C, IN_FRONT)
        except CornersNotFound:
            continue
        found += 1
        errors.extend(np.linalg.norm(det.corners_px - truth[det.labels], axis=1))
        cam = pose.to_body(BOX + ORIGIN) @ R_PIN_CV
        assert np.abs(BOX @ det.pose.R.T + det.pose.t - cam).max() < 0.08  # m
    assert found >= 8
    assert np.median(errors) < 0.5


def test_no_box_is_a_clear_error():
    with pytest.raises(CornersNotFound):
        detect_corners(np.full((H, W), 20, np.uint8), BOX, F, C)
    with pytest.raises(CornersNotFound):
        detect_corners(np.zeros((H, W, 3), np.uint8), BOX, F, C)
    star = np.array([[0, 0], [100, 0], [50, 10], [100, 100], [0, 100.0]])  # not convex
    with pytest.raises(CornersNotFound):
        label_corners(star, BOX, F, C)


def test_a_front_face_seen_head_on_is_labelled_as_the_front_face():
    """Four silhouette corners detected on a render of the POSIT lab's box seen straight
    on (the top face hidden): the front face's corners. Unrefined, coplanar POSIT fitted
    them worse (6 px rms) than non-coplanar POSIT fitted a wrong labelling with a back
    corner (2.8 px), which won; compared refined, the right one wins."""
    from tracking.pose.box_target import load_box_target

    target = load_box_target("posit_box")
    corners = np.array([[373.04, 340.0], [200.78, 340.01], [201.75, 442.8], [373.78, 446.01]])
    det = label_corners(corners, target.corners_m, 500.0, (319.5, 239.5), target.prior)
    front = target.corners_m[:, 2] == 0.0  # the box frame's z = 0 is the front face
    assert sorted(det.labels.tolist()) == sorted(np.flatnonzero(front).tolist())
    assert det.pose.reprojection_rms_px < 0.5
