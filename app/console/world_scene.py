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

from app.session.snapshot import NavView
from tracking.frames import Pose
from tracking.views import VirtualView

# scene <- world: world x stays x, world z becomes the board's up (-y), y = z cross x
SCENE_FROM_WORLD = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
WORLD_ORIGIN_SCENE = np.array([5000.0, 0.0, 0.0])  # the board camera's far plane is 1000
WORLD_UP_SCENE = SCENE_FROM_WORLD @ np.array([0.0, 0.0, 1.0])
MAX_CLICK_RANGE_M = 200.0  # a ground click further than this from the camera is refused
BEARING_LENGTH_M = 10.0
CHASE_BACK_M, CHASE_UP_M = 5.0, 4.0
GRID_SIDE_M = 30.0  # the ground grid's side, 1 m lines, centred under the vehicle
CELL_COLOURS = {"occupied": (25, 25, 25), "risk": (255, 150, 0), "keep-out": (220, 40, 40)}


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


def _grid_lines(side_m: float) -> np.ndarray:
    """(N, 2, 3) segments of a square grid, 1 m apart, side_m across, centred at 0."""
    h = side_m / 2
    ticks = np.arange(-h, h + 1e-9, 1.0)
    along_x = [((-h, t, 0.0), (h, t, 0.0)) for t in ticks]
    along_y = [((t, -h, 0.0), (t, h, 0.0)) for t in ticks]
    return np.array(along_x + along_y, np.float32)


def _box_edges(dims, z_centre_m: float) -> np.ndarray:
    """(12, 2, 3) edges of a box of dims (x, y, z) m centred at (0, 0, z_centre_m)."""
    hx, hy, hz = (d / 2 for d in dims)
    c = np.array([(x, y, z) for x in (-hx, hx) for y in (-hy, hy) for z in (-hz, hz)])
    pairs = [(i, j) for i in range(8) for j in range(i + 1, 8) if bin(i ^ j).count("1") == 1]
    return (np.array([(c[i], c[j]) for i, j in pairs]) + (0, 0, z_centre_m)).astype(np.float32)


def _arrow(length_m: float, z_m: float) -> np.ndarray:
    """(3, 2, 3) an arrow along +x from the origin, at height z_m."""
    tip = np.array([length_m, 0.0, z_m])
    return np.array(
        [((0, 0, z_m), tip), (tip, tip + (-0.12, 0.08, 0)), (tip, tip + (-0.12, -0.08, 0))],
        np.float32,
    )


def _ring_and_pole(radius_m: float, height_m: float, n: int = 24) -> np.ndarray:
    """(n + 1, 2, 3) a ring on the ground around the origin and a pole up its centre."""
    a = np.linspace(0, 2 * math.pi, n + 1)
    ring = np.column_stack([radius_m * np.cos(a), radius_m * np.sin(a), np.zeros(n + 1)])
    segs = np.stack([ring[:-1], ring[1:]], axis=1)
    pole = np.array([[(0, 0, 0), (0, 0, height_m)]])
    return np.concatenate([segs, pole]).astype(np.float32)


def _segments(points_xy: np.ndarray, z_m: float) -> np.ndarray:
    """(N, 2) polyline -> (N-1, 2, 3) segments at height z_m."""
    p = np.column_stack([points_xy, np.full(len(points_xy), z_m)])
    return np.stack([p[:-1], p[1:]], axis=1)


class WorldScene:
    """The 3D scene's nodes, redrawn from each NavView the console draws."""

    def __init__(self, scene: viser.SceneApi, air: bool, camera_height_m: float) -> None:
        self.scene = scene
        scene.add_frame(
            "/world",
            show_axes=False,
            wxyz=_wxyz(SCENE_FROM_WORLD),
            position=WORLD_ORIGIN_SCENE,
        )
        # lines and points only, unlit: a software-rendering browser fills a large ground
        # plane (an image or viser's grid shader) slowly (about 10 -> 4 frames/s), and
        # compiling its first lit material (a box, a sphere) froze a page for 10-12 s
        self.grid = scene.add_line_segments(
            "/world/grid",
            _grid_lines(GRID_SIDE_M),
            (200, 200, 200),
            thickness=1.0,
            thickness_units="screen",
        )
        self.cells = None  # the map's occupied, risk and keep-out cells, as squares
        self._cells_key: tuple = ()
        self.vehicle = scene.add_frame("/world/vehicle", show_axes=False)
        if air:
            dims, drop = (0.45, 0.45, 0.1), 0.0
        else:  # the body sits on its wheels, camera_height_m under the camera
            dims, drop = (0.5, 0.4, 0.25), camera_height_m - 0.05 - 0.125
        lines = dict(thickness=3.0, thickness_units="screen")
        scene.add_line_segments(
            "/world/vehicle/body", _box_edges(dims, -drop), (60, 90, 160), **lines
        )
        scene.add_line_segments(  # an arrow forward, so heading reads at a glance
            "/world/vehicle/heading", _arrow(dims[0] / 2 + 0.3, -drop), (250, 170, 0), **lines
        )
        self.frustum = scene.add_camera_frustum(
            "/world/vehicle/view", fov=1.0, aspect=1.5, scale=0.5, color=(80, 160, 255)
        )
        self.bearing = scene.add_line_segments(
            "/world/vehicle/bearing", np.zeros((1, 2, 3)), (0, 200, 0), visible=False, **lines
        )
        self.goal = scene.add_line_segments(  # a ring on the ground and a pole
            "/world/goal", _ring_and_pole(0.3, 1.0), (0, 120, 255), visible=False, **lines
        )
        self._polylines: dict[str, tuple] = {}  # what each polyline was last sent as
        self.waypoints = None  # the waypoints' points, numbered by labels
        self.waypoint_numbers: tuple[int, ...] = ()
        self._waypoints_key: tuple = ()
        self.ground_z_m = 0.0
        self._view: VirtualView | None = None

    def draw_pose(self, nav: NavView, view: VirtualView | None, ground_z_m: float) -> None:
        """The cheap part, every draw: the vehicle, its view's frustum, the bearing ray."""
        v = nav.pose
        self.ground_z_m = ground_z_m
        self.vehicle.position = v.position_m
        self.vehicle.wxyz = _wxyz(v.rotation)
        if view is not None and view != self._view:  # it changes on a view transfer only
            self._view = view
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
        self.grid.position = (round(nav.pose.x_m), round(nav.pose.y_m), gz)
        self._draw_cells(nav, gz)
        self._polyline("trail", nav.trail_xy_m, gz + 0.02, (150, 60, 200))
        self._polyline("path", nav.path_xy_m, gz + 0.03, (0, 170, 0))
        if nav.goal_xy_m is not None:
            self.goal.position = (*np.asarray(nav.goal_xy_m, float).reshape(2), gz + 0.02)
        self.goal.visible = nav.goal_xy_m is not None
        self._draw_waypoints(nav, gz)

    def _draw_cells(self, nav: NavView, gz: float) -> None:
        """The map's cells that matter on the ground: occupied, risk and keep-out."""
        if nav.occupancy is None:
            if self.cells is not None:
                self.cells.remove()
                self.cells, self._cells_key = None, ()
            return
        kinds = {
            "occupied": nav.occupancy > 0.5,
            "risk": (nav.risk > 0) & ~nav.keep_out,
            "keep-out": nav.keep_out,
        }
        rows, cols, colours = [], [], []
        for kind, mask in kinds.items():
            r, c = np.nonzero(mask)
            rows.append(r)
            cols.append(c)
            colours.append(np.tile(np.array(CELL_COLOURS[kind], np.uint8), (len(r), 1)))
        r, c = np.concatenate(rows), np.concatenate(cols)
        key = (len(r), hash(r.tobytes()), hash(c.tobytes()), gz)
        if key == self._cells_key:
            return
        self._cells_key = key
        res = nav.grid_resolution_m
        x = nav.grid_origin_m[0] + (c + 0.5) * res
        y = nav.grid_origin_m[1] + (r + 0.5) * res
        pts = np.column_stack([x, y, np.full(len(x), gz + 0.02)]).astype(np.float32)
        if len(pts) == 0:
            pts = np.zeros((1, 3), np.float32)  # viser wants a point; an invisible one
        self.cells = self.scene.add_point_cloud(
            "/world/cells",
            pts,
            np.concatenate(colours) if len(r) else np.zeros((1, 3), np.uint8),
            point_size=res,
            point_shape="square",
            precision="float32",
            visible=len(r) > 0,
        )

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
        key = tuple((w.number, *np.round(w.xy_m, 3)) for w in nav.waypoints) + (gz,)
        if key == self._waypoints_key:
            return
        self._waypoints_key = key
        self.scene.remove_by_name("/world/waypoints")
        self.waypoints, self.waypoint_numbers = None, ()
        if not nav.waypoints:
            return
        xy = np.array([w.xy_m for w in nav.waypoints], np.float64).reshape(-1, 2)
        pts = np.column_stack([xy, np.full(len(xy), gz + 0.15)]).astype(np.float32)
        self.waypoint_numbers = tuple(w.number for w in nav.waypoints)
        self.waypoints = self.scene.add_point_cloud(
            "/world/waypoints",
            pts,
            (30, 90, 255),
            point_size=0.25,
            point_shape="circle",
            precision="float32",
        )
        for w, p in zip(nav.waypoints, pts, strict=True):
            self.scene.add_label(
                f"/world/waypoints/{w.number}", str(w.number), position=p + (0.0, 0.0, 0.3)
            )
