"""The console's status (its HUD) from real snapshots, without a browser: what the
operator reads is what the loop did."""

import re

from app.console.page import OperatorUI
from app.session.control import ControlGate
from app.session.intents import Designate
from app.session.link import LocalLink
from app.session.session import Session
from drivers import open_vehicle
from tests.sessions import poster_designation


def test_the_hud_shows_the_camera_rate_loop_tracker_and_measured_motion():
    vehicle = open_vehicle("sim://skid-steer")
    gate = ControlGate()
    session = Session(vehicle, vehicle.camera, speed_limit_m_s=0.5, control=gate)
    ui = OperatorUI(LocalLink(session), host="127.0.0.1", port=0)
    try:
        page = "console/page-7"  # a page in control, its heartbeat fresh every cycle
        gate.take(page)
        corners = poster_designation(vehicle.sim, "poster-astronaut")
        session.post(Designate(corners, operator=page))
        for _ in range(40):  # about 2.7 s of the camera's 15 Hz
            gate.beat(page)
            ui.draw(session.step())
        text = ui.status.content
        fps = float(re.search(r"camera ([\d.]+) frames/s", text).group(1))
        assert abs(fps - 1.0 / vehicle.sim.dt_s) < 0.5, text
        assert re.search(r"loop cycle [\d.]+ ms", text)
        assert session.modes["servo"].track is not None, session.notices_since(0)
        w, h = session.modes["servo"].track.template_size_px
        assert f"template {w:.0f}×{h:.0f} px" in text
        t = session.snapshot.telemetry
        assert f"yaw rate {t.yaw_rate_rad_s:.2f} rad/s" in text
    finally:
        ui.stop()
        session.close()
