"""python -m app.pose: the pose room (POSIT from a known box) on a vehicle's forward camera.

    python -m app.pose [--vehicle URL] [--target NAME] [--port 8081] [--altitude 0.6]

The default vehicle is the simulated quadrotor in front of the box of
static/worlds/posit_lab.json, with a forward pinhole camera.
"""

from __future__ import annotations

import argparse
import sys

DEFAULT_VEHICLE = "sim://quadrotor?scenario=posit_lab&camera=forward&realtime=1"


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m app.pose", description=__doc__.split("\n")[0])
    ap.add_argument("--vehicle", default=DEFAULT_VEHICLE, help="vehicle URL (%(default)s)")
    ap.add_argument("--target", default="posit_box", help="static/targets/NAME.json or a path")
    ap.add_argument("--port", type=int, default=8081)
    ap.add_argument("--altitude", type=float, default=0.6, help="take-off altitude, m")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from app.cli import serve_room
    from app.pose.room import PoseRoom
    from drivers import open_vehicle
    from tracking.errors import OmniteleopError, TargetError
    from tracking.pose.box_target import load_box_target

    try:
        target = load_box_target(args.target)
        vehicle = open_vehicle(args.vehicle)
    except (OmniteleopError, TargetError) as exc:
        print(f"omniteleop pose: error: {exc}", file=sys.stderr)
        return 2
    try:
        camera = getattr(vehicle, "camera", None)
        if camera is None:
            print(f"omniteleop pose: error: {args.vehicle} has no camera", file=sys.stderr)
            return 2
        room = PoseRoom(vehicle, camera, target, port=args.port, altitude_m=args.altitude)
        serve_room(room, f"omniteleop pose room: {args.vehicle}")
    except OmniteleopError as exc:
        print(f"omniteleop pose: error: {exc}", file=sys.stderr)
        return 2
    finally:
        vehicle.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
