"""The serial link to the bridge: exclusive open, hello, a reader thread, reconnect.

No ROS here.  A reader thread blocks on the port (no polling), deframes what
arrives with the shared codec and hands (receive time, frame) pairs to the owner
through ``on_frames`` (the driver node wakes its executor with it).  A read or
write error closes the port; the thread then reopens it with exponential backoff
until it opens again, without busy-looping and without taking the process down.
"""

from __future__ import annotations

import collections
import threading
import time
from collections.abc import Callable

import serial

from ballplate_common import protocol as p


class LinkError(Exception):
    """The port cannot be used at start-up; the message names the port."""


def open_port(port: str, baud: int, timeout_s: float = 0.1) -> tuple[serial.Serial, bool]:
    """Open ``port`` exclusively; returns (port, low-latency mode set)."""
    try:
        # A write that cannot go out in 0.5 s means the device stopped reading: the
        # link is treated as lost rather than blocking the node.
        ser = serial.Serial(port, baud, timeout=timeout_s, write_timeout=0.5, exclusive=True)
    except serial.SerialException as exc:
        text = str(exc)
        if "exclusively lock" in text or "Resource temporarily unavailable" in text:
            raise LinkError(f"serial port {port} is busy: another process holds it "
                            "(a second driver?)") from None
        raise LinkError(f"cannot open serial port {port}: {text}") from None
    try:
        # FTDI and CDC-ACM adapters deliver bytes at once instead of after 16 ms.
        ser.set_low_latency_mode(True)
        low_latency = True
    except (ValueError, OSError, AttributeError):
        low_latency = False  # not a serial driver that has the flag (a pty, for one)
    return ser, low_latency


class SerialLink:
    def __init__(self, port: str, baud: int, backoff_max_s: float = 2.0,
                 stall_s: float = 0.5) -> None:
        self.port, self.baud, self.backoff_max_s = port, baud, backoff_max_s
        self.stall_ns = round(stall_s * 1e9)
        self.stalls = 0  # silences longer than stall_s that ended (the data came back)
        self.deframer = p.Deframer()
        self.frames: collections.deque[tuple[int, p.Frame]] = collections.deque()
        self.up = False
        self.low_latency = False
        self.reconnects = 0
        self.last_error = ""
        self.last_rx_ns = 0
        self._ser: serial.Serial | None = None
        self._write_lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._on_frames: Callable[[], None] = lambda: None

    # ------------------------------------------------------------- start-up
    def open(self) -> None:
        self._ser, self.low_latency = open_port(self.port, self.baud)
        self.up = True
        self._send_raw(b"\x00")

    def wait_for_hello(self, timeout_s: float) -> p.Status:
        """Read until the first status frame; LinkError on silence or a foreign version."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            for frame in self.read_frames():
                if isinstance(frame.message, p.Status):
                    return frame.message
        foreign = self.deframer.stats.last_foreign_version
        if foreign is not None:
            raise LinkError(f"device on {self.port} speaks protocol version {foreign}; this "
                            f"driver speaks version {p.PROTOCOL_VERSION}: update the firmware")
        raise LinkError(f"no hello from the device on {self.port} within {timeout_s:g} s "
                        "(is the bridge firmware flashed, and the port the right one?)")

    def start(self, on_frames: Callable[[], None]) -> None:
        # Samples that queued up while the node was being built would all arrive in
        # one read: their receive times say nothing about when they were taken, and
        # mapping the device clock starts from the first ones.  Start fresh.
        try:
            self._ser.reset_input_buffer()
        except (serial.SerialException, OSError) as exc:
            self._lost(f"flush failed: {exc}")
        self.deframer.discard_partial()
        self._on_frames = on_frames
        self._thread = threading.Thread(target=self._run, name="serial-reader", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self._close_port()
        self.up = False

    # ------------------------------------------------------------------- I/O
    def send(self, message: p.Message, seq: int) -> bool:
        """Send one frame; False if the link is down (the frame is not sent)."""
        return self._send_raw(p.encode(message, seq))

    def _send_raw(self, data: bytes) -> bool:
        with self._write_lock:
            ser = self._ser
            if ser is None or not self.up:
                return False
            try:
                ser.write(data)
                return True
            except (serial.SerialException, OSError, TypeError) as exc:
                # TypeError: the reader thread closed the port under this write.
                self._lost(f"write failed: {exc}")
                return False

    def _take(self, data: bytes) -> list[tuple[int, p.Frame]]:
        if not data:
            return []
        now = time.time_ns()
        if self.last_rx_ns and now - self.last_rx_ns > self.stall_ns:
            self.stalls += 1
        self.last_rx_ns = now
        return [(now, f) for f in self.deframer.feed(data)]

    def read_frames(self) -> list[p.Frame]:
        """Synchronous use (before ``start``): what arrives within the read timeout."""
        try:
            data = self._ser.read(max(1, self._ser.in_waiting))
        except (serial.SerialException, OSError) as exc:
            raise LinkError(f"serial port {self.port} failed: {exc}") from None
        return [f for _, f in self._take(data)]

    def _run(self) -> None:
        backoff = 0.05
        while not self._stop.is_set():
            ser = self._ser
            if ser is None:
                if self._stop.wait(backoff):
                    return
                backoff = min(2 * backoff, self.backoff_max_s)
                try:
                    self._ser, self.low_latency = open_port(self.port, self.baud)
                except LinkError as exc:
                    self.last_error = str(exc)
                    continue
                self.deframer.discard_partial()
                self.reconnects += 1
                self.up = True
                self._send_raw(b"\x00")
                backoff = 0.05
                continue
            try:
                data = ser.read(max(1, ser.in_waiting))
            except (serial.SerialException, OSError, TypeError) as exc:
                # TypeError: pyserial's read on a port closed under it by a writer.
                # pyserial's own message may already say "read failed".
                text = str(exc)
                self._lost(text if text.startswith("read failed") else f"read failed: {text}")
                continue
            found = self._take(data)
            if found:
                self.frames.extend(found)
                self._on_frames()

    def _lost(self, why: str) -> None:
        self.up = False
        self.last_error = why
        self._close_port()

    def _close_port(self) -> None:
        ser, self._ser = self._ser, None
        if ser is not None:
            try:
                ser.close()
            except (serial.SerialException, OSError):
                pass
