"""The driver-side deadman: stream the latest setpoint at a fixed rate, zero when stale.

Real buses want setpoints at a steady rate (AgileX 50 Hz, ArduPilot >= 10 Hz, PX4 > 2 Hz)
and a vehicle must stop when the app stops talking, whatever the app does. A
SetpointStream runs its own thread: every tick it hands the command in force to the
driver's `emit`, and that command is zero once the last `set()` is older than the
timeout. It never relies on the vehicle's own timeout (ArduPilot's is 3 s).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

from drivers.base import STOP, VelocityCommand


class SetpointStream:
    """Calls emit(cmd) at rate_hz from a daemon thread with the command in force.

    emit runs under the stream's lock, so a `stop_now()` from another thread never
    interleaves with a tick. An exception from emit is counted and kept in `last_error`;
    the stream carries on (the driver decides when a link is dead).
    """

    def __init__(
        self,
        emit: Callable[[VelocityCommand], None],
        rate_hz: float,
        timeout_s: float,
        name: str = "setpoints",
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not rate_hz > 0 or not timeout_s > 0:
            raise ValueError("rate_hz and timeout_s must be positive")
        self._emit = emit
        self.period_s = 1.0 / rate_hz
        self.timeout_s = timeout_s
        self._clock = clock
        self._lock = threading.Lock()
        self._cmd = STOP
        self._stamp = -float("inf")
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self.ticks = 0
        self.stale_stops = 0  # times a non-zero command went stale and was replaced by zero
        self.emit_errors = 0
        self.last_error: BaseException | None = None

    def start(self) -> None:
        self._thread.start()

    def set(self, cmd: VelocityCommand) -> None:
        """Make cmd the command in force, fresh from now; a changed command goes out at
        once (the ticks then keep it fresh), so latency is the transport's, not a period."""
        with self._lock:
            changed = cmd != self._in_force_locked()
            self._cmd = cmd
            self._stamp = self._clock()
            if changed or cmd.is_zero:  # a stop always goes out now, even if the thread stalls
                self._tick_locked()

    def in_force(self) -> VelocityCommand:
        with self._lock:
            return self._in_force_locked()

    def _in_force_locked(self) -> VelocityCommand:
        if self._clock() - self._stamp > self.timeout_s:
            if not self._cmd.is_zero:
                self.stale_stops += 1
                self._cmd = STOP
            return STOP
        return self._cmd

    def stop_now(self) -> None:
        """Zero the command and emit it at once, not at the next tick."""
        self.set(STOP)

    def _tick_locked(self) -> None:
        try:
            self._emit(self._in_force_locked())
        except Exception as exc:  # counted; the driver watches its link
            self.emit_errors += 1
            self.last_error = exc
        self.ticks += 1

    def _run(self) -> None:
        due = self._clock()
        while not self._stop.is_set():
            with self._lock:
                self._tick_locked()
            due += self.period_s
            delay = due - self._clock()
            if delay < -5 * self.period_s:  # fell far behind (load): do not burst
                due = self._clock()
                delay = 0.0
            self._stop.wait(max(0.0, delay))

    def close(self, final: VelocityCommand | None = STOP) -> None:
        """Stop the thread; emit `final` once more (None: nothing) so the vehicle ends stopped."""
        self._stop.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        if final is not None:
            with self._lock:
                self._cmd = final
                self._stamp = self._clock()
                self._tick_locked()
