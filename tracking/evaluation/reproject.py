"""A sequence seen through another camera: every frame resampled into a new camera model
(the same rays, the same truth), written as a sequence folder of format v1.1. How the
tracker's scores on a mirror camera with distortion or a 360-degree equirectangular
camera are measured against the very scenes it tracks on the ideal paraboloid."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np

from tracking.cameras import Camera
from tracking.evaluation.sequence import load_sequence
from tracking.views import lookup_maps

# a colour camera's channels: distinct gains, so grey is not any one channel
COLOUR_GAINS_BGR = (0.80, 1.00, 1.15)


def reproject_sequence(
    src: str | Path, dst: str | Path, camera: Camera, colour: bool = False
) -> Path:
    """Write `src` as seen by `camera` to the folder `dst`: rays the source camera did not
    image are black. `colour`: BGR frames (the grey tinted by COLOUR_GAINS_BGR)."""
    seq = load_sequence(src)
    out = Path(dst)
    (out / "frames").mkdir(parents=True, exist_ok=True)
    v, u = np.mgrid[0 : camera.height, 0 : camera.width].astype(np.float64)
    rays = camera.lift(np.stack([u, v], axis=-1))
    ok = camera.imaged(np.nan_to_num(rays)) & np.isfinite(rays).all(axis=-1)
    map_x, map_y = lookup_maps(seq.camera, np.where(ok[..., None], rays, [0.0, 0.0, 1.0]))
    map_x[~ok] = -1e4
    gains = np.array(COLOUR_GAINS_BGR, np.float32)
    for i in range(len(seq.frame_paths)):
        img = cv2.remap(seq.image(i), map_x, map_y, cv2.INTER_LINEAR, borderValue=0)
        if colour:
            img = np.clip(img[..., None].astype(np.float32) * gains, 0, 255).astype(np.uint8)
        cv2.imwrite(str(out / "frames" / f"{i:06d}.png"), img)
    (out / "camera.json").write_text(json.dumps(camera.to_dict(), indent=1))
    for name in ("init.json", "groundtruth.csv", "poses.csv"):
        if (seq.path / name).exists():
            shutil.copy(seq.path / name, out / name)
    return out
