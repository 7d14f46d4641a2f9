"""python -m drivers.sim.arm_record [--arm FILE] [--seed N] [--scenario NAME] OUT

Records the simulated watched arm (drivers/sim/arm.py) in the shared sequence format
(shared/specs/arm-sequence.md) with exact ground truth: the arm parked off the board in
frame 0 (the board fully visible, as the format requires), then easing into a random
smooth trajectory inside the envelope.

Scenarios spoil the picture in ways the plain simulator does not, in two splits: TUNE
(what the tracker may be tuned on) and HELD_OUT (never tuned on; reported beside it).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from drivers.sim.arm import (
    BOARD,
    ArmScene,
    SimulatedArm,
    look_at_camera,
    random_trajectory,
    render_arm,
)
from tracking.arm.model import ArmModel, load_arm_model
from tracking.arm.sequence import ArmSequenceWriter
from tracking.cameras.optical import undistort_radtan
from tracking.errors import ArmModelError, ConfigError

BLEND_S = 1.5  # at least, from the park pose into the trajectory
BLEND_SPEED_RAD_S = 0.8  # the blend's peak joint speed at most (the machine's own limit)


@dataclass(frozen=True)
class ArmScenario:
    """How a recording differs from the plain simulator."""

    clutter: int = 40
    focal_px: float = 560.0
    distortion: tuple[float, ...] = ()  # k1 k2 p1 p2 k3: the lens (the install knows it)
    moving_light: bool = False  # the lamp swings round: shading changes frame to frame
    shadow: bool = False  # a soft shadow band drifting across the table and the arm
    motion_blur: bool = False  # the shutter open over the frame: sub-frames averaged
    jpeg_quality: int | None = None  # frames stored as JPEG at this quality, then PNG
    occluder: bool = False  # a person's forearm reaching across for a second
    blur_sigma_px: float = 1.2
    noise_std: float = 5.0
    speed_scale: float = 1.0
    eye_m: tuple[float, float, float] = (1.25, -0.95, 0.75)
    arm: str | None = None  # another arm than --arm's (a shipped name)


TUNE = {
    "plain": ArmScenario(),
    "clutter": ArmScenario(clutter=160),
    "moving_light": ArmScenario(moving_light=True),
    "jpeg_noise": ArmScenario(jpeg_quality=60, noise_std=8.0),
}
HELD_OUT = {
    "wide_distorted_lens": ArmScenario(focal_px=380.0, distortion=(-0.28, 0.09, 0.0, 0.0, 0.0)),
    "shadow_clutter": ArmScenario(shadow=True, clutter=120),
    "fast_motion_blur": ArmScenario(motion_blur=True, speed_scale=1.8),
    "occluded": ArmScenario(occluder=True),
    "other_view": ArmScenario(eye_m=(0.95, 1.15, 0.85), focal_px=640.0),
    "long_reach": ArmScenario(arm="long_reach", eye_m=(1.45, -1.1, 0.9)),
}
SCENARIOS = {**TUNE, **HELD_OUT}


def record_arm(
    out: str | Path,
    arm: str | Path = "three_joint",
    seed: int = 0,
    frames: int = 300,
    fps: float = 30.0,
    scenario: str = "plain",
) -> Path:
    """Write one recording to `out`; its folder."""
    if scenario not in SCENARIOS:
        raise ConfigError(f"arm scenario {scenario!r}: one of {', '.join(SCENARIOS)}")
    sc = SCENARIOS[scenario]
    arm = sc.arm or arm
    model = load_arm_model(arm)
    arm_path = Path(arm) if Path(arm).exists() else None
    arm_json = json.loads(arm_path.read_text()) if arm_path else _shipped(arm)
    rng = np.random.default_rng(seed)
    camera = look_at_camera(list(sc.eye_m), [0.15, -0.05, 0.25], sc.focal_px)
    scene = ArmScene(
        camera, blur_sigma_px=sc.blur_sigma_px, noise_std=sc.noise_std, clutter=sc.clutter,
        seed=seed,
    )  # fmt: skip
    duration = frames / fps
    traj = random_trajectory(model, rng, duration + 1.0, speed_scale=sc.speed_scale)
    machine = SimulatedArm(model, traj)
    install = {
        "camera": {
            "width": camera.width,
            "height": camera.height,
            "K": camera.K.tolist(),
            "distortion": list(sc.distortion) or [0.0, 0.0, 0.0, 0.0, 0.0],
        },
        "board": {
            "inner": list(BOARD.inner),
            "square_m": BOARD.square_m,
            "origin_m": BOARD.origin_m.tolist(),
            "row_dir": BOARD.row_dir.tolist(),
            "column_dir": BOARD.column_dir.tolist(),
        },
    }
    writer = ArmSequenceWriter(out, arm_json, install)
    distort = _distortion_maps(camera, sc.distortion) if sc.distortion else None
    base_light = scene.light.copy()
    try:
        for i in range(frames):
            t = i / fps
            q = _joints(model, machine, t)
            if sc.moving_light:
                a = 0.9 * math.sin(2 * math.pi * t / 6.0)
                c, s = math.cos(a), math.sin(a)
                scene.light = np.array(
                    [c * base_light[0] - s * base_light[1], s * base_light[0] + c * base_light[1],
                     base_light[2] * (0.7 + 0.3 * math.cos(2 * math.pi * t / 4.0))]
                )  # fmt: skip
            if sc.motion_blur:
                subs = [render_arm(model, scene, _joints(model, machine, t + d / fps), rng)
                        for d in (-0.4, -0.2, 0.0, 0.2, 0.4)]  # fmt: skip
                img = np.mean(np.array(subs, np.float32), axis=0)
            else:
                img = render_arm(model, scene, q, rng).astype(np.float32)
            if sc.shadow:
                img = _shadow(img, t)
            if sc.occluder and 3.0 <= t <= 4.5:
                img = _forearm(img, (t - 3.0) / 1.5)
            img = np.clip(img, 0, 255).astype(np.uint8)
            if distort is not None:
                img = cv2.remap(img, *distort, cv2.INTER_LINEAR, borderValue=60)
            if sc.jpeg_quality is not None:
                ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, sc.jpeg_quality])
                img = cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE)
            writer.add(img, t, q)
        writer.hand_start(0, _joints(model, machine, 0.0))
    finally:
        writer.close()
    return Path(out)


def _shipped(name) -> dict:
    from tracking.arm.model import ARM_DIR

    return json.loads((ARM_DIR / f"{name}.json").read_text())


def _joints(model: ArmModel, machine: SimulatedArm, t: float) -> np.ndarray:
    """The parked arm easing into its trajectory over BLEND_S (the board clear at 0)."""
    q = machine.joints_at(t + 1.0)  # the trajectory a second in: not at its own start
    far = float(np.abs(machine.joints_at(1.0 + BLEND_S) - model.park_rad).max())
    # a cosine ease peaks at pi/2 x its mean speed: long enough to stay under the limit
    blend = max(BLEND_S, 0.5 * math.pi * far / BLEND_SPEED_RAD_S)
    x = min(1.0, max(0.0, t / blend))
    s = 0.5 - 0.5 * math.cos(math.pi * x)
    return model.park_rad + s * (q - model.park_rad)


def _distortion_maps(camera, dist) -> tuple[np.ndarray, np.ndarray]:
    """remap maps that turn the ideal pinhole image into the distorted lens's image:
    each distorted pixel samples where its undistorted point lies."""
    h, w = camera.height, camera.width
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    K = camera.K
    xd, yd = (u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1]
    # Newton's inverse to 1e-9 (cv2.undistortPoints' five fixed-point steps are not
    # enough for a wide lens: the image would not be the lens the install describes)
    x, y = undistort_radtan(xd, yd, *(list(dist) + [0.0] * (5 - len(dist)))[:5])
    mx = np.nan_to_num(x * K[0, 0] + K[0, 2], nan=-1e4).astype(np.float32)
    my = np.nan_to_num(y * K[1, 1] + K[1, 2], nan=-1e4).astype(np.float32)
    return mx, my


def _shadow(img: np.ndarray, t: float) -> np.ndarray:
    """A soft diagonal shadow band (a person standing in the lamp's light) drifting."""
    h, w = img.shape
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    centre = (0.2 + 0.6 * (0.5 + 0.5 * math.sin(2 * math.pi * t / 7.0))) * (w + h)
    d = (xx + 0.6 * yy - centre) / 60.0
    return img * (1.0 - 0.45 * np.exp(-(d**2)))


def _forearm(img: np.ndarray, x: float) -> np.ndarray:
    """A person's forearm reaching in from the right and back out (x in [0, 1])."""
    h, w = img.shape
    reach = math.sin(math.pi * x)  # in, then out
    tip = (int(w - reach * 0.7 * w), int(0.38 * h))
    out = img.copy()
    cv2.line(out, (w + 40, int(0.55 * h)), tip, 95.0, 56, cv2.LINE_AA)
    cv2.circle(out, tip, 34, 110.0, -1, cv2.LINE_AA)
    return cv2.GaussianBlur(out, (0, 0), 1.0)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m drivers.sim.arm_record", description=__doc__)
    ap.add_argument("out", help="the sequence folder to write")
    ap.add_argument("--arm", default="three_joint", help="an arm model file (or a shipped name)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--scenario", default="plain", help=f"one of {', '.join(SCENARIOS)}")
    a = ap.parse_args(argv)
    try:
        record_arm(a.out, a.arm, a.seed, a.frames, a.fps, a.scenario)
    except (ConfigError, ArmModelError) as exc:
        print(f"arm_record: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
