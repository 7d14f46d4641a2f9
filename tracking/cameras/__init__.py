"""Camera models (pixel <-> ray), their mounts on the vehicle, and the files that
describe them: `load_camera(path)`."""

from tracking.cameras.files import load_camera, mounted
from tracking.cameras.models import (
    CAMERA_JSON_MODELS,
    Camera,
    PinholeCamera,
    UnifiedCamera,
    camera_from_dict,
    pixel_ray_grid,
)
from tracking.cameras.mounted import MountedCamera

__all__ = [
    "CAMERA_JSON_MODELS",
    "Camera",
    "MountedCamera",
    "PinholeCamera",
    "UnifiedCamera",
    "camera_from_dict",
    "load_camera",
    "mounted",
    "pixel_ray_grid",
]
