"""Scenarios: a world, a start pose, a camera, and an optional script, from static/scenarios."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from drivers.base import VelocityCommand
from drivers.resources import STATIC_DIR
from drivers.sim.world import World, WorldError, load_world, world_from_dict
from tracking.cameras import Camera, UnifiedCamera, camera_from_dict
from tracking.frames import Pose

SCENARIO_DIR = STATIC_DIR / "scenarios"
BODIES = ("skid-steer", "quadrotor")


@dataclass(frozen=True)
class ScriptStep:
    until_s: float
    command: VelocityCommand


@dataclass(frozen=True, eq=False)
class Scenario:
    name: str
    world: World
    camera: Camera
    start_xy_m: tuple[float, float]
    start_yaw_rad: float
    rate_hz: float
    duration_s: float
    target: str | None
    script: tuple[ScriptStep, ...]
    gain_keys: np.ndarray  # (K, 2): t_s, gain
    noise_std: float
    blooming: bool
    camera_height_m: float
    camera_mount: Pose = Pose()  # camera in the vehicle frame; identity for the omnicam
    init_box_margin_px: float = 0.0  # recorded designations: box around the target + this
    # the recorder's body: "skid-steer" on the ground, or "quadrotor" flying from the start
    # at flight_altitude_m above the ground, accelerating at most max_accel_m_s2 (its bank
    # is atan(acceleration / g): 1.7 m/s^2 banks 10 degrees)
    body: str = "skid-steer"
    flight_altitude_m: float = 1.5
    max_accel_m_s2: float | None = None
    # a cheaper camera: exposure (s; the turn during it blurs), response gamma, JPEG quality
    exposure_s: float = 0.0
    gamma: float = 1.0
    jpeg_quality: int = 0

    def scripted_command(self, t_s: float) -> VelocityCommand | None:
        for step in self.script:
            if t_s < step.until_s:
                return step.command
        return VelocityCommand() if self.script else None

    def gain(self, t_s: float) -> float:
        if len(self.gain_keys) == 0:
            return 1.0
        return float(np.interp(t_s, self.gain_keys[:, 0], self.gain_keys[:, 1]))


def _mount(d: dict | None) -> Pose:
    """Camera mount {x_m, y_m, z_m, roll_deg, pitch_deg, yaw_deg} in the vehicle frame."""
    if not d:
        return Pose()
    return Pose(
        float(d.get("x_m", 0.0)),
        float(d.get("y_m", 0.0)),
        float(d.get("z_m", 0.0)),
        math.radians(float(d.get("roll_deg", 0.0))),
        math.radians(float(d.get("pitch_deg", 0.0))),
        math.radians(float(d.get("yaw_deg", 0.0))),
    )


def scenario_names() -> list[str]:
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.json"))


def _merge(base: dict, patch: dict) -> dict:
    out = dict(base)
    for k, v in patch.items():
        out[k] = out.get(k, []) + v if isinstance(v, list) else v
    return out


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load a scenario by name (static/scenarios/NAME.json) or path; WorldError if bad."""
    p = Path(name_or_path)
    if not p.exists():
        p = SCENARIO_DIR / (
            str(name_or_path) + ("" if str(name_or_path).endswith(".json") else ".json")
        )
    try:
        data = json.loads(p.read_text())
    except FileNotFoundError as exc:
        raise WorldError(
            f"scenario not found: {name_or_path} (known: {', '.join(scenario_names())})"
        ) from exc
    except (OSError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise WorldError(f"scenario {p} is not valid JSON: {exc}") from exc
    if not isinstance(data, dict):
        raise WorldError(f"scenario {p} must hold a JSON object")
    try:
        world_path = Path(data.get("world", "street.json"))
        if not world_path.is_absolute():
            world_path = STATIC_DIR / "worlds" / world_path
        patch = data.get("world_patch")
        if patch:
            try:
                base = json.loads(world_path.read_text())
            except (OSError, json.JSONDecodeError) as exc:
                raise WorldError(f"scenario {p}: world {world_path} unreadable: {exc}") from exc
            world = world_from_dict(
                _merge(base, patch), f"{p} (world {world_path.name} + patch)", world_path.stem
            )
        else:
            world = load_world(world_path)
        camera = camera_from_dict(data["camera"]) if "camera" in data else UnifiedCamera()
        start = data.get("start", {})
        script = []
        for s in data.get("script", []):
            script.append(
                ScriptStep(
                    float(s["until_s"]),
                    VelocityCommand(
                        float(s.get("forward_m_s", 0.0)),
                        float(s.get("lateral_m_s", 0.0)),
                        float(s.get("vertical_m_s", 0.0)),
                        math.radians(float(s.get("yaw_rate_deg_s", 0.0))),
                    ),
                )
            )
        gains = np.array(data.get("lighting", []), dtype=np.float64).reshape(-1, 2)
        rate = float(data.get("rate_hz", 15.0))
        duration = float(data.get("duration_s", 20.0))
        if not (0 < rate <= 1000 and 0 < duration < 1e6):
            raise WorldError(f"scenario {p}: rate_hz and duration_s must be positive")
        vehicle = data.get("vehicle", {})
        body = str(vehicle.get("body", "skid-steer"))
        if body not in BODIES:
            raise WorldError(f"scenario {p}: vehicle body must be one of {BODIES}, got {body!r}")
        altitude = float(vehicle.get("altitude_m", 1.5))
        accel = vehicle.get("max_accel_m_s2")
        if not 0.3 <= altitude <= 50 or (accel is not None and not 0 < float(accel) <= 20):
            raise WorldError(
                f"scenario {p}: vehicle altitude_m must be in [0.3, 50] m and "
                "max_accel_m_s2 in (0, 20]"
            )
        exposure, gamma = float(data.get("exposure_s", 0.0)), float(data.get("gamma", 1.0))
        jpeg = int(data.get("jpeg_quality", 0))
        if not (0 <= exposure <= 0.5 and 0.2 <= gamma <= 5 and 0 <= jpeg <= 100):
            raise WorldError(
                f"scenario {p}: exposure_s must be in [0, 0.5] s, gamma in [0.2, 5] and "
                "jpeg_quality in [0, 100]"
            )
        return Scenario(
            name=str(data.get("name", p.stem)),
            world=world,
            camera=camera,
            start_xy_m=(float(start.get("x_m", 0.0)), float(start.get("y_m", 0.0))),
            start_yaw_rad=math.radians(float(start.get("yaw_deg", 0.0))),
            rate_hz=rate,
            duration_s=duration,
            target=data.get("target"),
            script=tuple(script),
            gain_keys=gains,
            noise_std=float(data.get("noise_std", 2.0)),
            blooming=bool(data.get("blooming", True)),
            camera_height_m=float(data.get("camera_height_m", 0.6)),
            camera_mount=_mount(data.get("camera_mount")),
            init_box_margin_px=float(data.get("init_box_margin_px", 0.0)),
            body=body,
            flight_altitude_m=altitude,
            max_accel_m_s2=None if accel is None else float(accel),
            exposure_s=exposure,
            gamma=gamma,
            jpeg_quality=jpeg,
        )
    except WorldError:
        raise
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise WorldError(f"scenario {p}: missing or bad field: {exc}") from exc
