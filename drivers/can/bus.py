"""One CAN link through python-can: a reader thread, counted errors, a clean death.

Any python-can interface by name (socketcan, pcan, kvaser, slcan, serial, virtual...).
Frames the profile does not know are counted, never fatal; so are malformed frames and
error frames. A bus that fails for good (the device or socket is gone, bus-off) ends the
reader and is reported through `dead`, and every later send raises
VehicleConnectionError.
"""

from __future__ import annotations

import threading
from collections import Counter
from collections.abc import Callable

from drivers.errors import VehicleConnectionError, VehicleNotAvailableError

# SocketCAN error-frame classes (linux/can/error.h), carried in the identifier
CAN_ERR_BUSOFF = 0x00000040

DEAD_AFTER_FAILURES = 20  # consecutive failed reads before the bus is called dead


def open_bus(interface: str, channel: str, bitrate: int, **kwargs):
    """A python-can Bus; a missing library or interface is VehicleNotAvailableError."""
    try:
        import can
    except ImportError as exc:
        raise VehicleNotAvailableError(f"python-can is not installed: {exc}") from exc
    if interface == "serial":
        kwargs.setdefault("timeout", 0.05)  # the read timeout of the serial channel
    try:
        return can.Bus(interface=interface, channel=channel, bitrate=bitrate, **kwargs)
    except (ImportError, can.exceptions.CanInterfaceNotImplementedError) as exc:
        raise VehicleNotAvailableError(
            f"CAN interface {interface!r} is not available here: {exc}"
        ) from exc
    except (can.CanError, OSError, ValueError) as exc:
        raise VehicleConnectionError(
            f"cannot open CAN {interface}/{channel} at {bitrate} bit/s: {exc}"
        ) from exc


class CanLink:
    """Reads frames into `handler(msg) -> bool known` on its own thread; sends frames."""

    def __init__(self, bus, handler: Callable[[object], bool], name: str = "can") -> None:
        import can

        self._can = can
        self.bus = bus
        self._handler = handler
        self.counters: Counter[str] = Counter()
        self.dead: BaseException | None = None
        self._send_lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"{name}-rx", daemon=True)
        self._thread.start()

    def send(self, arbitration_id: int, data: bytes, remote: bool = False) -> None:
        """Send one standard (11-bit) frame; raises VehicleConnectionError on a dead bus."""
        if self.dead is not None:
            raise VehicleConnectionError(f"CAN bus is down: {self.dead}")
        msg = self._can.Message(
            arbitration_id=arbitration_id,
            data=data,
            is_extended_id=False,
            is_remote_frame=remote,
            dlc=len(data) if not remote else 0,
        )
        try:
            with self._send_lock:
                self.bus.send(msg, timeout=0.05)
        except (self._can.CanError, OSError, ValueError) as exc:
            # counted, never fatal by itself (a full transmit queue is transient); the bus
            # is called dead only when the device fails under the reader
            self.counters["send_errors"] += 1
            raise VehicleConnectionError(f"CAN send failed: {exc}") from exc
        self.counters["frames_sent"] += 1

    def _run(self) -> None:
        can = self._can
        failures = 0
        while not self._stop.is_set():
            try:
                msg = self.bus.recv(timeout=0.05)
                failures = 0
            except can.CanOperationError as exc:
                cause = exc.__cause__
                if cause is not None and not isinstance(cause, ValueError):
                    self.dead = exc  # the device or socket itself failed
                    return
                self.counters["malformed_frames"] += 1  # bad delimiter and the like
                continue
            except ValueError:  # a DLC > 8 and similar garbage from a byte stream
                self.counters["malformed_frames"] += 1
                continue
            except (can.CanError, OSError) as exc:
                failures += 1
                self.counters["receive_errors"] += 1
                if failures >= DEAD_AFTER_FAILURES or self._stop.is_set():
                    self.dead = exc
                    return
                continue
            except Exception:  # e.g. a frame cut short on a byte stream (struct.error)
                self.counters["malformed_frames"] += 1
                continue
            if msg is None:
                continue
            if msg.is_error_frame:
                self.counters["error_frames"] += 1
                if msg.arbitration_id & CAN_ERR_BUSOFF:
                    self.counters["bus_off"] += 1
                continue
            self.counters["frames_received"] += 1
            try:
                known = self._handler(msg)
            except Exception:  # a frame the profile could not decode: count it, carry on
                self.counters["undecodable_frames"] += 1
                continue
            if not known:
                self.counters["unknown_ids"] += 1

    def close(self) -> None:
        self._stop.set()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout=1.0)
        try:
            self.bus.shutdown()
        except Exception:  # closing a broken device: nothing more to do
            pass
