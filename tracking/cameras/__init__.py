"""Camera models (pixel <-> ray in the vehicle frame) and the files that describe them."""

from tracking.cameras.models import (
    Camera,
    PinholeCamera,
    UnifiedCamera,
    camera_from_dict,
    pixel_ray_grid,
)

__all__ = ["Camera", "PinholeCamera", "UnifiedCamera", "camera_from_dict", "pixel_ray_grid"]
