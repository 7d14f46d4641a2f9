"""Camera models and calibration files: every conformance vector (computed with
cv2.omnidir, cv2.fisheye, cv2.projectPoints and independent implementations of the
double sphere, EUCM and OCamCalib models), every file format, the mount, bad files."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from tracking.cameras import (
    MountedCamera,
    UnifiedCamera,
    camera_from_dict,
    load_camera,
    mounted,
)
from tracking.cameras.optical import (
    DoubleSphereCamera,
    EquirectangularCamera,
    EucmCamera,
    KannalaBrandtCamera,
    MeiCamera,
    PinholeRadtanCamera,
)
from tracking.errors import CameraModelError
from tracking.frames import direction_to_ray, ray_to_direction

DATA = Path(__file__).resolve().parents[1] / "data"
VECTORS = json.loads((DATA / "camera-vectors.json").read_text())
FILES = DATA / "calibrations"


def _angle(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    return math.atan2(np.linalg.norm(np.cross(a, b)), float(a @ b))


def _mei(p):
    K = p["K"]
    return MeiCamera(
        p["xi"],
        K[0][0],
        K[1][1],
        K[0][2],
        K[1][2],
        p["width"],
        p["height"],
        *p["D_k1_k2_p1_p2"],
        skew=K[0][1],
    )


def _kb(p):
    K = p["K"]
    return KannalaBrandtCamera(
        K[0][0], K[1][1], K[0][2], K[1][2], p["width"], p["height"], *p["D_k1_k2_k3_k4"]
    )


def _pinhole(p):
    K = p["K"]
    return PinholeRadtanCamera(
        K[0][0], K[1][1], K[0][2], K[1][2], p["width"], p["height"], *p["D_k1_k2_p1_p2_k3"]
    )


def _ds(p):
    return DoubleSphereCamera(**p)


def _eucm(p):
    return EucmCamera(**p)


SETS = [
    (key, make, s)
    for key, make in [
        ("mei_omnidir", _mei),
        ("kannala_brandt_fisheye", _kb),
        ("pinhole_radtan", _pinhole),
        ("double_sphere", _ds),
        ("eucm", _eucm),
    ]
    for s in VECTORS[key]["sets"]
]


@pytest.mark.parametrize("key,make,s", SETS, ids=[s["name"] for _, _, s in SETS])
def test_conformance_vectors(key, make, s):
    cam = make(s["params"])
    for e in s["vectors"]:
        uv = cam.ray_to_pixel(e["point"])
        assert np.abs(uv - e["pixel"]).max() < 1e-6, (e["theta_deg"], uv, e["pixel"])
        ray = cam.pixel_to_ray(e["pixel"])
        assert _angle(ray, e["point"]) < 1e-9, e["theta_deg"]
    for bad in s.get("rejected_rays", []):
        # a ray the model cannot image (beyond its domain, or where the distortion folds)
        t = math.radians(bad["theta_deg"])
        ray = np.array([math.sin(t) * 0.6, math.sin(t) * 0.8, math.cos(t)])
        assert (
            not np.isfinite(cam.ray_to_pixel(ray)).all()
            or not np.isfinite(cam.pixel_to_ray(np.nan_to_num(cam.ray_to_pixel(ray)))).all()
            or _angle(cam.pixel_to_ray(cam.ray_to_pixel(ray)), ray) > 1e-6
        ), bad


def test_ocamcalib_vectors_through_its_file():
    o = VECTORS["ocamcalib"]
    cam = load_camera(FILES / "calib_results_SYNTHETIC.txt")
    assert (cam.width, cam.height) == (1280, 960)
    for e in o["pixel_to_ray"]:
        assert _angle(cam.pixel_to_ray([e["u"], e["v"]]), e["ray_optical_frame"]) < 1e-9
    for e in o["ray_to_pixel"]:
        # world2cam is OCamCalib's fitted inverse polynomial: its own figures, exactly
        assert np.abs(cam.ray_to_pixel(e["ray_optical_frame"]) - e["u_v_from_invpol"]).max() < 1e-6


def test_spec_mei_is_cv2_omnidir_through_the_spec_frame():
    check = VECTORS["omni_sequence_spec_mei_check"]
    p = check["params"]
    K = p["K"]
    cam = camera_from_dict(
        {
            "model": "mei",
            "xi": p["xi"],
            "fx": K[0][0],
            "fy": K[1][1],
            "cx": K[0][2],
            "cy": K[1][2],
            "k1": p["D"][0],
            "k2": p["D"][1],
            "p1": p["D"][2],
            "p2": p["D"][3],
            "width": 1024,
            "height": 1024,
            "min_elevation_deg": -55.0,
            "max_elevation_deg": 35.0,
        }
    )
    for e in check["vectors"]:
        ray = direction_to_ray(math.radians(e["azimuth_deg"]), math.radians(e["elevation_deg"]))
        assert np.abs(cam.project(ray) - e["pixel_cv2_omnidir"]).max() < 1e-6
        assert np.abs(cam.ray_to_pixel(e["ray_optical"]) - e["pixel_cv2_omnidir"]).max() < 1e-6
        assert _angle(cam.lift(e["pixel_cv2_omnidir"]), ray) < 1e-9
    assert math.degrees(cam.max_elevation_rad) == pytest.approx(35.0)
    assert not cam.imaged(direction_to_ray(0.3, math.radians(40.0)))


def test_spec_mei_without_distortion_is_unified():
    uni = UnifiedCamera(xi=1.0, gamma=160.0, min_elevation_rad=-1.2, max_elevation_rad=0.6)
    d = dict(uni.to_dict(), model="mei", fx=160.0, fy=160.0)
    mei = camera_from_dict(d)
    rng = np.random.default_rng(3)
    rays = direction_to_ray(rng.uniform(-math.pi, math.pi, 5000), rng.uniform(-1.2, 0.6, 5000))
    assert np.abs(mei.project(rays) - uni.project(rays)).max() < 1e-9
    assert np.array_equal(mei.imaged(rays), uni.imaged(rays))
    px = uni.project(rays)
    assert np.abs(mei.lift(px) - uni.lift(px)).max() < 1e-9
    # and the optical face of the unified model is the same frame
    assert np.abs(uni.pixel_to_ray(px) - mei.pixel_to_ray(px)).max() < 1e-9


def test_spec_equirectangular_formula():
    cam = camera_from_dict({"model": "equirectangular", "width": 1440, "height": 720})
    rng = np.random.default_rng(4)
    uv = np.stack([rng.uniform(-0.49, 1439.49, 2000), rng.uniform(-0.49, 719.49, 2000)], -1)
    az, el = ray_to_direction(cam.lift(uv))
    want_az = np.radians(180.0 - 360.0 * (uv[:, 0] + 0.5) / 1440)
    want_el = np.radians(90.0 - 180.0 * (uv[:, 1] + 0.5) / 720)
    assert np.abs(np.angle(np.exp(1j * (az - want_az)))).max() < 1e-9
    assert np.abs(el - want_el).max() < 1e-9
    back = cam.project(cam.lift(uv))
    assert np.abs(back - uv).max() < 1e-6
    # forward is the middle of the frame, left is left, and the frame's edges meet behind
    assert np.abs(cam.project([1.0, 0.0, 0.0]) - [719.5, 359.5]).max() < 1e-9
    assert cam.project([0.0, 1.0, 0.0])[0] == pytest.approx(359.5)
    assert cam.imaged(direction_to_ray(math.radians(179.9), 0.0))
    assert cam.imaged(direction_to_ray(math.radians(-179.9), 0.0))
    assert cam.min_elevation_rad == pytest.approx(-math.pi / 2, abs=0.01)


def test_kalibr_camchain_each_camera():
    path = FILES / "camchain_SYNTHETIC.yaml"
    mei = load_camera(path)
    assert isinstance(mei.optical, MeiCamera) and mei.frame == "mirror"
    assert (mei.optical.xi, mei.optical.fx, mei.optical.p2) == (0.95, 224.0, -0.0003)
    kinds = {
        "cam1": DoubleSphereCamera,
        "cam2": EucmCamera,
        "cam3": KannalaBrandtCamera,
        "cam4": PinholeRadtanCamera,
    }
    for cam_id, cls in kinds.items():
        cam = load_camera(f"{path}#{cam_id}")
        assert isinstance(cam.optical, cls), cam_id
        assert cam.frame == "forward"
        assert load_camera(path, camera_id=cam_id).optical.to_dict() == cam.optical.to_dict()
    with pytest.raises(CameraModelError, match="cam0, cam1, cam2, cam3, cam4"):
        load_camera(path, camera_id="cam7")


def test_opencv_files():
    omni = load_camera(FILES / "omnidir_calibration.yaml")
    assert isinstance(omni.optical, MeiCamera)
    assert (omni.optical.xi, omni.optical.skew, omni.optical.k1) == (1.35, 1.8, -0.32)
    assert (omni.width, omni.height) == (1280, 960)
    # the XML form of the same (no size in it: the size comes from the frames)
    with pytest.raises(CameraModelError, match="image_width"):
        load_camera(FILES / "omnidir_calibration.xml")
    fish = load_camera(FILES / "fisheye_calibration.yaml")
    assert isinstance(fish.optical, KannalaBrandtCamera)
    assert fish.optical.k4 == pytest.approx(0.0069)
    cam_odocal = load_camera(FILES / "camodocal_MEI_SYNTHETIC.yaml")
    assert cam_odocal.optical.to_dict() == mei_spec_example().to_dict()


def mei_spec_example() -> MeiCamera:
    return _mei(VECTORS["mei_omnidir"]["sets"][0]["params"])


def test_round_trip_through_camera_json(tmp_path):
    for path in sorted(FILES.iterdir()):
        if path.suffix == ".xml":
            continue
        cam = load_camera(path)
        out = tmp_path / "camera.json"
        out.write_text(json.dumps(cam.to_dict()))
        again = load_camera(tmp_path)  # a folder holding camera.json
        v, u = np.mgrid[0 : cam.height : 37, 0 : cam.width : 41].astype(float)
        uv = np.stack([u, v], -1).reshape(-1, 2)
        a, b = cam.lift(uv), again.lift(uv)
        assert np.array_equal(np.isnan(a), np.isnan(b)), path.name
        assert np.nanmax(np.abs(a - b)) < 1e-12, path.name


@pytest.mark.parametrize("name", sorted(p.name for p in FILES.iterdir() if p.suffix != ".xml"))
def test_every_model_round_trips_over_its_valid_area(name):
    cam = load_camera(FILES / name)
    mask = cam.valid_mask()
    assert mask.mean() > 0.3, "most of the frame images something"
    v, u = np.nonzero(mask)
    uv = np.stack([u, v], -1)[::97].astype(float)
    rays = cam.lift(uv)
    assert np.isfinite(rays).all()
    assert cam.imaged(rays).all()
    tol = 0.05 if "calib_results" in name else 1e-6  # OCamCalib's inverse is a fit
    assert np.abs(cam.project(rays) - uv).max() < tol


def test_mount_turns_the_view():
    base = load_camera(FILES / "camodocal_MEI_SYNTHETIC.yaml")
    turned = mounted(base, (0.0, 0.0, 90.0))  # the camera's forward is the vehicle's left
    rays = direction_to_ray(np.radians([0.0, 30.0, -60.0]), np.radians([0.0, 10.0, -20.0]))
    left = direction_to_ray(np.radians([90.0, 120.0, 30.0]), np.radians([0.0, 10.0, -20.0]))
    assert np.abs(turned.project(left) - base.project(rays)).max() < 1e-9
    tilted = mounted(UnifiedCamera(), (0.0, 10.0, 0.0))  # nose down 10 degrees
    assert isinstance(tilted, MountedCamera)
    level = UnifiedCamera()
    ahead = direction_to_ray(0.0, 0.0)
    below = direction_to_ray(0.0, math.radians(-10.0))
    assert np.abs(tilted.project(below) - level.project(ahead)).max() < 1e-6
    assert mounted(level, (0.0, 0.0, 0.0)) is level
    with pytest.raises(CameraModelError, match="mount"):
        MountedCamera(base.optical, mount_rpy_deg=(0.0, float("nan"), 0.0))


def test_valid_circle_limits_the_image():
    base = load_camera(FILES / "camodocal_MEI_SYNTHETIC.yaml")
    d = dict(base.to_dict(), valid_circle_px=[515.3, 508.7, 60.0, 400.0])
    ring = camera_from_dict(d)
    mask = ring.valid_mask()
    assert not mask[508, 515] and not mask[5, 5] and mask[508, 515 + 200]
    assert not ring.imaged(ring.lift([515.3, 508.7 + 20]))
    assert ring.imaged(ring.lift([515.3, 508.7 + 200]))
    assert camera_from_dict(ring.to_dict()).valid_circle_px == (515.3, 508.7, 60.0, 400.0)


def test_equirectangular_spec_string_needs_a_2_to_1_size():
    cam = load_camera("equirectangular", size=(1920, 960))
    assert isinstance(cam.optical, EquirectangularCamera)
    assert load_camera("equirectangular:1920x960").to_dict() == cam.to_dict()
    with pytest.raises(CameraModelError, match="frame size"):
        load_camera("equirectangular")
    with pytest.raises(CameraModelError, match="2:1"):
        load_camera("equirectangular", size=(1280, 960))


@pytest.mark.parametrize(
    "name,content,match",
    [
        ("camera.json", '{"model": "fisheye624", "width": 10, "height": 10}', "supported"),
        ("camera.json", '{"model": "mei", "xi": 0.9}', "needs 'fx'"),
        (
            "camera.json",
            '{"model": "ds", "xi": 0.1, "alpha": 3, "fx": 1, "fy": 1, '
            '"cx": 1, "cy": 1, "width": 10, "height": 10}',
            "alpha",
        ),
        ("camera.json", "{not json", "not JSON"),
        (
            "camera.json",
            '{"model": "mei", "xi": "x", "fx": 1, "fy": 1, "cx": 1, "cy": 1, '
            '"width": 10, "height": 10}',
            "not a number",
        ),
        ("calib.bin", "\x00\x01garbage", "supported"),
        (
            "calib.yaml",
            "cam0: {camera_model: fov, intrinsics: [1, 1, 1, 1, 1],"
            " distortion_model: none, resolution: [10, 10]}",
            "supported: omni-radtan",
        ),
        (
            "calib.yaml",
            "cam0: {camera_model: omni, intrinsics: [1, 2],"
            " distortion_model: radtan, distortion_coeffs: [0, 0, 0, 0], resolution: [9, 9]}",
            "2 intrinsics",
        ),
        ("calib.yaml", ": : :\n  - [", "not YAML"),
        ("calib.yaml", "%YAML:1.0\nfoo: 1\n", "no xi"),
        (
            "calib.yaml",
            "%YAML:1.0\nmodel_type: SCARAMUZZA\nimage_width: 5\nimage_height: 5\n",
            "supported: MEI",
        ),
        ("calib_results.txt", "#polynomial coefficients\n3 -100 0\n", "5 rows"),
        ("calib_results.txt", "#p\n3 -100 0\n2 1 1\n1 1\n1 0 0\n10 10\n", "count"),
        ("calib_results.txt", "#p\n2 100 0\n2 1 1\n1 1\n1 0 0\n10 10\n", "negative"),
    ],
)
def test_bad_calibration_files_are_clear_errors(tmp_path, name, content, match):
    p = tmp_path / name
    p.write_text(content)
    with pytest.raises(CameraModelError, match=match):
        load_camera(p)


def test_missing_file_and_wrong_size_are_clear_errors(tmp_path):
    with pytest.raises(CameraModelError, match="no such file"):
        load_camera(tmp_path / "nope.yaml")
    with pytest.raises(CameraModelError, match="1024x1024 frames, the camera gives 640x480"):
        load_camera(FILES / "camodocal_MEI_SYNTHETIC.yaml", size=(640, 480))
