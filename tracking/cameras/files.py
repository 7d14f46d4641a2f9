"""Calibration files -> camera models: `load_camera(path)`.

Read: the sequence format's camera.json (or a sequence folder holding one); OpenCV
FileStorage YAML/XML from cv2.omnidir (camera_matrix, distortion_coefficients, xi),
cv2.fisheye (K, D) and cv2.calibrateCamera (camera_matrix, distortion_coefficients);
CamOdoCal/VINS YAML (model_type MEI, KANNALA_BRANDT, PINHOLE); Kalibr camchain YAML
(omni-radtan, omni-none, ds, eucm, pinhole-equidistant, pinhole-radtan, pinhole-none);
OCamCalib's calib_results.txt; and "equirectangular" (a 360-degree camera's 2:1 frames).
Everything else is a CameraModelError naming what is supported.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np

from tracking.cameras.models import Camera, UnifiedCamera, camera_from_dict
from tracking.cameras.mounted import MountedCamera
from tracking.cameras.optical import (
    DoubleSphereCamera,
    EquirectangularCamera,
    EucmCamera,
    KannalaBrandtCamera,
    MeiCamera,
    OcamCamera,
    PinholeRadtanCamera,
)
from tracking.errors import CameraModelError

SUPPORTED = (
    "camera.json (or a sequence folder), OpenCV FileStorage .yaml/.xml (cv2.omnidir,"
    " cv2.fisheye, cv2.calibrateCamera), CamOdoCal .yaml (MEI, KANNALA_BRANDT, PINHOLE),"
    " Kalibr camchain .yaml (omni, ds, eucm, pinhole with radtan/equidistant/none),"
    " OCamCalib calib_results.txt, or 'equirectangular'"
)


def load_camera(
    path: str | Path, size: tuple[int, int] | None = None, camera_id: str = "cam0"
) -> Camera:
    """The camera model a calibration file describes.

    `path` "equirectangular" needs `size`. `size` (width, height) of the frames the model
    is for: a model of another size is a CameraModelError. `camera_id`: which camera of a
    Kalibr camchain ("cam0"; also a "#cam1" suffix of the path)."""
    spec = str(path)
    if spec == "equirectangular" or spec.startswith("equirectangular:"):
        camera = _equirectangular(spec, size)
    else:
        if "#" in spec and not Path(spec).exists():
            spec, camera_id = spec.rsplit("#", 1)
        p = Path(spec)
        if p.is_dir():
            p = p / "camera.json"
        if not p.is_file():
            raise CameraModelError(f"calibration {spec}: no such file (supported: {SUPPORTED})")
        try:
            camera = _read(p, camera_id)
        except CameraModelError as exc:
            raise CameraModelError(f"calibration {p}: {exc}") from None
    if size is not None and (camera.width, camera.height) != tuple(size):
        raise CameraModelError(
            f"calibration {spec} is for {camera.width}x{camera.height} frames,"
            f" the camera gives {size[0]}x{size[1]}"
        )
    return camera


def mounted(camera: Camera, rpy_deg: tuple[float, float, float]) -> Camera:
    """The camera at a mount (roll, pitch, yaw degrees; docs/cameras.md, "Models")."""
    if not any(rpy_deg):
        return camera
    if isinstance(camera, MountedCamera):
        return camera.remounted(rpy_deg)
    if isinstance(camera, UnifiedCamera):
        # the spec's unified camera is Mei's with fx = fy = gamma, no distortion
        mei = MeiCamera(
            camera.xi,
            camera.gamma,
            camera.gamma,
            camera.cx,
            camera.cy,
            camera.width,
            camera.height,
        )
        limits = (math.degrees(camera.min_elevation_rad), math.degrees(camera.max_elevation_rad))
        return MountedCamera(mei, "mirror", tuple(rpy_deg), limits)
    raise CameraModelError(f"a {type(camera).__name__} cannot be remounted")


def _equirectangular(spec: str, size) -> MountedCamera:
    m = re.fullmatch(r"equirectangular(?::(\d+)x(\d+))?", spec)
    if m is None:
        raise CameraModelError(f"{spec!r}: expected 'equirectangular' or 'equirectangular:WxH'")
    if m.group(1):
        w, h = int(m.group(1)), int(m.group(2))
    elif size is not None:
        w, h = size
    else:
        raise CameraModelError("'equirectangular' needs the frame size (equirectangular:WxH)")
    if w != 2 * h:
        raise CameraModelError(f"equirectangular frames are 2:1, these are {w}x{h}")
    return MountedCamera(EquirectangularCamera(w, h), frame="forward")


def _read(p: Path, camera_id: str) -> Camera:
    if p.suffix == ".json":
        try:
            return camera_from_dict(json.loads(p.read_text()))
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise CameraModelError(f"not JSON ({exc})") from None
    head = p.read_bytes()[:4096]
    if p.suffix == ".txt" or b"polynomial coefficients" in head:
        return _ocamcalib(p.read_text(errors="replace"))
    if p.suffix == ".xml" or head.startswith(b"%YAML") or head.startswith(b"<?xml"):
        return _filestorage(p)
    if p.suffix in (".yaml", ".yml"):
        return _kalibr(p, camera_id)
    raise CameraModelError(f"unknown calibration file (supported: {SUPPORTED})")


# ------------------------------------------------------------------- OpenCV files
def _filestorage(p: Path) -> Camera:
    import cv2

    try:
        fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_READ)
    except cv2.error as exc:
        raise CameraModelError(f"OpenCV cannot parse it ({exc.msg.strip()})") from None
    if not fs.isOpened():
        raise CameraModelError("OpenCV cannot open it")
    try:
        model_type = fs.getNode("model_type").string()
        if model_type:
            return _camodocal(fs, model_type)
        has = {k for k in ("xi", "K", "camera_matrix") if not fs.getNode(k).empty()}
        if not has:
            raise CameraModelError(
                "no xi + camera_matrix (cv2.omnidir), K + D (cv2.fisheye),"
                " camera_matrix (cv2.calibrateCamera) or model_type (CamOdoCal) in it"
            )
        size = (_int(fs, "image_width"), _int(fs, "image_height"))
        if "xi" in has:
            K, D = _mat(fs, "camera_matrix", 3, 3), _mat(fs, "distortion_coefficients")
            if D.size != 4:
                raise CameraModelError(f"cv2.omnidir distortion has 4 terms, this {D.size}")
            return MountedCamera(MeiCamera(_real(fs, "xi"), *_k(K), *size, *D, skew=K[0, 1]))
        if "K" in has:
            K, D = _mat(fs, "K", 3, 3), _mat(fs, "D")
            if D.size != 4:
                raise CameraModelError(f"cv2.fisheye D has 4 terms, this {D.size}")
            fx = K[0, 0]
            return MountedCamera(
                KannalaBrandtCamera(*_k(K), *size, *D, skew=K[0, 1] / fx), frame="forward"
            )
        K, D = _mat(fs, "camera_matrix", 3, 3), _mat(fs, "distortion_coefficients")
        if D.size not in (4, 5):
            raise CameraModelError(f"radial-tangential has 4 or 5 terms, this {D.size}")
        return MountedCamera(PinholeRadtanCamera(*_k(K), *size, *D), frame="forward")
    finally:
        fs.release()


def _camodocal(fs, model_type: str) -> Camera:
    size = (_int(fs, "image_width"), _int(fs, "image_height"))

    def node(group: str, *names: str) -> list[float]:
        g = fs.getNode(group)
        if g.empty():
            raise CameraModelError(f"CamOdoCal {model_type}: no {group}")
        vals = [g.getNode(n) for n in names]
        if any(v.empty() for v in vals):
            raise CameraModelError(f"CamOdoCal {model_type}: {group} needs {', '.join(names)}")
        return [v.real() for v in vals]

    if model_type == "MEI":
        (xi,) = node("mirror_parameters", "xi")
        k1, k2, p1, p2 = node("distortion_parameters", "k1", "k2", "p1", "p2")
        g1, g2, u0, v0 = node("projection_parameters", "gamma1", "gamma2", "u0", "v0")
        return MountedCamera(MeiCamera(xi, g1, g2, u0, v0, *size, k1, k2, p1, p2))
    if model_type == "KANNALA_BRANDT":
        k2, k3, k4, k5, mu, mv, u0, v0 = node(
            "projection_parameters", "k2", "k3", "k4", "k5", "mu", "mv", "u0", "v0"
        )
        return MountedCamera(
            KannalaBrandtCamera(mu, mv, u0, v0, *size, k2, k3, k4, k5), frame="forward"
        )
    if model_type == "PINHOLE":
        k1, k2, p1, p2 = node("distortion_parameters", "k1", "k2", "p1", "p2")
        fx, fy, cx, cy = node("projection_parameters", "fx", "fy", "cx", "cy")
        return MountedCamera(
            PinholeRadtanCamera(fx, fy, cx, cy, *size, k1, k2, p1, p2), frame="forward"
        )
    raise CameraModelError(
        f"CamOdoCal model_type {model_type!r} (supported: MEI, KANNALA_BRANDT, PINHOLE)"
    )


def _mat(fs, key: str, rows: int | None = None, cols: int | None = None) -> np.ndarray:
    m = fs.getNode(key).mat()
    if m is None:
        raise CameraModelError(f"no matrix {key!r}")
    m = np.asarray(m, dtype=np.float64)
    if rows is not None and m.shape != (rows, cols):
        raise CameraModelError(f"{key} is {m.shape}, expected ({rows}, {cols})")
    if not np.isfinite(m).all():
        raise CameraModelError(f"{key} holds a non-finite number")
    return m.ravel() if rows is None else m


def _real(fs, key: str) -> float:
    n = fs.getNode(key)
    if n.isSeq():
        return float(np.asarray(n.mat()).ravel()[0])
    return float(n.real()) if n.isReal() or n.isInt() else float(np.asarray(n.mat()).ravel()[0])


def _int(fs, key: str) -> int:
    n = fs.getNode(key)
    if n.empty():
        raise CameraModelError(f"no {key} (the frame size the calibration is for)")
    return int(n.real())


def _k(K: np.ndarray) -> tuple[float, float, float, float]:
    return float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2])


# ------------------------------------------------------------------------- Kalibr
def _kalibr(p: Path, camera_id: str) -> Camera:
    import yaml

    try:
        doc = yaml.safe_load(p.read_text())
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise CameraModelError(f"not YAML ({str(exc).splitlines()[0]})") from None
    if not isinstance(doc, dict):
        raise CameraModelError(f"unknown calibration file (supported: {SUPPORTED})")
    cam = doc.get(camera_id, doc if "camera_model" in doc else None)
    if not isinstance(cam, dict):
        cams = sorted(k for k in doc if re.fullmatch(r"cam\d+", str(k)))
        if cams:
            raise CameraModelError(f"no {camera_id} in this camchain (it has {', '.join(cams)})")
        raise CameraModelError(f"unknown calibration file (supported: {SUPPORTED})")
    try:
        model = str(cam["camera_model"])
        intr = [float(v) for v in cam["intrinsics"]]
        dist = str(cam.get("distortion_model", "none"))
        coeffs = [float(v) for v in cam.get("distortion_coeffs") or []]
        w, h = (int(v) for v in cam["resolution"])
    except (KeyError, TypeError, ValueError) as exc:
        raise CameraModelError(f"Kalibr {camera_id}: missing or bad field {exc}") from None

    def need(n_intr: int, dists: tuple[str, ...], n_coeffs: tuple[int, ...]) -> None:
        if len(intr) != n_intr or dist not in dists or len(coeffs) not in n_coeffs:
            raise CameraModelError(
                f"Kalibr {model}-{dist}: {len(intr)} intrinsics, {len(coeffs)} coefficients"
            )

    if model == "omni" and dist in ("radtan", "none"):
        need(5, ("radtan", "none"), (0, 4))
        xi, fx, fy, cx, cy = intr
        return MountedCamera(MeiCamera(xi, fx, fy, cx, cy, w, h, *coeffs))
    if model == "ds" and dist == "none":
        need(6, ("none",), (0,))
        return MountedCamera(DoubleSphereCamera(*intr, w, h), frame="forward")
    if model == "eucm" and dist == "none":
        need(6, ("none",), (0,))
        return MountedCamera(EucmCamera(*intr, w, h), frame="forward")
    if model == "pinhole" and dist == "equidistant":
        need(4, ("equidistant",), (4,))
        return MountedCamera(KannalaBrandtCamera(*intr, w, h, *coeffs), frame="forward")
    if model == "pinhole" and dist in ("radtan", "none"):
        need(4, ("radtan", "none"), (0, 4))
        return MountedCamera(PinholeRadtanCamera(*intr, w, h, *coeffs), frame="forward")
    raise CameraModelError(
        f"Kalibr camera_model {model!r} with distortion_model {dist!r} (supported: omni-radtan,"
        " omni-none, ds-none, eucm-none, pinhole-equidistant, pinhole-radtan, pinhole-none)"
    )


# ---------------------------------------------------------------------- OCamCalib
def _ocamcalib(text: str) -> Camera:
    rows = []
    for line in text.splitlines():
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        try:
            rows.append([float(v) for v in line.split()])
        except ValueError:
            raise CameraModelError(f"OCamCalib: {line[:40]!r} is not a row of numbers") from None
    if len(rows) < 5:
        raise CameraModelError(
            "OCamCalib calib_results.txt has 5 rows (ss, invpol, centre, affine, size),"
            f" this {len(rows)}"
        )
    ss, inv, centre, affine, size = rows[:5]

    def counted(row: list[float], what: str) -> tuple[float, ...]:
        n = int(row[0]) if row and row[0] == int(row[0]) else -1
        if n < 1 or len(row) != n + 1:
            raise CameraModelError(f"OCamCalib {what}: the count {row[:1]} and the terms differ")
        return tuple(row[1:])

    if len(centre) != 2 or len(affine) != 3 or len(size) != 2:
        raise CameraModelError("OCamCalib: centre is 2 numbers, affine 3, size 2")
    return MountedCamera(
        OcamCamera(
            ss=counted(ss, "ss"),
            invpol=counted(inv, "invpol"),
            xc=centre[0],
            yc=centre[1],
            c=affine[0],
            d=affine[1],
            e=affine[2],
            width=int(size[1]),
            height=int(size[0]),
        ),
        frame="forward",
    )


# ------------------------------------------------------------------------ writing
def write_opencv(path: str | Path, model, extra: dict | None = None) -> None:
    """A Mei model as cv2.omnidir writes it (camera_matrix, distortion_coefficients, xi),
    a Kannala-Brandt model as cv2.fisheye's (K, D); OpenCV FileStorage YAML or XML."""
    import cv2

    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    try:
        fs.write("image_width", int(model.width))
        fs.write("image_height", int(model.height))
        if isinstance(model, MeiCamera):
            K = np.array([[model.fx, model.skew, model.cx], [0, model.fy, model.cy], [0, 0, 1]])
            fs.write("camera_matrix", K)
            fs.write(
                "distortion_coefficients", np.array([[model.k1, model.k2, model.p1, model.p2]])
            )
            fs.write("xi", float(model.xi))
        elif isinstance(model, KannalaBrandtCamera):
            K = np.array(
                [[model.fx, model.skew * model.fx, model.cx], [0, model.fy, model.cy], [0, 0, 1]]
            )
            fs.write("K", K)
            fs.write("D", np.array([[model.k1], [model.k2], [model.k3], [model.k4]]))
        else:
            raise CameraModelError(f"OpenCV has no file for a {type(model).__name__}")
        for k, v in (extra or {}).items():
            fs.write(k, v)
    finally:
        fs.release()


def _kalibr_fields(m) -> tuple[str, list[float], str, list[float]]:
    """camera_model, intrinsics, distortion_model, distortion_coeffs of a model."""
    if isinstance(m, MeiCamera):
        return "omni", [m.xi, m.fx, m.fy, m.cx, m.cy], "radtan", [m.k1, m.k2, m.p1, m.p2]
    if isinstance(m, DoubleSphereCamera):
        return "ds", [m.xi, m.alpha, m.fx, m.fy, m.cx, m.cy], "none", []
    if isinstance(m, EucmCamera):
        return "eucm", [m.alpha, m.beta, m.fx, m.fy, m.cx, m.cy], "none", []
    if isinstance(m, KannalaBrandtCamera):
        return "pinhole", [m.fx, m.fy, m.cx, m.cy], "equidistant", [m.k1, m.k2, m.k3, m.k4]
    if isinstance(m, PinholeRadtanCamera):
        return "pinhole", [m.fx, m.fy, m.cx, m.cy], "radtan", [m.k1, m.k2, m.p1, m.p2]
    raise CameraModelError(f"Kalibr has no model for a {type(m).__name__}")


def write_kalibr(path: str | Path, model) -> None:
    """A model as cam0 of a Kalibr camchain YAML."""
    import yaml

    kind, intrinsics, dist, coeffs = _kalibr_fields(model)
    cam = {
        "camera_model": kind,
        "intrinsics": [float(v) for v in intrinsics],
        "distortion_model": dist,
        "distortion_coeffs": [float(v) for v in coeffs],
        "resolution": [int(model.width), int(model.height)],
    }
    Path(path).write_text(yaml.safe_dump({"cam0": cam}, sort_keys=False))


def write_ocamcalib(path: str | Path, model: OcamCamera) -> None:
    """An OCamCalib model as its calib_results.txt."""

    def row(vals) -> str:
        return " ".join(f"{v:.6e}" for v in vals)

    text = (
        "#polynomial coefficients for the DIRECT mapping function (ocam_model.ss in MATLAB)."
        " These are used by cam2world\n\n"
        f"{len(model.ss)} {row(model.ss)}\n\n"
        "#polynomial coefficients for the inverse mapping function (ocam_model.invpol in"
        " MATLAB). These are used by world2cam\n\n"
        f"{len(model.invpol)} {' '.join(f'{v:.6f}' for v in model.invpol)}\n\n"
        '#center: "row" and "column", starting from 0 (C convention)\n\n'
        f"{model.xc:.6f} {model.yc:.6f}\n\n"
        '#affine parameters "c", "d", "e"\n\n'
        f"{model.c:.6f} {model.d:.6f} {model.e:.6f}\n\n"
        '#image size: "height" and "width"\n\n'
        f"{model.height} {model.width}\n\n"
    )
    Path(path).write_text(text)
