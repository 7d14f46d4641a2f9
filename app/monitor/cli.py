"""python -m app.monitor: the monitor room (a fixed camera watching an arm).

    python -m app.monitor [--arm NAME] [--port 8082] [--seed N] [--excursions N]
                          [--camera SPEC --install FILE] [--stop-vehicle URL]

By default the watched arm is the simulated one of drivers/sim/arm.py, following a
random smooth trajectory that leaves the safe envelope `--excursions` times in
`--duration` seconds. With --camera, a real camera watches a real arm: SPEC is a V4L2
device (/dev/video0 or 0), a stream URL, a video file or an image sequence
(frames/%04d.png), and FILE the installation (tracking/arm_install.py: the camera's
intrinsics and distortion, and where the chessboard lies on the table; the board must be
in view at start-up). A fault then stops the vehicle of --stop-vehicle, when given.
"""

from __future__ import annotations

import argparse
import sys


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m app.monitor", description=__doc__.split("\n")[0])
    ap.add_argument("--arm", default="three_joint", help="static/arms/NAME.json or a path")
    ap.add_argument("--port", type=int, default=8082)
    ap.add_argument("--seed", type=int, default=0, help="the simulated trajectory and scene")
    ap.add_argument("--duration", type=float, default=300.0, help="trajectory length, s")
    ap.add_argument("--excursions", type=int, default=3, help="exits from the envelope")
    ap.add_argument(
        "--rate",
        type=float,
        default=None,
        help="frames per second watched (default: 15, or a video file's own rate)",
    )
    ap.add_argument("--camera", default=None, metavar="SPEC", help="a real camera (see above)")
    ap.add_argument(
        "--install", default=None, metavar="FILE", help="the real camera's installation file"
    )
    ap.add_argument(
        "--stop-vehicle",
        default=None,
        metavar="URL",
        help="a vehicle (drivers URL, e.g. can://socketcan/can0?profile=agilex) stopped on a fault",
    )
    return ap


def main(argv: list[str] | None = None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    if (args.camera is None) != (args.install is None):
        ap.error("--camera and --install go together")
    if args.rate is not None and not args.rate > 0:
        ap.error("--rate must be positive")
    from app.cli import serve_room
    from app.monitor.room import MonitorRoom
    from tracking.arm.model import load_arm_model
    from tracking.errors import ArmModelError, CalibrationError, InstallationError, OmniteleopError

    vehicle = source = None
    try:
        model = load_arm_model(args.arm)
        watch = None
        if args.camera is not None:
            from app.monitor.watch import CameraWatch
            from drivers.cameras.opener import open_camera
            from tracking.arm.install import load_installation

            install = load_installation(args.install)
            # the installation calibrates this camera itself (a board in view)
            source = open_camera(args.camera, need_model=False)
            watch = CameraWatch(source, install)
            if args.rate is None and not source.live:
                args.rate = source.fps
        if args.stop_vehicle:
            from drivers import open_vehicle

            vehicle = open_vehicle(args.stop_vehicle)
        room = MonitorRoom(
            model,
            seed=args.seed,
            duration_s=args.duration,
            excursions=args.excursions,
            port=args.port,
            rate_hz=args.rate or 15.0,
            stop_vehicle=vehicle,
            watch=watch,
        )
    except (ArmModelError, CalibrationError, InstallationError, OmniteleopError) as exc:
        print(f"omniteleop monitor: error: {exc}", file=sys.stderr)
        for held in (vehicle, source):
            if held is not None:
                held.close()
        return 2
    try:
        serve_room(room, f"omniteleop monitor room: {model.name}")
    finally:
        if vehicle is not None:
            vehicle.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
