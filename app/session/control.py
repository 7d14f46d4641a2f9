"""Who may drive: exactly one controlling client at a time, heard from lately.

The vehicle moves only while the controlling operator's page is connected and answers
its heartbeat (deadman_s, 0.5 s by default); everyone else watches. When the console is
reachable from other machines, control also needs the session token printed at start-up.
Pure state with an injected clock; the UI feeds it, the session asks it.
"""

from __future__ import annotations

import hmac
import secrets
import threading
import time
from collections.abc import Callable

DEFAULT_DEADMAN_S = 0.5


def is_loopback_only(host: str) -> bool:
    """True for the addresses only this machine can reach the page on."""
    return host in ("127.0.0.1", "::1", "localhost")


class ControlGate:
    def __init__(
        self,
        deadman_s: float = DEFAULT_DEADMAN_S,
        token: str | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.deadman_s = deadman_s
        self.token = token  # None: no token needed (loopback only)
        self._clock = clock
        self._lock = threading.Lock()
        self._controller: int | None = None
        self._last_beat = -float("inf")
        self._authorised: set[int] = set()
        self.handovers = 0

    @staticmethod
    def new_token() -> str:
        return secrets.token_urlsafe(12)

    # ------------------------------------------------------------- clients
    def authorise(self, client_id: int, token: str) -> bool:
        """Check a client's token; True when it may now take control."""
        ok = self.token is None or hmac.compare_digest(token.strip(), self.token)
        if ok:
            with self._lock:
                self._authorised.add(client_id)
        return ok

    def may_control(self, client_id: int) -> bool:
        return self.token is None or client_id in self._authorised

    def take(self, client_id: int) -> int | None:
        """Give control to client_id (if allowed); returns the previous controller."""
        if not self.may_control(client_id):
            raise PermissionError("this page needs the session token to take control")
        with self._lock:
            previous = self._controller
            if previous != client_id:
                self._controller = client_id
                self._last_beat = self._clock()  # fresh from the click that took it
                self.handovers += 1
            return previous

    def release(self, client_id: int) -> bool:
        """The client left (or gave up control); True if it was the controller."""
        with self._lock:
            self._authorised.discard(client_id)
            if self._controller == client_id:
                self._controller = None
                return True
            return False

    def beat(self, client_id: int) -> None:
        """The controlling page answered its heartbeat."""
        with self._lock:
            if self._controller == client_id:
                self._last_beat = self._clock()

    # ------------------------------------------------------------- questions
    @property
    def controller(self) -> int | None:
        return self._controller

    def is_controller(self, client_id: int) -> bool:
        return self._controller is not None and self._controller == client_id

    def heartbeat_age_s(self) -> float:
        with self._lock:
            return self._clock() - self._last_beat if self._controller is not None else float("inf")

    def live(self) -> bool:
        """A controlling operator is connected and was heard within the deadman time."""
        return self.heartbeat_age_s() <= self.deadman_s
