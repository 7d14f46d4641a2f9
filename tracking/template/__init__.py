"""The template tracker (the paper's visual-servoing tracker) and its siblings: the wide
search (wide_search.py), the drift correction of the designated box (drift.py),
blooming suppression (blooming.py), occluders' bands (occluder.py), the image's noise
(noise.py) and the warp geometry they share (warp.py)."""

from tracking.template.tracker import (
    LOST,
    RECOVERING,
    TRACKING,
    WIDE_SEARCH,
    SizeEvent,
    TemplateTracker,
    TrackerGroup,
    TrackerParams,
    TrackState,
)

__all__ = [
    "LOST",
    "RECOVERING",
    "TRACKING",
    "WIDE_SEARCH",
    "SizeEvent",
    "TemplateTracker",
    "TrackerGroup",
    "TrackerParams",
    "TrackState",
]
