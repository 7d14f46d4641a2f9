"""The 3D scene's geometry (scene <-> map frame, a click's ray onto the ground) and its
nodes, drawn on a real viser server from a NavView."""

import math

import numpy as np
import viser

from app.console.world_scene import (
    SCENE_FROM_WORLD,
    WORLD_UP_SCENE,
    WorldScene,
    chase_camera,
    ground_hit,
    world_to_scene,
)
from app.modes.waypoints import Waypoint
from app.session.snapshot import NavView
from tracking.frames import Pose
from tracking.views import VirtualView


def test_the_world_is_turned_upright_in_the_board_scene():
    R = SCENE_FROM_WORLD
    assert np.allclose(R @ R.T, np.eye(3)) and np.isclose(np.linalg.det(R), 1.0)
    assert np.allclose(WORLD_UP_SCENE, (0.0, -1.0, 0.0))  # the board's up


def test_a_ray_through_a_ground_point_lands_on_it():
    rng = np.random.default_rng(3)
    for _ in range(200):
        eye = rng.uniform([-20, -20, 0.5], [20, 20, 12])
        gz = rng.uniform(-0.5, 0.3)
        target = np.array([*rng.uniform(-30, 30, 2), gz])
        o = world_to_scene(eye)
        d = world_to_scene(target) - o
        d *= rng.uniform(0.1, 10.0)  # the length of the ray's direction does not matter
        hit = ground_hit(o, d, gz)
        assert hit is not None and np.allclose(hit, target[:2], atol=1e-6)


def test_rays_that_miss_the_ground_are_refused():
    eye = world_to_scene(np.array([0.0, 0.0, 3.0]))
    up = world_to_scene(np.array([5.0, 0.0, 4.0])) - eye
    level = world_to_scene(np.array([5.0, 0.0, 3.0])) - eye
    far = world_to_scene(np.array([1000.0, 0.0, 0.0])) - eye
    assert ground_hit(eye, up, 0.0) is None
    assert ground_hit(eye, level, 0.0) is None
    assert ground_hit(eye, far, 0.0) is None  # beyond the click range
    below = world_to_scene(np.array([0.0, 0.0, -2.0]))  # under the ground, looking down
    assert ground_hit(below, world_to_scene(np.array([1.0, 0.0, -3.0])) - below, 0.0) is None
    assert ground_hit(eye, np.array([np.nan, 0.0, 0.0]), 0.0) is None
    assert ground_hit(eye, np.zeros(3), 0.0) is None


def test_the_chase_camera_is_behind_and_above_the_vehicle_and_looks_at_it():
    pose = Pose(2.0, -1.0, 0.6, yaw_rad=math.radians(120))
    eye, target = chase_camera(pose)
    assert np.allclose(target, world_to_scene(pose.position_m))
    e = (eye - world_to_scene(np.zeros(3))) @ SCENE_FROM_WORLD  # back to the map frame
    behind = pose.to_body(e)
    assert behind[0] < -3 and behind[2] > 2 and abs(behind[1]) < 1e-9


def _nav(pose, waypoints=(), occupancy=True, goal=None):
    grid = np.full((40, 60), -1.0) if occupancy else None  # free, with a wall
    if grid is not None:
        grid[10:12, 20:30] = 3.0
    return NavView(
        tuple(waypoints),
        pose,
        goal,
        np.array([[0.0, 0.0], [1.0, 0.5], [2.0, 0.5]]),
        grid,
        None if grid is None else np.zeros(grid.shape),
        None if grid is None else np.zeros(grid.shape, bool),
        (-3.0, -2.0),
        0.1,
        np.array([[-1.0, 0.0], [0.0, 0.0]]),
        0.3,
    )


def _waypoint(n, xy):
    xy = np.array(xy, float)
    return Waypoint(n, xy, np.eye(2) * 0.01, xy, 3.0)


def test_the_scene_draws_the_vehicle_map_goal_and_waypoints_where_the_nav_view_says():
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        w = WorldScene(server.scene, air=False, camera_height_m=0.6)
        pose = Pose(1.0, 2.0, 0.6, yaw_rad=0.4)
        nav = _nav(pose, [_waypoint(1, (3, 1)), _waypoint(2, (4, 2))], goal=np.array([5.0, 1.0]))
        w.draw_pose(nav, VirtualView(0.5, -0.1), 0.0)
        w.draw_ground(nav)
        assert np.allclose(w.vehicle.position, pose.position_m)
        assert np.allclose(
            viser.transforms.SO3(np.asarray(w.vehicle.wxyz)).as_matrix(), pose.rotation
        )
        assert w.bearing.visible and w.frustum.visible and w.goal.visible
        assert np.allclose(w.goal.position[:2], (5.0, 1.0))
        # the map's occupied cells lie on the ground at their cell centres (rows along +y)
        assert w.cells is not None and w.cells.visible
        pts = np.asarray(w.cells.points, float)
        assert len(pts) == 20
        assert np.allclose(sorted(set(np.round(pts[:, 1], 3))), (-0.95, -0.85))  # rows 10, 11
        assert np.isclose(pts[:, 0].min(), -3.0 + 20.5 * 0.1)
        assert np.isclose(pts[:, 0].max(), -3.0 + 29.5 * 0.1)
        assert np.all(np.asarray(w.cells.colors) < 50)
        assert np.allclose(w.grid.position[:2], (1.0, 2.0))  # the grid under the vehicle
        assert w.waypoint_numbers == (1, 2)
        assert np.allclose(np.asarray(w.waypoints.points)[:, :2], [(3, 1), (4, 2)])
        # a waypoint reached is gone from the scene; a new one appears
        nav2 = _nav(pose, [_waypoint(2, (4, 2)), _waypoint(3, (6, 0))], occupancy=False)
        nav2 = NavView(**{**nav2.__dict__, "bearing_rad": None})
        w.draw_pose(nav2, None, 0.0)
        w.draw_ground(nav2)
        assert w.waypoint_numbers == (2, 3)
        assert np.allclose(np.asarray(w.waypoints.points)[:, :2], [(4, 2), (6, 0)])
        assert not w.bearing.visible and not w.frustum.visible and not w.goal.visible
        assert w.cells is None  # no map, no cells
    finally:
        server.stop()
