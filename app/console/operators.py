"""The console's pages as operators: each page is an operator named "<console>/page-<id>";
who controls is decided by the session (its control gate), and a page learns it from the
snapshots. This module posts the control intents (take control, unlock with the token,
release when the page closes), shows each page its role, and pings the controlling page
through the browser: a localStorage read, a real round trip through its JavaScript, every
PING_PERIOD_S; each answer is a Heartbeat, which feeds the session's deadman."""

from __future__ import annotations

import threading
import time
from collections import deque
from concurrent.futures import ThreadPoolExecutor

from app.session.control import ControlView
from app.session.intents import Heartbeat, ReleaseControl, TakeControl
from app.workers import join_workers

PING_PERIOD_S = 0.2  # the controlling page's heartbeat
PINGS_IN_FLIGHT = 3


class Operators:
    """The pages of one console as operators of one session (through its link)."""

    def __init__(self, page, link, console: str = "console") -> None:
        self.page, self.link, self.console = page, link, console
        self._roles: dict[int, object] = {}
        self._shown: tuple | None = None  # what the role lines were drawn for
        self.heartbeats = 0
        self.heartbeat_rtt_s: deque[float] = deque(maxlen=500)
        self._stop = threading.Event()
        self._pinger = threading.Thread(
            target=self._heartbeat_loop, name="ui-heartbeat", daemon=True
        )

    # ------------------------------------------------------------- names
    def name(self, client) -> str:
        """The operator a page is."""
        return f"{self.console}/page-{client.client_id}"

    def client_of(self, operator: str):
        """The page an operator name belongs to, on this console, or None."""
        prefix = f"{self.console}/page-"
        if not operator.startswith(prefix):
            return None
        try:
            cid = int(operator[len(prefix) :])
        except ValueError:
            return None
        return self.page.server.get_clients().get(cid)

    def control(self) -> ControlView | None:
        snap = self.link.snapshot()
        return snap.control if snap is not None else None

    def is_controller(self, client) -> bool:
        c = self.control()
        return c is not None and c.owner == self.name(client)

    # ------------------------------------------------------------- pages
    def connect(self, client, gui) -> None:
        """A page arrived: its role line, Take control, and (with a token) the token field.
        The first page on a console whose control needs no token drives."""
        self._roles[client.client_id] = gui.add_markdown("")
        take = gui.add_button("Take control")
        take.on_click(lambda _: self.link.post(TakeControl(self.name(client))))
        if self.link.control_token_required:
            field = gui.add_text("Session token", initial_value="")
            unlock = gui.add_button("Unlock control")
            unlock.on_click(
                lambda _: self.link.post(
                    TakeControl(self.name(client), field.value.strip(), only_if_free=True)
                )
            )
        else:
            self.link.post(TakeControl(self.name(client), only_if_free=True))
        self._shown = None
        self.draw_roles(self.control())

    def disconnect(self, client) -> None:
        self._roles.pop(client.client_id, None)
        self.link.post(ReleaseControl(self.name(client)))

    def draw_roles(self, control: ControlView | None) -> None:
        """Each page's role line, when who controls changed."""
        if control is None:
            return
        key = (control.owner, control.token_required, control.authorised, len(self._roles))
        if key == self._shown:
            return
        self._shown = key
        for cid, role in list(self._roles.items()):
            name = f"{self.console}/page-{cid}"
            if control.owner == name:
                role.content = "**You have control.**"
            elif not control.token_required or name in control.authorised:
                role.content = "Watching. *Take control* to drive."
            else:
                role.content = "Watching. Enter the session token to take control."

    # ------------------------------------------------------------- heartbeat
    def start(self) -> None:
        self._pinger.start()

    def stop(self) -> None:
        self._stop.set()
        join_workers(self._pinger)

    def _heartbeat_loop(self) -> None:
        # pings overlap (a new one every period, up to PINGS_IN_FLIGHT waiting), so a slow
        # page still answers every period; only a page that stops answering misses beats
        pool = ThreadPoolExecutor(PINGS_IN_FLIGHT, thread_name_prefix="ui-ping")
        in_flight: list = []
        while not self._stop.wait(PING_PERIOD_S):
            in_flight = [f for f in in_flight if not f.done()]
            c = self.control()
            client = self.client_of(c.owner) if c is not None and c.owner else None
            if client is not None and len(in_flight) < PINGS_IN_FLIGHT:
                in_flight.append(pool.submit(self._ping, client))
        pool.shutdown(wait=False, cancel_futures=True)

    def _ping(self, client) -> None:
        # a ping waits its turn in the pool: a page closed meanwhile gets none (viser would
        # queue it on the dead connection, and warn); it gives no beat either way
        if client.client_id not in self.page.server.get_clients():
            return
        t0 = time.monotonic()
        try:  # a round trip through the page's JavaScript
            client.local_storage.get_item("omniteleop-heartbeat", timeout=2.0)
        except Exception:  # gone or frozen: no beat
            return
        self.heartbeat_rtt_s.append(time.monotonic() - t0)
        self.link.post(Heartbeat(self.name(client)))
        self.heartbeats += 1
