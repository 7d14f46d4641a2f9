"""The one interface every driving mode follows.

A mode is a small stateful object the session owns. Each cycle the session hands it the
frame and the telemetry in the map frame (`observe`), and, while a drive is on, asks it
for a command (`command`). It takes the operator's intents that belong to it (`apply`:
a designation, a click on the ground, a goal), is emptied by `clear`, and describes
itself for the snapshot with `view`: a frozen value the UI may read from any thread or
process, never the mode's live state.

A new mode is one file with a class following `Mode` and one line in app/modes/__init__.py.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar, Protocol

from drivers.base import Telemetry, VelocityCommand
from drivers.cameras import Frame
from tracking.cameras import Camera
from tracking.errors import OmniteleopError
from tracking.frames import Pose
from tracking.views import ViewBank, VirtualView

if TYPE_CHECKING:
    from app.session.localiser import Localiser

MAX_VIEW_ALTITUDE_RAD = math.radians(60.0)  # tracker views look no steeper than this


@dataclass(frozen=True)
class ModeOutput:
    """One step of a mode: the command, what to tell the operator, whether it ended."""

    command: VelocityCommand
    status: str
    done: bool


@dataclass(frozen=True, eq=False)
class Cycle:
    """What a mode sees of one cycle: the frame (None for modes run without a camera), the
    telemetry with its pose in the map frame (odometry corrected by the localiser), the
    operator's speed limit (m/s) and the command sent last cycle."""

    frame: Frame | None
    telemetry: Telemetry
    speed_limit_m_s: float
    previous_command: VelocityCommand = VelocityCommand()  # the last one sent


@dataclass(frozen=True, eq=False)
class IntentContext:
    """What a mode may use to act on an intent: the frame in hand, the map pose and the
    frame of a past stamp (a click is back-projected from where the vehicle was when its
    frame was taken; None when that is too old), and the map pose of an odometry pose."""

    frame: Frame
    seen_at: Callable[[float], tuple[Pose, Frame] | None]
    in_map: Callable[[Pose], Pose]


class IntentRefused(OmniteleopError):
    """A mode will not act on this intent; the message says why (told to the operator).
    `ends_drive`: the drive in hand must not go on either (a failed designation)."""

    def __init__(self, message: str, ends_drive: bool = False) -> None:
        super().__init__(message)
        self.ends_drive = ends_drive


@dataclass(frozen=True)
class Applied:
    """A mode acted on an intent: what to tell the operator, and whether a drive starts."""

    notice: str
    drive: bool = True


@dataclass(frozen=True, eq=False)
class ModeServices:
    """What the session gives every mode it builds: the camera model, whether the
    vehicle flies, the camera's height over the ground (m; ground vehicles), the
    localiser (the map frame), the view bank, and parameters by mode name (and
    "tracker" for the servo's template tracker); a mode takes its own or its defaults."""

    camera: Camera
    air: bool
    camera_height_m: float
    localiser: Localiser
    bank: ViewBank
    params: Mapping[str, Any] = field(default_factory=dict)


class Mode(Protocol):
    """A driving mode (servo, waypoints, map): see the module's docstring."""

    name: ClassVar[str]
    intents: ClassVar[tuple[type, ...]]  # the intent types this mode takes

    @classmethod
    def build(cls, services: ModeServices) -> Mode:
        """The mode, made from what the session gives."""
        ...

    def apply(self, intent: Any, ctx: IntentContext) -> Applied:
        """Act on one of `intents`; IntentRefused (with the reason) when it cannot."""
        ...

    def observe(self, cycle: Cycle) -> None:
        """Every cycle, driving or not: keep what it follows up to date."""
        ...

    def command(self, cycle: Cycle) -> ModeOutput:
        """While driving: this cycle's command."""
        ...

    def clear(self) -> None:
        """Forget the drive in hand (a cancel, a mode change, a new operator)."""
        ...

    def view(self, pose: Pose) -> Any:
        """A frozen description of the mode's state for the snapshot (`pose`: the
        vehicle's map pose now)."""
        ...


def view_towards(azimuth_rad: float, elevation_rad: float) -> VirtualView:
    """The tracker's virtual view centred on a direction (vehicle frame, rad), its
    altitude kept within MAX_VIEW_ALTITUDE_RAD."""
    alt = max(-MAX_VIEW_ALTITUDE_RAD, min(MAX_VIEW_ALTITUDE_RAD, float(elevation_rad)))
    return VirtualView(float(azimuth_rad), alt)
