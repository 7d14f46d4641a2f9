"""omniteleop: the console on a vehicle (the loopback simulator by default)."""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
from pathlib import Path

from tracking.errors import OmniteleopError

DEFAULT_VEHICLE = "sim://skid-steer"


def _speed(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (v >= 0 and v < float("inf")):
        raise argparse.ArgumentTypeError("must be a finite number >= 0")
    return v


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="omniteleop run", description=__doc__)
    p.add_argument(
        "--vehicle",
        default=DEFAULT_VEHICLE,
        help="vehicle URL (default %(default)s), e.g. sim://skid-steer?scenario=street",
    )
    add_camera_arguments(p)
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default %(default)s)")
    p.add_argument("--port", type=int, default=8080, help="port (default %(default)s)")
    p.add_argument("--speed-limit", type=_speed, default=0.5, help="m/s (default %(default)s)")
    p.add_argument(
        "--deadman",
        type=_speed,
        default=0.5,
        help="s without a heartbeat from the controlling page before driving stops "
        "(default %(default)s)",
    )
    p.add_argument(
        "--require-token",
        action="store_true",
        help="control needs the session token even on 127.0.0.1 (always needed elsewhere)",
    )
    p.add_argument(
        "--watch-token",
        action="store_true",
        help="watching needs the session token too: a page without it gets a form asking"
        " for it, and nothing of the vehicle",
    )
    p.add_argument("--tls-cert", metavar="PEM", default=None, help="serve the page over HTTPS")
    p.add_argument("--tls-key", metavar="PEM", default=None, help="the certificate's key")
    p.add_argument(
        "--record",
        metavar="FILE.mcap",
        default=None,
        help="record the session to MCAP (opens in Foxglove)",
    )
    p.add_argument(
        "--record-rate", type=float, default=5.0, help="panorama frames per second recorded"
    )
    p.add_argument("--record-raw", action="store_true", help="also record the raw camera frames")
    return p


def add_camera_arguments(p: argparse.ArgumentParser) -> None:
    """--camera, --calibration and --mount (the console's and the agent's)."""
    from drivers.cameras.opener import MOUNT_HELP

    p.add_argument(
        "--camera",
        default=None,
        help="camera source: a sequence folder, a V4L2 device or index, an RTSP/HTTP stream,"
        " a video file or an image sequence (default: the vehicle's own camera)",
    )
    p.add_argument(
        "--calibration",
        metavar="FILE",
        default=None,
        help="the camera's model (needed for a live source): camera.json, an OpenCV"
        " omnidir/fisheye YAML, a Kalibr camchain (FILE#cam1 for another camera),"
        " OCamCalib's calib_results.txt, or 'equirectangular'",
    )
    p.add_argument("--mount", default=None, help=MOUNT_HELP + " (default 0,0,0)")


def open_camera(args: argparse.Namespace, vehicle):
    """The camera --camera names (with --calibration, --mount), else the vehicle's own."""
    if not args.camera:
        if args.calibration or args.mount:
            raise OmniteleopError("--calibration and --mount go with --camera")
        return getattr(vehicle, "camera", None)
    from drivers.cameras.opener import open_camera as open_source
    from drivers.cameras.opener import parse_mount

    return open_source(args.camera, args.calibration, parse_mount(args.mount))


def tls_from_args(args):
    """The TLS context of --tls-cert and --tls-key, None without them; an error for one
    alone or files that do not load."""
    if args.tls_cert is None and args.tls_key is None:
        return None
    if args.tls_cert is None or args.tls_key is None:
        raise OmniteleopError("--tls-cert and --tls-key go together")
    import ssl

    from app.web.token_door import tls_context

    try:
        return tls_context(args.tls_cert, args.tls_key)
    except (OSError, ssl.SSLError) as exc:
        raise OmniteleopError(f"cannot load the TLS certificate or key: {exc}") from exc


def run(args: argparse.Namespace) -> int:
    from app.console.page import OperatorUI, console_gate
    from app.session.link import LocalLink
    from app.session.session import Session
    from drivers import open_vehicle

    url = args.vehicle
    if url.startswith("sim://") and "realtime=" not in url:
        url += ("&" if "?" in url else "?") + "realtime=1"
    vehicle = open_vehicle(url)
    try:
        camera = open_camera(args, vehicle)
        if camera is None:
            raise OmniteleopError(f"{args.vehicle} has no camera of its own: pass --camera")
        if not args.deadman > 0:
            raise OmniteleopError("--deadman must be > 0 s")
        gate = console_gate(args.host, args.deadman, args.require_token, args.watch_token)
        session = Session(
            vehicle, camera, speed_limit_m_s=args.speed_limit, control=gate, name=args.vehicle
        )
        link = LocalLink(session)
        door = gate.token if args.watch_token else None
        ui = OperatorUI(
            link, host=args.host, port=args.port, door_token=door, tls=tls_from_args(args)
        )
        if args.record:
            from app.recording.recorder import SessionRecorder

            if not args.record_rate > 0:
                raise OmniteleopError("--record-rate must be > 0")
            try:
                session.recorder = SessionRecorder(
                    args.record,
                    link.panorama,
                    image_rate_hz=args.record_rate,
                    raw=args.record_raw,
                    camera_model=camera.model,
                )
            except OSError as exc:
                ui.stop()
                raise OmniteleopError(f"cannot record to {args.record}: {exc}") from exc
            if hasattr(vehicle, "start_tlog"):  # a MAVLink vehicle: its packets beside it
                vehicle.start_tlog(Path(args.record).with_suffix(".tlog"))
        # the page's front door is always there; it asks for the token only with
        # --watch-token, and only then does the printed URL carry it
        url = f"{ui.url}?token={gate.token}" if door else ui.url
        lines = [f"omniteleop: {args.vehicle} — open {url}"]
        if gate.token is not None:
            needed = "to watch and to take control" if door else "to take control"
            lines.append(f"omniteleop: session token (needed {needed}): {gate.token}")
        try:
            serve_session(session, ui, lines)
        finally:  # whatever ended the session, the recording gets its footer
            if session.recorder is not None:
                session.recorder.close()
                print(
                    f"omniteleop: recorded {session.recorder.messages} messages to"
                    f" {args.record} ({session.recorder.dropped} dropped)",
                    flush=True,
                )
    finally:
        vehicle.close()
    if session.failure is not None:
        print(f"omniteleop: error: control loop fault: {session.failure!r}", file=sys.stderr)
        return 1
    return 0


QUIT_AT_ONCE_PRESSES = 3  # Ctrl-C presses: the first stops, the second is waited out


def wait_for_the_end(stop: threading.Event, alive) -> None:
    """Block until Ctrl-C, SIGTERM or alive() turning false; stop is set on return.

    Ctrl-C raises nothing: the shutdown after it (the E-stop, the loop's last cycle, the
    recording's footer, the pages) runs to its end, and a second press in it, which
    interrupted a write or aborted the process in a C++ thread, is only answered. The
    third quits at once (exit 130): the vehicle was told to stop, its deadman does the
    rest."""
    presses = 0

    def on_ctrl_c(*_) -> None:
        nonlocal presses
        presses += 1
        stop.set()
        if presses >= QUIT_AT_ONCE_PRESSES:
            os._exit(130)
        if presses > 1:
            print("omniteleop: stopping; Ctrl-C again to quit at once", file=sys.stderr, flush=True)

    signal.signal(signal.SIGINT, on_ctrl_c)
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    while alive() and not stop.wait(0.5):
        pass
    stop.set()


def serve_session(session, ui, banner_lines: list[str]) -> None:
    """Run a session's control loop and its page until Ctrl-C, SIGTERM or the camera's
    end, then stop the vehicle (E-stop), join the loop and stop the page."""
    stop = threading.Event()
    loop = threading.Thread(target=session.run, args=(stop,), name="control", daemon=True)
    loop.start()
    ui.start()
    for line in banner_lines:
        print(line, flush=True)
    wait_for_the_end(stop, loop.is_alive)
    session.emergency_stop("shutdown")
    loop.join()  # the loop ends after its cycle: never close the vehicle under it
    ui.stop()


def serve_room(room, banner: str) -> None:
    """Start a room (the pose or monitor page), print where it is, serve it until
    Ctrl-C or SIGTERM, then stop it."""
    room.start()
    print(f"{banner} — open {room.url}", flush=True)
    wait_for_the_end(threading.Event(), lambda: True)
    room.stop()


# omniteleop SUBCOMMAND ...: the module whose main(argv) serves it; without one, `run`
SUBCOMMANDS = {
    "replay": "app.recording.replay",
    "pose": "app.pose.cli",
    "monitor": "app.monitor.cli",
    "agent": "app.fleet.agent",
    "console": "app.fleet.console",
    "calibrate": "app.calibrate",
}


def main(argv: list[str] | None = None) -> int:
    """omniteleop [run] | replay | pose | monitor | agent | console | calibrate ...: the
    console on a vehicle (run, the default), a recorded session again, the pose room, the
    monitor room, a vehicle's agent in a fleet, a fleet's console, a camera's calibration."""
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        if argv[:1] and argv[0] in SUBCOMMANDS:
            import importlib

            return importlib.import_module(SUBCOMMANDS[argv[0]]).main(argv[1:])
        if argv[:1] == ["run"]:
            argv = argv[1:]
        return run(build_parser().parse_args(argv))
    except OmniteleopError as exc:
        print(f"omniteleop: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
