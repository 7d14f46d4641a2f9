"""Operator modes: each turns (intent, telemetry, track state) into a VelocityCommand."""

from __future__ import annotations

import math
from dataclasses import dataclass

from drivers.base import VelocityCommand
from tracking.views import VirtualView

MAX_VIEW_ALTITUDE_RAD = math.radians(60.0)  # tracker views look no steeper than this


@dataclass(frozen=True)
class ModeOutput:
    """One step of a mode: the command, what to tell the operator, whether it ended."""

    command: VelocityCommand
    status: str
    done: bool


def view_towards(azimuth_rad: float, elevation_rad: float) -> VirtualView:
    """The tracker's virtual view centred on a direction (vehicle frame, rad), its
    altitude kept within MAX_VIEW_ALTITUDE_RAD."""
    alt = max(-MAX_VIEW_ALTITUDE_RAD, min(MAX_VIEW_ALTITUDE_RAD, float(elevation_rad)))
    return VirtualView(float(azimuth_rad), alt)
