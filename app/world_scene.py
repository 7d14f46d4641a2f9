"""The 3D scene: the vehicle at its estimated pose with its trail, the bearing ray to
the servo target and the frustum of the tracker's virtual view; the waypoints, the goal
and the planned path on the ground; the occupancy map when there is one. All in the map
frame of NavView (shared/specs/omni-sequence.md: x forward, y left, z up; metres).

It shares viser's one scene with the image board (app/ui.py): far to the board's side,
beyond the board camera's far plane, turned so the world's z is the scene's up (-y,
the board's up). A page looks at one or the other by moving its own camera; a click
there comes back as a scene ray, which ground_hit turns into a map-frame point."""

from __future__ import annotations

import math

import numpy as np
import viser
import viser.transforms as vtf

from app.map_view import grid_rgb
from app.session import NavView
from tracking.frames import Pose
from tracking.omnicam import VirtualView

# scene <- world: world x stays x, world z becomes the board's up (-y), y = z cross x
SCENE_FROM_WORLD = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
WORLD_ORIGIN_SCENE = np.array([5000.0, 0.0, 0.0])  # the board camera's far plane is 1000
WORLD_UP_SCENE = SCENE_FROM_WORLD @ np.array([0.0, 0.0, 1.0])
MAX_CLICK_RANGE_M = 200.0  # a ground click further than this from the camera is refused
BEARING_LENGTH_M = 10.0
CHASE_BACK_M, CHASE_UP_M = 5.0, 4.0
GRID_SIDE_M = 30.0  # the ground grid drawn when there is no map


def world_to_scene(points_m: np.ndarray) -> np.ndarray:
    """Map-frame points (..., 3) m -> scene coordinates."""
    return WORLD_ORIGIN_SCENE + np.asarray(points_m, np.float64) @ SCENE_FROM_WORLD.T


def ground_hit(
    origin_scene, direction_scene, ground_z_m: float, max_range_m: float = MAX_CLICK_RANGE_M
) -> np.ndarray | None:
    """Map-frame point (x, y) m where a scene ray meets the ground z = ground_z_m, or None
    when the ray is level, points up, or meets the ground beyond max_range_m."""
    o = (np.asarray(origin_scene, np.float64) - WORLD_ORIGIN_SCENE) @ SCENE_FROM_WORLD
    d = np.asarray(direction_scene, np.float64) @ SCENE_FROM_WORLD
    n = float(np.linalg.norm(d))
    if n == 0.0 or not (np.all(np.isfinite(o)) and np.all(np.isfinite(d))):
        return None
    d = d / n
    if d[2] > -1e-6:
        return None
    t = (ground_z_m - o[2]) / d[2]
    if t <= 0.0 or t > max_range_m:
        return None
    return (o + t * d)[:2]


def chase_camera(pose: Pose) -> tuple[np.ndarray, np.ndarray]:
    """(position, look_at) in scene coordinates: behind and above the vehicle."""
    c, s = math.cos(pose.yaw_rad), math.sin(pose.yaw_rad)
    here = pose.position_m
    eye = here + np.array([-CHASE_BACK_M * c, -CHASE_BACK_M * s, CHASE_UP_M])
    return world_to_scene(eye), world_to_scene(here)


def _wxyz(rotation: np.ndarray) -> np.ndarray:
    return vtf.SO3.from_matrix(rotation).wxyz


def _segments(points_xy: np.ndarray, z_m: float) -> np.ndarray:
    """(N, 2) polyline -> (N-1, 2, 3) segments at height z_m."""
    p = np.column_stack([points_xy, np.full(len(points_xy), z_m)])
    return np.stack([p[:-1], p[1:]], axis=1)


class WorldScene:
    """The 3D scene's nodes, redrawn from each NavView the console draws."""

    def __init__(self, scene: viser.SceneApi, air: bool, camera_height_m: float) -> None:
        self.scene = scene
        self.air = air
        self.root = scene.add_frame(
            "/world",
            show_axes=False,
            wxyz=_wxyz(SCENE_FROM_WORLD),
            position=WORLD_ORIGIN_SCENE,
        )
        # the board has no lights (its images need none); the solids here do
        scene.add_light_ambient("/world/ambient", intensity=0.6)
        scene.add_light_directional("/world/sun", intensity=1.5, position=(3.0, -2.0, 10.0))
        self.grid = scene.add_grid(
            "/world/grid",
            width=GRID_SIDE_M,
            height=GRID_SIDE_M,
            plane="xy",
            cell_size=1.0,
            section_size=5.0,
        )
        self.map = None
        self._map_key: tuple = ()
        self.vehicle = scene.add_frame("/world/vehicle", show_axes=False)
        if air:
            dims, drop = (0.45, 0.45, 0.1), 0.0
        else:  # the body sits on its wheels, camera_height_m under the camera
            dims, drop = (0.5, 0.4, 0.25), camera_height_m - 0.05 - 0.125
        scene.add_box(
            "/world/vehicle/body", color=(60, 90, 160), dimensions=dims, position=(0, 0, -drop)
        )
        scene.add_box(  # the front, so heading reads at a glance
            "/world/vehicle/nose",
            color=(250, 200, 40),
            dimensions=(0.08, dims[1] * 0.8, dims[2] * 0.6),
            position=(dims[0] / 2, 0, -drop),
        )
        self.frustum = scene.add_camera_frustum(
            "/world/vehicle/view", fov=1.0, aspect=1.5, scale=0.5, color=(80, 160, 255)
        )
        self.bearing = scene.add_line_segments(
            "/world/vehicle/bearing",
            np.zeros((1, 2, 3)),
            (0, 200, 0),
            thickness=3.0,
            thickness_units="screen",
            visible=False,
        )
        self.goal = scene.add_icosphere(
            "/world/goal", radius=0.2, color=(0, 120, 255), visible=False
        )
        self._polylines: dict[str, tuple] = {}  # what each polyline was last sent as
        self._waypoints: dict[int, object] = {}
        self.ground_z_m = 0.0

    def draw_pose(self, nav: NavView, view: VirtualView | None, ground_z_m: float) -> None:
        """The cheap part, every draw: the vehicle, its view's frustum, the bearing ray."""
        v = nav.pose
        self.ground_z_m = ground_z_m
        self.vehicle.position = v.position_m
        self.vehicle.wxyz = _wxyz(v.rotation)
        if view is not None:
            self.frustum.fov = 2 * math.atan((view.height - 1) / 2 / view.f)
            self.frustum.aspect = (view.width - 1) / (view.height - 1)
            self.frustum.wxyz = _wxyz(view.rotation.T)
        self.frustum.visible = view is not None
        if nav.bearing_rad is not None:
            b = nav.bearing_rad
            end = BEARING_LENGTH_M * np.array([math.cos(b), math.sin(b), 0.0])
            self.bearing.points = np.array([[np.zeros(3), end]], np.float32)
        self.bearing.visible = nav.bearing_rad is not None

    def draw_ground(self, nav: NavView) -> None:
        """The heavier part, a few times a second: map, trail, path, goal, waypoints."""
        gz = self.ground_z_m
        if nav.occupancy is not None:
            rows, cols = nav.occupancy.shape
            res = nav.grid_resolution_m
            w, h = cols * res, rows * res
            centre = (nav.grid_origin_m[0] + w / 2, nav.grid_origin_m[1] + h / 2, gz + 0.005)
            if self.map is None or self._map_key != (w, h, centre):
                self.map = self.scene.add_image(
                    "/world/map",
                    grid_rgb(nav),
                    w,
                    h,
                    format="png",
                    position=centre,
                    cast_shadow=False,
                    receive_shadow=False,
                )
                self._map_key = (w, h, centre)
            else:
                self.map.image = grid_rgb(nav)
        elif self.map is not None:
            self.map.remove()
            self.map, self._map_key = None, ()
        # the grid only where there is no map: each large plane costs a software-rendering
        # browser about half its frame rate (measured: 6 -> 2.7 frames/s)
        self.grid.visible = self.map is None
        if self.map is None:
            self.grid.position = (nav.pose.x_m, nav.pose.y_m, gz)
        self._polyline("trail", nav.trail_xy_m, gz + 0.02, (150, 60, 200))
        self._polyline("path", nav.path_xy_m, gz + 0.03, (0, 170, 0))
        if nav.goal_xy_m is not None:
            self.goal.position = (*np.asarray(nav.goal_xy_m, float).reshape(2), gz + 0.2)
        self.goal.visible = nav.goal_xy_m is not None
        self._draw_waypoints(nav, gz)

    def _polyline(self, name: str, xy_m: np.ndarray, z_m: float, colour) -> None:
        """Re-sent only when it changed (its last point and its length)."""
        key = (len(xy_m), tuple(np.round(xy_m[-1], 3)) if len(xy_m) else ())
        if self._polylines.get(name) == key:
            return
        self._polylines[name] = key
        path = f"/world/{name}"
        if len(xy_m) < 2:
            self.scene.remove_by_name(path)
            return
        self.scene.add_line_segments(
            path, _segments(xy_m, z_m), colour, thickness=3.0, thickness_units="screen"
        )

    def _draw_waypoints(self, nav: NavView, gz: float) -> None:
        shown = {w.number for w in nav.waypoints}
        for n in set(self._waypoints) - shown:
            self._waypoints.pop(n).remove()
        for w in nav.waypoints:
            p = (*np.asarray(w.xy_m, float).reshape(2), gz + 0.15)
            if w.number in self._waypoints:
                self._waypoints[w.number].position = p
                continue
            name = f"/world/waypoints/{w.number}"
            self._waypoints[w.number] = self.scene.add_icosphere(
                name, radius=0.12, color=(30, 90, 255), position=p
            )
            self.scene.add_label(f"{name}/number", str(w.number), position=(0.0, 0.0, 0.3))
