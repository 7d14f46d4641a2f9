"""Driving modes: each follows app/modes/base.py's Mode (intents it takes, observe,
command, clear, a frozen view) and is registered here by name. The session builds one
of each (app/session/session.py, `build_modes`); the operator switches between them."""

from app.modes.base import (
    Applied,
    Cycle,
    IntentContext,
    IntentRefused,
    Mode,
    ModeOutput,
    ModeServices,
    view_towards,
)
from app.modes.map_nav import MapMode, MapParams, MapView
from app.modes.servo import ServoMode, ServoParams, ServoView
from app.modes.waypoints import WaypointMode, WaypointParams, WaypointsView

# name -> class, in the order the operator's menu lists them
MODES: dict[str, type] = {
    ServoMode.name: ServoMode,
    WaypointMode.name: WaypointMode,
    MapMode.name: MapMode,
}

__all__ = [
    "MODES",
    "Applied",
    "Cycle",
    "IntentContext",
    "IntentRefused",
    "MapMode",
    "MapParams",
    "MapView",
    "Mode",
    "ModeOutput",
    "ModeServices",
    "ServoMode",
    "ServoParams",
    "ServoView",
    "WaypointMode",
    "WaypointParams",
    "WaypointsView",
    "view_towards",
]
