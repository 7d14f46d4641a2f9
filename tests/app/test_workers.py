"""Worker threads end before what they draw on: a page's loop caught inside OpenCV at the
interpreter's exit aborts the process (likely how a fleet console under load exited -6)."""

import threading
import time

from app.console.page import OperatorUI
from app.session.control import ControlGate
from app.session.link import LocalLink
from app.session.session import Session
from app.workers import join_workers
from drivers import open_vehicle


def test_stopping_the_console_waits_for_the_draw_in_progress():
    vehicle = open_vehicle("sim://skid-steer")
    session = Session(vehicle, vehicle.camera, speed_limit_m_s=0.5, control=ControlGate())
    ui = OperatorUI(LocalLink(session), host="127.0.0.1", port=0)
    session.step()  # a snapshot to draw
    drawing, drawn = threading.Event(), []
    real_draw = ui.draw

    def slow_draw(snap):  # a draw under load: longer than the 2 s stop() used to wait
        drawing.set()
        time.sleep(3.0)
        real_draw(snap)
        drawn.append(True)

    ui.draw = slow_draw
    try:
        ui.start()
        assert drawing.wait(10.0)
    finally:
        ui.stop()
        session.close()
    assert not ui._thread.is_alive()
    assert drawn  # finished on the page, before the page went down


def test_a_worker_that_does_not_end_is_named_not_waited_for_forever():
    release = threading.Event()
    stuck = threading.Thread(target=release.wait, name="stuck-worker", daemon=True)
    done = threading.Thread(target=lambda: None, name="done-worker")
    stuck.start()
    done.start()
    t0 = time.monotonic()
    try:
        assert join_workers(done, stuck, timeout_s=0.5) == ["stuck-worker"]
        assert time.monotonic() - t0 < 5.0
    finally:
        release.set()
    assert join_workers(stuck) == []
