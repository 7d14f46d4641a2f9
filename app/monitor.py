"""python -m app.monitor: the monitor room (a fixed camera watching an arm).

    python -m app.monitor [--arm NAME] [--port 8082] [--seed N] [--excursions N]
                          [--stop-vehicle URL]

The watched arm is the simulated one of drivers/sim/arm.py, following a random smooth
trajectory that leaves the safe envelope `--excursions` times in `--duration` seconds.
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
    ap.add_argument("--rate", type=float, default=15.0, help="camera frames per second")
    ap.add_argument(
        "--stop-vehicle",
        default=None,
        metavar="URL",
        help="a vehicle (drivers URL, e.g. can://socketcan/can0?profile=agilex) stopped on a fault",
    )
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from app.cli import serve_room
    from app.monitor_ui import MonitorRoom
    from drivers.errors import OmniteleopError
    from tracking.arm_model import ArmModelError, CalibrationError, load_arm_model

    vehicle = None
    try:
        model = load_arm_model(args.arm)
        if args.stop_vehicle:
            from drivers import open_vehicle

            vehicle = open_vehicle(args.stop_vehicle)
        room = MonitorRoom(
            model,
            seed=args.seed,
            duration_s=args.duration,
            excursions=args.excursions,
            port=args.port,
            rate_hz=args.rate,
            stop_vehicle=vehicle,
        )
    except (ArmModelError, CalibrationError, OmniteleopError) as exc:
        print(f"omniteleop monitor: error: {exc}", file=sys.stderr)
        if vehicle is not None:
            vehicle.close()
        return 2
    try:
        serve_room(room, f"omniteleop monitor room: {model.name}")
    finally:
        if vehicle is not None:
            vehicle.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
