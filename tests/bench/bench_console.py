# ruff: noqa: E501  (a report: its table rows are long on purpose)
"""Console benchmarks (run on demand: make bench-console). Prints a Markdown table.

Glass-to-command latency: from the frame in the control loop's hands to its command
handed to the driver (tracking, the servo mode, the send), on the loopback vehicle
servoing to a poster; alone, and with the console serving one Chromium page (the UI's
drawing competes for the 2 cores). Target: p95 <= 30 ms. Also the controlling page's
heartbeat round trip.
"""

from __future__ import annotations

import shutil
import sys
import threading
import time

import numpy as np

from app.session.intents import Designate
from app.session.session import Session
from drivers import open_vehicle
from tests.sessions import as_controller, poster_designation

CYCLES = 300


def drive(session, vehicle, cycles):
    session.step()
    session.post(
        as_controller(session, Designate(poster_designation(vehicle.sim, "poster-astronaut")))
    )
    lat = []
    for _ in range(cycles):
        snap = session.step()
        if session.driving:
            lat.append(snap.glass_to_command_s)
    return lat


def headless() -> list[float]:
    with open_vehicle("sim://skid-steer?realtime=1") as v:
        return drive(Session(v, v.camera), v, CYCLES)


def with_browser() -> tuple[list[float], list[float]]:
    v, session, ui, pages, close = _console_with_pages(1)
    try:
        stop = threading.Event()

        def run_loop():  # the loop runs while the page connects and takes control
            while not stop.is_set():
                session.step()

        pump = threading.Thread(target=run_loop)
        deadline = time.monotonic() + 30
        pump.start()
        while not session.control.live() and time.monotonic() < deadline:
            time.sleep(0.1)
        stop.set()
        pump.join()
        return drive(session, v, CYCLES), list(ui.heartbeat_rtt_s)
    finally:
        close()


# counts the panorama's image updates reaching the page's main thread (viser's WebSocket
# lives in a worker; its messages queue here before the scene applies them)
COUNT_PANORAMAS = """() => {
  const m = window.__viserMutable;
  if (!m) return -1;
  if (window.__panoramas === undefined) {
    window.__panoramas = 0;
    const q = m.messageQueue, push = q.push.bind(q);
    q.push = (...xs) => {
      for (const x of xs) if (x.name === "/panorama" && x.updates && "_data" in x.updates)
        window.__panoramas++;
      return push(...xs);
    };
  }
  return window.__panoramas;
}"""

RAF_RATE = """(seconds) => new Promise((done) => {
  let n = 0; const t0 = performance.now();
  const tick = () => {
    n++;
    if (performance.now() - t0 < seconds * 1000) requestAnimationFrame(tick);
    else done(n / seconds);
  };
  requestAnimationFrame(tick);
})"""


def page_rates(n_pages: int, scene_3d: bool = False, seconds: float = 10.0, viewport=(1400, 1000)):
    """Per page: panorama frames received per second and frames rendered per second, the
    loop running (a servo drive); the first page looking at the 3D scene if asked."""
    v, session, ui, pages, close = _console_with_pages(n_pages, viewport=viewport)
    stop = threading.Event()
    loop = threading.Thread(target=session.run, args=(stop,), daemon=True)
    loop.start()
    try:
        deadline = time.monotonic() + 30
        while len(ui.server.get_clients()) < n_pages and time.monotonic() < deadline:
            time.sleep(0.1)
        session.post(
            as_controller(session, Designate(poster_designation(v.sim, "poster-astronaut")))
        )
        if scene_3d:
            pages[0].get_by_label("3D scene").check(force=True)
        for p in pages:
            p.evaluate(COUNT_PANORAMAS)  # installs the counter
        time.sleep(3.0)  # the pages settle
        before = [p.evaluate(COUNT_PANORAMAS) for p in pages]
        t0 = time.monotonic()
        rendered = [pages[0].evaluate(RAF_RATE, seconds)]  # the others' frames meanwhile
        rendered += [p.evaluate(RAF_RATE, 2.0) for p in pages[1:]]
        dt = time.monotonic() - t0
        received = [
            (p.evaluate(COUNT_PANORAMAS) - b) / dt for p, b in zip(pages, before, strict=True)
        ]
        return received, rendered, ui.frames_shown
    finally:
        stop.set()
        loop.join(timeout=3)
        close()


def _console_with_pages(n_pages: int, throttle_first: float = 1.0, viewport=(1400, 1000)):
    """A realtime console and n Chromium pages (the first one drives); the first page's
    CPU slowed `throttle_first` times through the DevTools protocol when > 1."""
    from playwright.sync_api import sync_playwright

    from app.console.page import OperatorUI
    from app.session.control import ControlGate
    from app.session.link import LocalLink
    from tests.browser.console import ARGS, CHROMIUM

    v = open_vehicle("sim://skid-steer?realtime=1")
    session = Session(v, v.camera, control=ControlGate(2.0))
    ui = OperatorUI(LocalLink(session), host="127.0.0.1", port=0)
    ui.start()
    pw = sync_playwright().start()
    ctx = pw.chromium.launch_persistent_context(
        "/tmp/omniteleop-bench-profile",
        executable_path=CHROMIUM,
        headless=True,
        viewport={"width": viewport[0], "height": viewport[1]},
        args=ARGS,
    )
    pages = []
    for i in range(n_pages):
        page = ctx.new_page()
        if i == 0 and throttle_first > 1:
            cdp = ctx.new_cdp_session(page)
            cdp.send("Emulation.setCPUThrottlingRate", {"rate": throttle_first})
        page.goto(ui.url + "?fixedDpr=1")
        pages.append(page)
        if i == 0:  # the first page drives: it has control before the others arrive
            deadline = time.monotonic() + 30
            while session.control.controller is None and time.monotonic() < deadline:
                time.sleep(0.05)

    def close():
        ctx.close()
        pw.stop()
        ui.stop()
        session.close()

    return v, session, ui, pages, close


def loop_under_pages(n_pages: int, throttle: float, seconds: float = 20.0):
    """The loop's cycle periods (s) and glass-to-command times while the pages watch a
    servo drive; a stalled cycle shows as a long period."""
    v, session, ui, pages, close = _console_with_pages(n_pages, throttle)
    try:
        deadline = time.monotonic() + 30
        while not session.control.live() and time.monotonic() < deadline:
            session.step()
        session.step()
        session.post(
            as_controller(session, Designate(poster_designation(v.sim, "poster-astronaut")))
        )
        periods, lat = [], []
        t_prev = time.monotonic()
        t_end = t_prev + seconds
        while time.monotonic() < t_end:
            snap = session.step()
            now = time.monotonic()
            periods.append(now - t_prev)
            t_prev = now
            lat.append(snap.glass_to_command_s)
        return periods, lat, ui.frames_shown
    finally:
        close()


def click_to_first_command(clicks: int = 10) -> list[float]:
    """From a page's click on the ground (waypoints mode) to the first moving command at
    the driver, s. The loop runs at the camera's 15 Hz: up to 67 ms of it is the wait for
    the next cycle."""
    from app.session.intents import Cancel, SetMode
    from tests.browser.gestures import scene_box, screen_of
    from tracking.ground.point import ground_direction

    v, session, ui, pages, close = _console_with_pages(1)
    page = pages[0]
    stop = threading.Event()
    loop = threading.Thread(target=session.run, args=(stop,), daemon=True)
    loop.start()
    out = []
    try:
        deadline = time.monotonic() + 30
        while not session.control.live() and time.monotonic() < deadline:
            time.sleep(0.1)
        session.post(as_controller(session, SetMode("waypoints")))
        time.sleep(1.0)
        client = next(iter(ui.server.get_clients().values()))
        rng = np.random.default_rng(0)
        for _ in range(clicks):
            session.post(as_controller(session, Cancel()))
            time.sleep(1.0)
            pose = v.sim.pose()
            a = rng.uniform(-1, 1)
            xy = np.array([pose.x_m, pose.y_m]) + 3.0 * np.array([np.cos(a), np.sin(a)])
            az, el = ground_direction(pose, xy, 0.0)
            px, py = ui.panorama.direction_to_pixel(az, el).reshape(2)
            sx, sy = screen_of(ui, client, ui.layout.panorama, px, py, scene_box(page))
            t0 = time.monotonic()
            page.mouse.click(sx, sy)
            while v.sim.last_command.is_zero and time.monotonic() - t0 < 5:
                time.sleep(0.001)
            out.append(time.monotonic() - t0)
    finally:
        stop.set()
        loop.join(timeout=3)
        close()
    return out


# each press of a button, stamped by the page itself (epoch ms) when its pointer goes down
STAMP_PRESSES = """() => {
  window.__pressed = {};
  document.addEventListener("pointerdown", (e) => {
    const b = e.target.closest("button");
    if (b) window.__pressed[b.innerText.trim()] = Date.now();
  }, true);
}"""


def ten_watchers(n_watch: int = 10, samples: int = 10, viewport=(800, 600)):
    """One controlling page and n_watch watching ones on this machine, a servo drive on:
    the controller's E-STOP click to the latch, its Resume click to the release (a
    command through the page), panorama updates per page, the loop's late cycles."""
    v, session, ui, pages, close = _console_with_pages(1 + n_watch, viewport=viewport)
    stop = threading.Event()
    loop = threading.Thread(target=session.run, args=(stop,), daemon=True)
    loop.start()
    estop, resume, to_zero = [], [], []
    try:
        deadline = time.monotonic() + 60
        while len(ui.server.get_clients()) < len(pages) and time.monotonic() < deadline:
            time.sleep(0.1)
        while not session.control.live() and time.monotonic() < deadline:
            time.sleep(0.1)
        session.post(
            as_controller(session, Designate(poster_designation(v.sim, "poster-astronaut")))
        )
        for p in pages:
            p.evaluate(COUNT_PANORAMAS)
        time.sleep(3.0)
        before = [p.evaluate(COUNT_PANORAMAS) for p in pages]
        c0, f0, t0 = session.cycles, v.sim.frame_index, time.monotonic()
        work = []  # glass-to-command of the cycles while ten pages watch
        sampler_stop = threading.Event()

        def sample() -> None:
            last = None
            while not sampler_stop.wait(0.02):
                snap = session.snapshot
                if snap is not None and snap is not last:
                    work.append(snap.glass_to_command_s)
                    last = snap

        sampler = threading.Thread(target=sample, daemon=True)
        sampler.start()
        ctrl = pages[0]
        ctrl.evaluate(STAMP_PRESSES)  # the page's own time of each press (epoch ms)
        for _ in range(samples):
            for name, want, out in (
                ("E-STOP", True, estop),
                ("Resume (release E-STOP)", False, resume),
            ):
                ctrl.get_by_role("button", name=name, exact=True).click()
                t = time.monotonic()
                while session.estopped != want and time.monotonic() - t < 10:
                    time.sleep(0.0005)
                done_s = time.time()
                if want:  # and on to the base: its command in force is zero
                    while not v.sim.last_command.is_zero and time.monotonic() - t < 10:
                        time.sleep(0.0005)
                    zero_s = time.time()
                pressed_ms = ctrl.evaluate(f"() => window.__pressed[{name!r}]")
                out.append(done_s - pressed_ms / 1000.0)
                if want:
                    to_zero.append(zero_s - pressed_ms / 1000.0)
                time.sleep(0.3)
        dt = time.monotonic() - t0
        sampler_stop.set()
        sampler.join(timeout=1)
        received = [
            (p.evaluate(COUNT_PANORAMAS) - b) / dt for p, b in zip(pages, before, strict=True)
        ]
        cycles, frames = session.cycles - c0, v.sim.frame_index - f0
        return estop, resume, to_zero, work, received, cycles, frames, dt
    finally:
        stop.set()
        loop.join(timeout=3)
        close()


def period_row(name, periods, lat, frames):
    a = np.asarray(periods) * 1000
    p50, p95 = np.percentile(a, [50, 95])
    late = int((a > 2 * 1000 / 15).sum())
    g95 = np.percentile(np.asarray(lat) * 1000, 95)
    return (
        f"| {name} | {len(a)} | {p50:.1f} | {p95:.1f} | {a.max():.1f} | {late} | {g95:.2f} |"
        f" {frames} |"
    )


def row(name, xs):
    a = np.asarray(xs) * 1000
    p50, p95 = np.percentile(a, [50, 95])
    return f"| {name} | {len(a)} | {p50:.2f} | {p95:.2f} | {a.max():.2f} |"


def print_ten_watchers() -> None:
    estop, resume, to_zero, work, received, cycles, frames, dt = ten_watchers()
    print("\n### Ten watching pages and one controller (800 x 600 windows, one machine)\n")
    print("| measure | p50 | p99 | max |")
    print("|---|---|---|---|")
    for name, xs in (
        ("E-STOP click to the latch (ms)", estop),
        ("E-STOP click to a zero command at the base (ms)", to_zero),
        ("Resume click to the release (ms)", resume),
        ("glass-to-command of the loop's cycles meanwhile (ms)", work),
    ):
        a = np.asarray(xs) * 1000
        print(
            f"| {name} | {np.percentile(a, 50):.1f} | {np.percentile(a, 99):.1f} | {a.max():.1f} |"
        )
    print(
        f"\nPanorama updates received per page and second: {' / '.join(f'{r:.1f}' for r in received)}"
    )
    print(
        f"The loop: {cycles} cycles for {frames} camera frames in {dt:.1f} s ({frames - cycles} frames missed)"
    )


def main(argv=None) -> int:
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--ten-only", action="store_true", help="only the ten watching pages")
    a = ap.parse_args(argv)
    if a.ten_only:
        print_ten_watchers()
        return 0
    print("\n### Glass-to-command latency, loopback servo (ms; target p95 <= 30)\n")
    print("| setting | cycles | p50 | p95 | max |")
    print("|---|---|---|---|---|")
    print(row("control loop alone", headless()))
    if shutil.which("chromium"):
        lat, rtt = with_browser()
        print(row("with the console and one Chromium page", lat))
        print(row("controlling page heartbeat round trip", rtt))
        print(row("click on the ground to the first moving command", click_to_first_command()))
        print("\n### The loop under slow and many pages (15 Hz camera: a period is 66.7 ms)\n")
        print(
            "| pages | cycles | period p50 (ms) | p95 | max | periods over 2 frames |"
            " glass-to-command p95 (ms) | frames drawn |"
        )
        print("|---|---|---|---|---|---|---|---|")
        print(period_row("one page", *loop_under_pages(1, 1.0)))
        print(period_row("one page, its CPU slowed 20x", *loop_under_pages(1, 20.0)))
        print(period_row("four pages, the first slowed 20x", *loop_under_pages(4, 20.0)))
        print_ten_watchers()
        print("\n### Panorama frames per second at the pages (the console draws 10 a second)\n")
        print("| pages | window | panorama updates received / s | frames rendered / s |")
        print("|---|---|---|---|")
        for name, n, s3, vp in (
            ("one page", 1, False, (1400, 1000)),
            ("one page", 1, False, (960, 640)),
            ("four pages", 4, False, (1400, 1000)),
            ("one page on the 3D scene", 1, True, (1400, 1000)),
        ):
            rec, ren, _ = page_rates(n, s3, viewport=vp)
            print(
                f"| {name} | {vp[0]}x{vp[1]} | {' / '.join(f'{r:.1f}' for r in rec)} |"
                f" {' / '.join(f'{r:.1f}' for r in ren)} |"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
