"""The ground resampled onto a grid on the ground, and the clicked patch found again."""

import math

import cv2
import numpy as np

from drivers import open_vehicle
from drivers.base import VelocityCommand
from tracking.ground.patch import GroundGrid, blur_along, find_patch, sample_ground


def test_a_shifted_texture_is_found_to_a_tenth_of_a_cell():
    rng = np.random.default_rng(1)
    tex = cv2.GaussianBlur(rng.normal(128, 40, (240, 240)).astype(np.float32), (0, 0), 2.0)
    template = tex[95:146, 95:146].copy()  # 51 x 51 about (120, 120)
    for shift in ((3.4, -2.7), (-6.2, 0.3), (0.0, 0.0)):
        # the search's centre sits `shift` (row, column) away from the template's centre
        M = np.float32([[1, 0, shift[1]], [0, 1, shift[0]]])
        moved = cv2.warpAffine(tex, M, (240, 240), flags=cv2.INTER_CUBIC)
        search = moved[80:161, 80:161]  # 81 x 81 about (120, 120) of the moved texture
        offset, score = find_patch(template, search)
        assert score > 0.95
        assert np.allclose(offset, shift, atol=0.1), (offset, shift)


def test_blur_along_smears_the_rows_only():
    patch = np.zeros((31, 31), np.float32)
    patch[15, 15] = 1.0
    out = blur_along(patch, 2.0)
    assert out[15, 14] == 0 and out[15, 16] == 0  # nothing across
    assert out[13, 15] > 0.05 and out[17, 15] > 0.05  # spread down the rows
    assert blur_along(patch, 0.1) is patch


def test_the_clicked_ground_is_found_again_from_nearer_and_turned():
    with open_vehicle("sim://skid-steer") as v:
        sim = v.sim
        frame = v.camera.read()
        pose = sim.pose()
        point = pose.position_m[:2] + 4.0 * np.array(
            [math.cos(pose.yaw_rad + 0.4), math.sin(pose.yaw_rad + 0.4)]
        )
        along = (point - pose.position_m[:2]) / 4.0
        grid = GroundGrid(point, along, 25, 0.02)
        template = sample_ground(frame.image, v.camera.model, pose, 0.0, grid)
        assert template is not None and template.std() > 1.0
        for _ in range(30):  # 1.5 m nearer, turned 0.3 rad
            v.send(VelocityCommand(0.75, yaw_rate_rad_s=0.15))
            frame = v.camera.read()
        near = sim.pose()
        assert abs(near.yaw_rad - pose.yaw_rad) > 0.2
        guess = point + np.array([0.12, -0.09])  # the waypoint's estimate, off by 15 cm
        search_grid = grid.moved(guess, 25 + 20)
        search = sample_ground(frame.image, v.camera.model, near, 0.0, search_grid)
        offset, score = find_patch(template, search)
        found = search_grid.to_world(offset)
        assert score > 0.6
        assert np.hypot(*(found - point)) < 0.03, (found, point)
        # elsewhere on the gravel the patch is not found
        elsewhere = grid.moved(point + 1.5 * np.array([-along[1], along[0]]), 25 + 20)
        search = sample_ground(frame.image, v.camera.model, near, 0.0, elsewhere)
        assert find_patch(template, search)[1] < 0.6
