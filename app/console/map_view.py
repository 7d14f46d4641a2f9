"""The map as the operator sees it: the occupancy grid drawn top-down as an image (x to
the right, y up, one pixel per cell), with the operator's areas, the plan, the goal, the
waypoints and the vehicle; and the exact pixel <-> map-frame mapping its clicks use."""

from __future__ import annotations

import math

import cv2
import numpy as np

from app.session.snapshot import NavView

MAP_PX = 200  # the map image's side; the grid is resampled to it when it differs


def map_pixel_to_xy(nav: NavView, shape: tuple[int, int], px: float, py: float) -> np.ndarray:
    """Map-frame point (m) at image pixel (px, py) (pixel centres at integers)."""
    rows, cols = shape
    gh, gw = nav.occupancy.shape
    res = nav.grid_resolution_m
    x = nav.grid_origin_m[0] + (px + 0.5) * (gw / cols) * res
    y = nav.grid_origin_m[1] + (rows - (py + 0.5)) * (gh / rows) * res
    return np.array([x, y])


def xy_to_map_pixel(nav: NavView, shape: tuple[int, int], xy_m: np.ndarray) -> np.ndarray:
    rows, cols = shape
    gh, gw = nav.occupancy.shape
    res = nav.grid_resolution_m
    xy = np.asarray(xy_m, dtype=np.float64).reshape(-1, 2)
    px = (xy[:, 0] - nav.grid_origin_m[0]) / (res * gw / cols) - 0.5
    py = rows - (xy[:, 1] - nav.grid_origin_m[1]) / (res * gh / rows) - 0.5
    return np.stack([px, py], axis=-1)


def grid_rgb(nav: NavView) -> np.ndarray:
    """The grid's cells as RGB (rows along +y from the origin, columns along +x): free
    light, unknown grey, occupied black, risk tinted orange, keep-out red."""
    lo = nav.occupancy
    grey = np.full(lo.shape, 150, np.uint8)
    grey[lo < -0.3] = 235
    grey[lo > 0.5] = 20
    img = cv2.cvtColor(grey, cv2.COLOR_GRAY2RGB)
    img[nav.risk > 0] = (img[nav.risk > 0] * 0.5 + np.array([255, 150, 0]) * 0.5).astype(np.uint8)
    img[nav.keep_out] = (220, 40, 40)
    return img


def render_map(nav: NavView, size_px: int = MAP_PX) -> np.ndarray:
    """RGB image (size_px square): free light, unknown grey, occupied black; risk orange,
    keep-out red; the plan green; the goal a ring; waypoints blue; the vehicle a wedge,
    its trail purple, the ray to the servo target green, the tracker's view a blue wedge."""
    img = np.ascontiguousarray(grid_rgb(nav)[::-1])  # rows along +y: the top is the far y
    if img.shape[:2] != (size_px, size_px):
        img = cv2.resize(img, (size_px, size_px), interpolation=cv2.INTER_NEAREST)
    shape = img.shape[:2]

    def px(xy):
        return np.round(xy_to_map_pixel(nav, shape, xy)).astype(np.int32)

    if len(nav.trail_xy_m) > 1:
        cv2.polylines(img, [px(nav.trail_xy_m)], False, (150, 60, 200), 1, cv2.LINE_AA)
    v = nav.pose
    here = np.array([v.x_m, v.y_m])

    def ray(angle_rad: float, length_m: float, colour) -> None:
        """A line from the vehicle at this world angle."""
        end = here + length_m * np.array([math.cos(angle_rad), math.sin(angle_rad)])
        cv2.polylines(img, [px(np.array([here, end]))], False, colour, 1, cv2.LINE_AA)

    reach_m = 0.45 * nav.occupancy.shape[0] * nav.grid_resolution_m  # about to the map's edge
    if nav.view_azimuth_rad is not None:  # the tracker's virtual view, as a wedge
        for side in (-1, 1):
            a = v.yaw_rad + nav.view_azimuth_rad + side * nav.view_half_fov_rad
            ray(a, 0.3 * reach_m, (80, 160, 255))
    if nav.bearing_rad is not None:  # the ray to the servo target
        ray(v.yaw_rad + nav.bearing_rad, reach_m, (0, 200, 0))
    if len(nav.path_xy_m) > 1:
        cv2.polylines(img, [px(nav.path_xy_m)], False, (0, 170, 0), 1, cv2.LINE_AA)
    if nav.goal_xy_m is not None:
        g = px(nav.goal_xy_m)[0]
        cv2.circle(img, tuple(int(v) for v in g), 4, (0, 120, 255), 2)
    for w in nav.waypoints:
        p = px(w.xy_m)[0]
        cv2.circle(img, tuple(int(v) for v in p), 3, (30, 90, 255), -1)
    c, s = math.cos(v.yaw_rad), math.sin(v.yaw_rad)
    tip = here + 0.5 * np.array([c, s])
    left = here + 0.25 * np.array([-c - s, -s + c])
    right = here + 0.25 * np.array([-c + s, -s - c])
    cv2.fillPoly(img, [px(np.array([tip, left, right]))], (255, 0, 200))
    return img
