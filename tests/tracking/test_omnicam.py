"""Camera geometry: conformance vectors, round trips, views, bank, transfer, panorama."""

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.sim.render import ImagingEffects, RayCaster
from drivers.sim.world import load_world
from tracking.cameras import PinholeCamera, UnifiedCamera, camera_from_dict
from tracking.frames import (
    Pose,
    direction_to_ray,
    ray_to_direction,
    rpy_from_rotation,
    wrap_angle,
    wrap_angle_rad,
)
from tracking.views import (
    Panorama,
    ViewBank,
    ViewLUT,
    VirtualView,
    apply_homography,
    view_transfer_homography,
)

# the spec's own copy beside the project when it is there, else the copy the tests ship
REPO = Path(__file__).resolve().parents[2]
SPEC = REPO.parent / "shared" / "specs" / "omni-sequence-vectors.json"
if not SPEC.exists():
    SPEC = REPO / "tests" / "data" / "omni-sequence-vectors.json"
VECTORS = json.loads(SPEC.read_text())


@pytest.mark.parametrize("e", VECTORS["camera_projection"])
def test_projection_vectors(e):
    cam = camera_from_dict(e["camera"])
    uv = cam.project(
        direction_to_ray(math.radians(e["azimuth_deg"]), math.radians(e["elevation_deg"]))
    )
    assert abs(uv[0] - e["u"]) < 1e-6 and abs(uv[1] - e["v"]) < 1e-6


@pytest.mark.parametrize("e", VECTORS["camera_lift"])
def test_lift_vectors(e):
    cam = camera_from_dict(e["camera"])
    az, el = ray_to_direction(cam.lift([e["u"], e["v"]]))
    assert abs(math.degrees(az) - e["azimuth_deg"]) < 1e-6
    assert abs(math.degrees(el) - e["elevation_deg"]) < 1e-6


@pytest.mark.parametrize("e", VECTORS["view_pixel_to_direction"])
def test_view_vectors(e):
    az, el = ray_to_direction(VirtualView.from_dict(e["view"]).pixel_to_ray([e["px"], e["py"]]))
    assert abs(math.degrees(az) - e["azimuth_deg"]) < 1e-6
    assert abs(math.degrees(el) - e["elevation_deg"]) < 1e-6


@pytest.mark.parametrize("xi", [1.0, 0.8, 0.5])
def test_round_trip_1e5_rays(xi):
    rng = np.random.default_rng(1)
    # for xi < 1 rays above asin(xi) fall on the mirror's other sheet: not imaged
    top = min(math.radians(60), math.asin(xi) - 1e-3)
    cam = UnifiedCamera(xi=xi, min_elevation_rad=-math.pi / 2, max_elevation_rad=top)
    az = rng.uniform(-math.pi, math.pi, 100_000)
    el = rng.uniform(-math.pi / 2 + 1e-6, top, 100_000)
    rays = direction_to_ray(az, el)
    back = cam.lift(cam.project(rays))
    chord = np.linalg.norm(rays - back, axis=1)  # = the angle, to 1e-20, at this size
    assert chord.max() < 1e-9
    above = direction_to_ray(az[:100], np.full(100, math.asin(xi) + 0.05))
    if xi < 1:
        assert not cam.imaged(above).any()


@settings(max_examples=200, deadline=None)
@given(st.floats(-math.pi, math.pi), st.floats(math.radians(-89.9), math.radians(35.0)))
def test_round_trip_edges(az, el):
    cam = UnifiedCamera()
    r = direction_to_ray(az, el)
    assert np.linalg.norm(cam.lift(cam.project(r)) - r) < 1e-9


@settings(max_examples=300, deadline=None)
@given(st.floats(-50.0, 50.0))
def test_scalar_wrap_agrees_with_the_array_wrap(a):
    w = wrap_angle_rad(a)
    assert -math.pi < w <= math.pi
    assert abs(math.remainder(w - a, 2 * math.pi)) < 1e-12  # the same angle
    # as the array wrap (which may put an angle within rounding of pi at either end)
    assert abs(math.remainder(w - float(wrap_angle(a)), 2 * math.pi)) < 1e-12


def test_scalar_wrap_edges():
    assert wrap_angle_rad(math.pi) == math.pi
    assert wrap_angle_rad(-math.pi) == math.pi  # the interval is (-pi, pi]
    assert wrap_angle_rad(3 * math.pi) == pytest.approx(math.pi)
    assert wrap_angle_rad(0.0) == 0.0


def test_centre_rim_and_bad_input():
    cam = UnifiedCamera()
    assert np.allclose(cam.lift([cam.cx, cam.cy]), [0, 0, -1])  # the centre looks straight down
    rim = cam.project(direction_to_ray(0.3, cam.max_elevation_rad))
    assert (
        abs(np.hypot(rim[0] - cam.cx, rim[1] - cam.cy) - 160 * math.tan(math.radians(45 + 17.5)))
        < 1e-9
    )
    for bad in ([np.nan, 0, 1], [np.inf, 0, 0]):
        with pytest.raises(ValueError):
            cam.project(bad)
    with pytest.raises(ValueError):
        cam.lift([np.nan, 3.0])
    with pytest.raises(ValueError):
        cam.project([0.0, 0.0, 0.0])
    with pytest.raises(ValueError):
        camera_from_dict({"model": "fisheye"})


def test_homography_maps_to_same_disc_pixel():
    cam = UnifiedCamera()
    v1, v2 = VirtualView(math.radians(10), 0.05), VirtualView(math.radians(30), math.radians(12))
    H = view_transfer_homography(v1, v2)
    rng = np.random.default_rng(0)
    p1 = rng.uniform([0, 0], [299, 199], (200, 2))
    p2 = apply_homography(H, p1)
    d1 = cam.project(v1.pixel_to_ray(p1))
    d2 = cam.project(v2.pixel_to_ray(p2))
    assert np.max(np.abs(d1 - d2)) < 1e-6


def test_bank_nearest_and_memory():
    bank = ViewBank(UnifiedCamera())
    assert len(bank) == 48 and bank.nbytes == 48 * 300 * 200 * 2 * 4
    lut = bank.nearest(direction_to_ray(math.radians(23.0), math.radians(1.0)))
    assert abs(math.degrees(lut.view.azimuth_rad) - 22.5) < 1e-9 and lut.view.altitude_rad == 0.0
    lut = bank.nearest(direction_to_ray(math.radians(-179.0), math.radians(25.0)))
    assert abs(abs(math.degrees(lut.view.azimuth_rad)) - 180) < 1e-9


def test_panorama_pixel_direction_round_trip():
    pano = Panorama(UnifiedCamera(), 1024)
    az = np.array([0.0, 1.0, -2.5, 3.0])
    el = np.array([0.0, 0.3, -0.5, 0.1])
    a2, e2 = pano.pixel_to_direction(pano.direction_to_pixel(az, el))
    assert np.allclose(a2, az) and np.allclose(e2, el)
    assert abs(pano.direction_to_pixel(0.0, 0.0)[0] - (pano.width / 2 - 0.5)) < 1e-9


def _psnr(a, b, mask):
    d = a.astype(float)[mask] - b.astype(float)[mask]
    return 10 * math.log10(255**2 / np.mean(d * d))


def test_view_from_disc_agrees_with_direct_pinhole_render():
    world = load_world("street.json")
    vehicle = Pose(11.0, 0.5, 0.6, 0.0, 0.0, 0.1)  # 4 m from the hall's poster
    cam = UnifiedCamera(gamma=260.0, cx=511.5, cy=511.5, width=1024, height=1024)
    disc = RayCaster(world, cam).render(vehicle, 0.0, ImagingEffects(noise_std=0, blooming=False))
    target = world.surface("poster-astronaut").corners().mean(axis=0)
    az, el = ray_to_direction(vehicle.to_body(target))
    view = VirtualView(float(az), float(el))
    from_disc = ViewLUT.build(cam, view).render(disc)
    Rv = view.rotation
    R_wp = vehicle.rotation @ np.stack([Rv[2], -Rv[0], -Rv[1]], axis=1)
    r, p, y = rpy_from_rotation(R_wp)
    pin = PinholeCamera(
        view.f, view.f, (view.width - 1) / 2, (view.height - 1) / 2, view.width, view.height
    )
    direct = RayCaster(world, pin).render(
        Pose(vehicle.x_m, vehicle.y_m, vehicle.z_m, r, p, y),
        0.0,
        ImagingEffects(noise_std=0, blooming=False),
    )
    # compare where the omnicam sees (below its rim) and above the horizon: the hall's wall
    # and poster; the ground's texture level of detail differs between the two cameras
    v, u = np.mgrid[0 : view.height, 0 : view.width]
    rays = view.pixel_to_ray(np.stack([u, v], axis=-1).astype(float))
    mask = cam.imaged(rays) & ((rays @ vehicle.rotation.T)[..., 2] > 0.02)
    mask[:3], mask[-3:], mask[:, :3], mask[:, -3:] = False, False, False, False
    assert mask.mean() > 0.4
    assert direct[mask].std() > 20  # textured content
    assert _psnr(from_disc, direct, mask) > 28.0
