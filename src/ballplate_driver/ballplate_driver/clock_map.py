"""Device clock (u32 µs, wrapping) → host time (ns); pure Python.

Each sample arrives some transport delay after its instant; the least-delayed sample
in a recent window bounds the offset best, so offset = min(receive − device) over the
window (a sliding minimum), and a sample instant maps to device time + offset.  The
window follows slow drift between the two crystals; a device reset starts afresh.
"""

from __future__ import annotations

from collections import deque

WRAP_US = 1 << 32


class DeviceClock:
    def __init__(self, window: int = 500) -> None:
        self.window = window
        self.restart()

    def restart(self) -> None:
        self._last_us: int | None = None
        self._wraps = 0
        self._n = 0
        self._mins: deque[tuple[int, int]] = deque()  # (index, offset), increasing offset

    def device_ns(self, t_us: int) -> int:
        """Unwrapped device time of ``t_us`` (call in arrival order)."""
        if self._last_us is not None and t_us < self._last_us - WRAP_US // 2:
            self._wraps += 1
        self._last_us = t_us
        return (self._wraps * WRAP_US + t_us) * 1000

    def to_host_ns(self, t_us: int, received_ns: int) -> int:
        """Host time of the device instant ``t_us``, seen arriving at ``received_ns``."""
        device = self.device_ns(t_us)
        offset = received_ns - device
        mins = self._mins
        while mins and mins[-1][1] >= offset:
            mins.pop()
        mins.append((self._n, offset))
        while mins[0][0] <= self._n - self.window:
            mins.popleft()
        self._n += 1
        return device + mins[0][1]
