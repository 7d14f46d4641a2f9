"""The simulated world: textured planar surfaces, terrain, sun, loaded from JSON in static/.

World frame: x, y on the ground, z up, metres. A world file looks like
static/worlds/street.json; every field is checked and a bad file raises WorldError
with the file and the field named.
"""

from __future__ import annotations

import functools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from drivers.resources import STATIC_DIR
from tracking.errors import ConfigError

TEXTURE_DIR = STATIC_DIR / "textures"


class WorldError(ConfigError):
    """A world or scenario file is missing or malformed."""


@dataclass(frozen=True, eq=False)
class Texture:
    """A grey texture with its mip pyramid (level k is 2^k times smaller)."""

    name: str
    levels: tuple[np.ndarray, ...] = field(repr=False)

    @classmethod
    def load(cls, name: str) -> Texture:
        path = TEXTURE_DIR / name
        img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        if img is None:
            raise WorldError(f"texture {name!r} not found or unreadable at {path}")
        levels = [img]
        while min(levels[-1].shape) >= 16:
            levels.append(cv2.pyrDown(levels[-1]))
        return cls(name, tuple(levels))

    @property
    def shape(self) -> tuple[int, int]:
        return self.levels[0].shape


OUTLINE_SAMPLES = 12  # per edge


@dataclass(frozen=True, eq=False)
class Surface:
    """A textured rectangle: origin is its lower-left corner seen from the front.

    u_axis runs along its width, v_axis up its height, normal = u x v faces the viewer
    (back faces are not drawn). px_per_m None stretches the texture over the rectangle;
    otherwise it tiles at that density.
    """

    name: str
    origin_m: np.ndarray
    u_axis: np.ndarray
    v_axis: np.ndarray
    width_m: float
    height_m: float
    texture: Texture
    px_per_m: float | None = None
    brightness: float = 1.0
    group: str = ""  # surfaces of one group move together (a box and its posters)

    @functools.cached_property
    def normal(self) -> np.ndarray:  # asked for per ray batch: computed once
        return np.cross(self.u_axis, self.v_axis)

    @functools.cached_property
    def outline_m(self) -> np.ndarray:
        """(4 * OUTLINE_SAMPLES, 3): points along the four edges (world, m), for the
        renderer's screen rectangle (sampled: under the omnicam a straight edge curves)."""
        k = np.linspace(0.0, 1.0, OUTLINE_SAMPLES)
        c = self.corners()
        return np.concatenate([c[i] + np.outer(k, c[(i + 1) % 4] - c[i]) for i in range(4)])

    @property
    def texture_scale(self) -> tuple[float, float]:
        """Texture pixels per metre along (u, v)."""
        h, w = self.texture.shape
        if self.px_per_m is None:
            return w / self.width_m, h / self.height_m
        return self.px_per_m, self.px_per_m

    def point(self, s_m: float, q_m: float) -> np.ndarray:
        return self.origin_m + s_m * self.u_axis + q_m * self.v_axis

    def corners(self) -> np.ndarray:
        """(4, 3): lower-left, lower-right, upper-right, upper-left."""
        return np.array(
            [
                self.point(0, 0),
                self.point(self.width_m, 0),
                self.point(self.width_m, self.height_m),
                self.point(0, self.height_m),
            ]
        )

    def moved(self, offset_m: np.ndarray) -> Surface:
        return Surface(
            self.name,
            self.origin_m + offset_m,
            self.u_axis,
            self.v_axis,
            self.width_m,
            self.height_m,
            self.texture,
            self.px_per_m,
            self.brightness,
            self.group,
        )


def plane_hits(surface: Surface, origin_m: np.ndarray, rays: np.ndarray):
    """Ray/rectangle intersection: (t, hit mask) for rays (..., 3) from origin (world).

    t is the distance along each (unit) ray; the mask is true where the front face of the
    rectangle is hit at t > 0. The renderer uses the same formulas on pixel grids.
    """
    d = surface.origin_m - origin_m
    n = surface.normal
    nr = rays @ n
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (d @ n) / nr
        s = t * (rays @ surface.u_axis) - d @ surface.u_axis
        q = t * (rays @ surface.v_axis) - d @ surface.v_axis
        hit = (
            (nr < 0)
            & (t > 0)
            & (s >= 0)
            & (s <= surface.width_m)
            & (q >= 0)
            & (q <= surface.height_m)
        )
    return t, hit


@dataclass(frozen=True)
class MovingPath:
    """Piecewise-linear motion of a surface group: offsets (m) at times (s), held at ends."""

    times_s: np.ndarray
    offsets_m: np.ndarray

    def offset(self, t_s: float) -> np.ndarray:
        return np.array([np.interp(t_s, self.times_s, self.offsets_m[:, k]) for k in range(3)])


@dataclass(frozen=True)
class TerrainFeature:
    """A height disturbance of the ground the vehicle drives on (metres)."""

    kind: str  # "washboard", "log", "curb"
    p0: np.ndarray  # (2,) start of the feature's line
    p1: np.ndarray  # (2,) end of the feature's line
    size_m: float  # washboard amplitude, log diameter, curb drop
    width_m: float = 0.0  # washboard: extent along the line's normal
    wavelength_m: float = 0.5

    def height(self, xy: np.ndarray) -> np.ndarray:
        xy = np.asarray(xy, dtype=np.float64)
        d = self.p1 - self.p0
        length = float(np.linalg.norm(d))
        along = d / length
        normal = np.array([-along[1], along[0]])
        rel = xy - self.p0
        a = rel @ along
        n = rel @ normal
        on = (a >= 0) & (a <= length)
        if self.kind == "washboard":
            inside = on & (n >= 0) & (n <= self.width_m)
            return np.where(
                inside, self.size_m * 0.5 * (1 - np.cos(2 * math.pi * n / self.wavelength_m)), 0.0
            )
        if self.kind == "log":
            r = self.size_m / 2
            return np.where(on & (np.abs(n) < r), np.sqrt(np.clip(r * r - n * n, 0, None)), 0.0)
        if self.kind == "curb":
            # ground drops by size_m on the normal's positive side, over 2 cm
            return np.where(on, -self.size_m * np.clip(n / 0.02, 0.0, 1.0), 0.0)
        raise WorldError(f"unknown terrain feature kind {self.kind!r}")


@dataclass(frozen=True, eq=False)
class World:
    """Everything the renderer and the kinematics need to know about the world."""

    surfaces: tuple[Surface, ...]
    ground: Surface  # texture and tiling of the infinite ground plane z = 0
    moving: dict[str, MovingPath]  # surface name prefix -> path
    terrain: tuple[TerrainFeature, ...]
    sky_horizon: float = 190.0
    sky_zenith: float = 235.0
    sun_direction: np.ndarray | None = None  # unit vector, world frame
    sun_bloom_half_width_px: int = 3
    name: str = "world"
    # how the bloom looks: "column" (the whole column saturated, hard-edged), "halo" (a
    # saturated core in a soft glow that fades over sun_bloom_halo_px), "smear" (a halo
    # column that reaches only sun_bloom_reach of the way from the sun to the frame's edge)
    sun_bloom_style: str = "column"
    sun_bloom_halo_px: float = 0.0
    sun_bloom_reach: float = 1.0

    def surfaces_at(self, t_s: float) -> list[Surface]:
        if not self.moving:
            return list(self.surfaces)
        out = []
        for s in self.surfaces:
            path = self.moving.get(s.group)
            out.append(s.moved(path.offset(t_s)) if path is not None else s)
        return out

    def offset_of(self, surface: Surface, t_s: float) -> np.ndarray:
        """How far a surface has moved from its place at t = 0 (m, world)."""
        path = self.moving.get(surface.group)
        return np.zeros(3) if path is None else path.offset(t_s) - path.offset(0.0)

    def surface(self, name: str) -> Surface:
        for s in self.surfaces:
            if s.name == name:
                return s
        raise WorldError(f"world {self.name!r} has no surface {name!r}")

    def ground_height(self, xy: np.ndarray) -> np.ndarray:
        xy = np.asarray(xy, dtype=np.float64)
        h = np.zeros(xy.shape[:-1])
        for f in self.terrain:
            h = h + f.height(xy)
        return h

    def wall_segments(self, t_s: float) -> np.ndarray:
        """(M, 2, 2): the ground footprints of the vertical surfaces a vehicle can hit
        (walls standing on the ground; posters and roofs are not)."""
        if not self.moving:
            return self._static_walls
        return _walls(self.surfaces_at(t_s))

    @functools.cached_property
    def _static_walls(self) -> np.ndarray:
        return _walls(self.surfaces)

    def clearance(self, xy_m: np.ndarray, t_s: float) -> float:
        """Distance (m) from a ground point to the nearest wall footprint."""
        segs = self.wall_segments(t_s)
        if len(segs) == 0:
            return math.inf
        a, b = segs[:, 0], segs[:, 1]
        ab = b - a
        t = np.clip(((xy_m - a) * ab).sum(1) / np.maximum((ab**2).sum(1), 1e-12), 0.0, 1.0)
        d = xy_m - (a + t[:, None] * ab)
        return float(np.sqrt((d**2).sum(1)).min())

    def first_hit(self, origin_m: np.ndarray, ray: np.ndarray, t_s: float) -> tuple[float, str]:
        """Distance and name of the first surface a unit ray hits ("ground", "sky")."""
        best, name = math.inf, "sky"
        for s in self.surfaces_at(t_s):
            t, hit = plane_hits(s, origin_m, ray)
            if bool(hit) and float(t) < best:
                best, name = float(t), s.name
        if ray[2] < 0:
            tg = -origin_m[2] / ray[2]
            if tg < best:
                best, name = float(tg), "ground"
        return best, name


def _walls(surfaces) -> np.ndarray:
    segs = [
        (s.origin_m[:2], s.origin_m[:2] + s.width_m * s.u_axis[:2])
        for s in surfaces
        if abs(s.normal[2]) < 0.5 and s.origin_m[2] < 0.3 and s.height_m >= 0.05
    ]
    return np.array(segs, dtype=np.float64).reshape(-1, 2, 2)


# --------------------------------------------------------------------------- loading
def _vec(d: dict, key: str, n: int, where: str) -> np.ndarray:
    try:
        v = np.asarray(d[key], dtype=np.float64)
    except (KeyError, TypeError, ValueError) as exc:
        raise WorldError(f"{where}: missing or bad {key!r}") from exc
    if v.shape != (n,) or not np.all(np.isfinite(v)):
        raise WorldError(f"{where}: {key!r} must be {n} finite numbers")
    return v


def _obj(v, where: str) -> dict:
    if not isinstance(v, dict):
        raise WorldError(f"{where} must be a JSON object, got {type(v).__name__}")
    return v


def _list(d: dict, key: str, where: str) -> list:
    v = d.get(key, [])
    if not isinstance(v, list):
        raise WorldError(f"{where}: {key!r} must be a list")
    return v


def _pos(d: dict, key: str, where: str, default: float | None = None) -> float:
    v = _num(d, key, where, default)
    if v <= 0:
        raise WorldError(f"{where}: {key!r} must be positive, got {v}")
    return v


def _num(d: dict, key: str, where: str, default: float | None = None) -> float:
    if key not in d:
        if default is None:
            raise WorldError(f"{where}: missing {key!r}")
        return default
    try:
        v = float(d[key])
    except (TypeError, ValueError) as exc:
        raise WorldError(f"{where}: {key!r} must be a number") from exc
    if not math.isfinite(v):
        raise WorldError(f"{where}: {key!r} must be finite")
    return v


def box_surfaces(
    name: str,
    center_xy: np.ndarray,
    size: np.ndarray,
    yaw_rad: float,
    texture: Texture,
    px_per_m: float | None,
    base_z: float = 0.0,
    top: bool = True,
) -> list[Surface]:
    """The four outward walls (and optionally the top) of an upright box."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    ex, ey = np.array([c, s, 0.0]), np.array([-s, c, 0.0])
    up = np.array([0.0, 0.0, 1.0])
    hx, hy, hz = size / 2.0
    ctr = np.array([center_xy[0], center_xy[1], base_z])
    faces = {
        "+x": (ctr + hx * ex - hy * ey, ey, 2 * hy),
        "+y": (ctr + hy * ey + hx * ex, -ex, 2 * hx),
        "-x": (ctr - hx * ex + hy * ey, -ey, 2 * hy),
        "-y": (ctr - hy * ey - hx * ex, ex, 2 * hx),
    }
    out = [
        Surface(f"{name}/{k}", o, u, up, w, float(size[2]), texture, px_per_m, group=name)
        for k, (o, u, w) in faces.items()
    ]
    if top:
        o = ctr - hx * ex - hy * ey + size[2] * up
        out.append(Surface(f"{name}/top", o, ex, ey, 2 * hx, 2 * hy, texture, px_per_m, group=name))
    return out


def load_world(path: str | Path) -> World:
    """Load a world JSON file (see static/worlds/); WorldError names what is wrong."""
    path = Path(path)
    if not path.is_absolute() and not path.exists():
        path = STATIC_DIR / "worlds" / path
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError as exc:
        raise WorldError(f"world file not found: {path}") from exc
    except (OSError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise WorldError(f"world file {path} is not valid JSON: {exc}") from exc
    return world_from_dict(data, str(path), path.stem)


def world_from_dict(data: dict, where: str = "world", default_name: str = "world") -> World:
    """Build a World from its JSON object; `where` names it in errors."""
    if not isinstance(data, dict):
        raise WorldError(f"{where} must hold a JSON object")
    textures: dict[str, Texture] = {}

    def tex(name: str) -> Texture:
        if name not in textures:
            textures[name] = Texture.load(name)
        return textures[name]

    g = _obj(data.get("ground", {}), f"{where} ground")
    ground = Surface(
        "ground",
        np.zeros(3),
        np.array([1.0, 0, 0]),
        np.array([0, 1.0, 0]),
        math.inf,
        math.inf,
        tex(g.get("texture", "gravel.png")),
        _pos(g, "px_per_m", where + " ground", 128.0),
    )
    surfaces: list[Surface] = []
    moving: dict[str, MovingPath] = {}
    boxes: dict[str, tuple] = {}
    for i, b in enumerate(_list(data, "boxes", where)):
        w = f"{where} boxes[{i}]"
        _obj(b, w)
        name = str(b.get("name", f"box{i}"))
        ctr, size = _vec(b, "center", 2, w), _vec(b, "size", 3, w)
        if np.any(size <= 0):
            raise WorldError(f"{w}: size must be positive")
        yaw = math.radians(_num(b, "yaw_deg", w, 0.0))
        t = tex(str(b.get("texture", "brick.png")))
        ppm = None if b.get("px_per_m", 128.0) is None else _pos(b, "px_per_m", w, 128.0)
        surfaces += box_surfaces(
            name,
            ctr,
            size,
            yaw,
            t,
            None if ppm is None else float(ppm),
            top=bool(b.get("top", True)),
        )
        boxes[name] = (ctr, size, yaw)
        if "path" in b:
            pts = b["path"]
            try:
                times = np.array([float(p["t_s"]) for p in pts])
                offs = np.array([[*(np.asarray(p["xy"], float) - ctr), 0.0] for p in pts])
            except (KeyError, TypeError, ValueError) as exc:
                raise WorldError(f"{w}: bad path") from exc
            if len(times) < 2 or np.any(np.diff(times) <= 0):
                raise WorldError(f"{w}: path needs >= 2 points with increasing t_s")
            moving[name] = MovingPath(times, offs)
    for i, p in enumerate(_list(data, "posters", where)):
        w = f"{where} posters[{i}]"
        _obj(p, w)
        on = p.get("on")
        if on not in boxes:
            raise WorldError(f"{w}: 'on' must name a box, got {on!r}")
        face = p.get("face", "-x")
        wall = next((s for s in surfaces if s.name == f"{on}/{face}"), None)
        if wall is None or face == "top":
            raise WorldError(f"{w}: box {on!r} has no wall {face!r}")
        pw, ph = _pos(p, "width_m", w), _pos(p, "height_m", w)
        along = _num(p, "offset_m", w, 0.0) + wall.width_m / 2 - pw / 2
        low = _num(p, "center_height_m", w) - ph / 2
        origin = wall.point(along, low) + 0.02 * wall.normal  # proud of the wall
        surfaces.append(
            Surface(
                str(p.get("name", f"poster{i}")),
                origin,
                wall.u_axis,
                wall.v_axis,
                pw,
                ph,
                tex(str(p.get("texture", ""))),
                None,
                _num(p, "brightness", w, 1.0),
                group=on,
            )
        )
    terrain = []
    for i, f in enumerate(_list(data, "terrain", where)):
        w = f"{where} terrain[{i}]"
        _obj(f, w)
        kind = f.get("kind")
        if kind not in ("washboard", "log", "curb"):
            raise WorldError(f"{w}: kind must be washboard, log or curb")
        feat = TerrainFeature(
            kind,
            _vec(f, "p0", 2, w),
            _vec(f, "p1", 2, w),
            _pos(f, "size_m", w),
            _num(f, "width_m", w, 0.0),
            _pos(f, "wavelength_m", w, 0.5),
        )
        if np.linalg.norm(feat.p1 - feat.p0) < 1e-6:
            raise WorldError(f"{w}: p0 and p1 must differ")
        terrain.append(feat)
        if kind == "log":  # the log is also something the camera sees
            mid = (feat.p0 + feat.p1) / 2
            length = float(np.linalg.norm(feat.p1 - feat.p0))
            yaw = math.atan2(*(feat.p1 - feat.p0)[::-1])
            surfaces += box_surfaces(
                f"log{i}",
                mid,
                np.array([length, feat.size_m, feat.size_m]),
                yaw,
                tex("gravel.png"),
                256.0,
            )
    sun = data.get("sun")
    sun_dir = None
    if sun:
        az = math.radians(_num(sun, "azimuth_deg", where + " sun"))
        el = math.radians(_num(sun, "elevation_deg", where + " sun"))
        sun_dir = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    sky = data.get("sky", {})
    return World(
        tuple(surfaces),
        ground,
        moving,
        tuple(terrain),
        _num(sky, "horizon", where, 190.0),
        _num(sky, "zenith", where, 235.0),
        sun_dir,
        int(_num(sun or {}, "bloom_half_width_px", where, 3.0)),
        str(data.get("name", default_name)),
        _bloom_style(sun or {}, where),
        _num(sun or {}, "bloom_halo_px", where, 0.0),
        _num(sun or {}, "bloom_reach", where, 1.0),
    )


def _bloom_style(sun: dict, where: str) -> str:
    style = str(sun.get("bloom_style", "column"))
    if style not in ("column", "halo", "smear"):
        raise WorldError(f"{where}: sun bloom_style {style!r}: column, halo or smear")
    return style
