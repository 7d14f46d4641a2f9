"""Who may drive: exactly one controlling client at a time, heard from lately.

The vehicle moves only while the controlling operator's page is connected and answers
its heartbeat (deadman_s, 0.5 s by default); everyone else watches. When the console is
reachable from other machines, control also needs the session token printed at start-up.
Operators are named by strings (a page: "page-3"; over the fleet "console-a/page-3").
Pure state with an injected clock; the session owns it and feeds it the operators'
control intents (app/session/intents.py); the UI only learns the outcome from the
session's snapshots.
"""

from __future__ import annotations

import hmac
import logging
import math
import secrets
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

DEFAULT_DEADMAN_S = 0.5
MAX_WRONG = 5  # wrong control tokens from one operator within WRONG_WINDOW_S: a cool-off
MAX_WRONG_ALL = 20  # from all operators together
WRONG_WINDOW_S = 60.0
COOL_OFF_S = 30.0
ALL = object()  # the key of everyone's wrong tokens
log = logging.getLogger("omniteleop.control")


@dataclass(frozen=True)
class ControlView:
    """Who drives: the controlling operator ("" for none), how long ago it was heard (s,
    inf for never), the deadman time (s), whether control needs the session token, how
    often it changed hands, and who gave the right token."""

    owner: str
    heartbeat_age_s: float
    deadman_s: float
    token_required: bool
    handovers: int
    authorised: tuple[str, ...] = ()  # operators whose token was right


NO_CONTROL_GATE = ControlView("", math.inf, math.inf, False, 0)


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
        self._controller: str | None = None
        self._last_beat = -float("inf")
        self._authorised: set[str] = set()
        self._wrong: dict[str, list[float]] = {}
        self._cooling: dict[str, float] = {}
        self.handovers = 0

    @staticmethod
    def new_token() -> str:
        return secrets.token_urlsafe(12)

    # ------------------------------------------------------------- clients
    def authorise(self, operator: str, token: str) -> bool:
        """Check an operator's token (in constant time); True when it may now take control.
        Wrong tokens are logged (never the token) and rate-limited: after MAX_WRONG from
        one operator, or MAX_WRONG_ALL from anyone, within WRONG_WINDOW_S, every attempt
        (theirs, or everyone's) fails for COOL_OFF_S."""
        now = self._clock()
        with self._lock:
            if now < max(self._cooling.get(operator, -math.inf), self._cooling.get(ALL, -math.inf)):
                log.warning("control token from %s refused: too many wrong tokens", operator)
                return False
        ok = self.token is None or hmac.compare_digest(token.strip().encode(), self.token.encode())
        with self._lock:
            if ok:
                self._authorised.add(operator)
                return True
            for who, limit in ((operator, MAX_WRONG), (ALL, MAX_WRONG_ALL)):
                seen = [t for t in self._wrong.get(who, []) if t > now - WRONG_WINDOW_S]
                seen.append(now)
                self._wrong[who] = seen
                if len(seen) >= limit:
                    self._cooling[who] = now + COOL_OFF_S
                    self._wrong[who] = []
            log.warning("wrong control token from %s", operator)
        return False

    def may_control(self, operator: str) -> bool:
        return self.token is None or operator in self._authorised

    def take(self, operator: str) -> str | None:
        """Give control to the operator (if allowed); returns the previous controller."""
        if not self.may_control(operator):
            raise PermissionError("this page needs the session token to take control")
        with self._lock:
            previous = self._controller
            if previous != operator:
                self._controller = operator
                self._last_beat = self._clock()  # fresh from the click that took it
                self.handovers += 1
            return previous

    def release(self, operator: str) -> bool:
        """The client left (or gave up control); True if it was the controller."""
        with self._lock:
            self._authorised.discard(operator)
            if self._controller == operator:
                self._controller = None
                return True
            return False

    def beat(self, operator: str, seen_s: float | None = None) -> None:
        """The controlling page answered its heartbeat; `seen_s` (this gate's clock): the
        time of the newest state the operator had seen, when known (a remote console),
        so that a late beat counts for no more than its age."""
        with self._lock:
            if self._controller == operator:
                now = self._clock()
                fresh = seen_s is None or not math.isfinite(seen_s)
                t = now if fresh else min(now, float(seen_s))
                self._last_beat = max(self._last_beat, t)

    # ------------------------------------------------------------- questions
    @property
    def controller(self) -> str | None:
        return self._controller

    def is_controller(self, operator: str) -> bool:
        return self._controller is not None and self._controller == operator

    def heartbeat_age_s(self) -> float:
        with self._lock:
            return self._clock() - self._last_beat if self._controller is not None else float("inf")

    def live(self) -> bool:
        """A controlling operator is connected and was heard within the deadman time."""
        return self.heartbeat_age_s() <= self.deadman_s

    def view(self) -> ControlView:
        """Who drives, for the snapshot."""
        with self._lock:
            owner = self._controller or ""
            age = self._clock() - self._last_beat if self._controller is not None else math.inf
            authorised = tuple(sorted(self._authorised))
        return ControlView(
            owner, age, self.deadman_s, self.token is not None, self.handovers, authorised
        )
