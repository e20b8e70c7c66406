"""Device clock (u32 µs, wrapping) → host time (ns); pure Python.

Each sample arrives some transport delay after its instant; the least-delayed sample
in a recent window bounds the offset best, so the target offset = min(receive −
device) over the window (a sliding minimum), and a sample instant maps to device time
+ offset.  The window follows slow drift between the two crystals; a device reset
starts afresh.

The target steps whenever a less-delayed sample arrives or the least-delayed one
leaves the window; on a loaded host such a step can be a tenth of a millisecond or
more, and the mapped sample times would jump by it.  So after the first ``settle``
samples (while the estimate is still settling it follows the target at once) the
offset in use moves towards the target by at most ``max_slew_ppm`` of the device time
between samples: mapped periods then stay within that of the device's own, which
covers the drift of two crystals (≤ 100 ppm) several times over.
"""

from __future__ import annotations

from collections import deque

WRAP_US = 1 << 32


class DeviceClock:
    def __init__(self, window: int = 500, settle: int = 50,
                 max_slew_ppm: float = 1000.0) -> None:
        self.window = window
        self.settle = settle
        self.max_slew_ppm = max_slew_ppm
        self.restart()

    def restart(self) -> None:
        self._last_us: int | None = None
        self._wraps = 0
        self._n = 0
        self._mins: deque[tuple[int, int]] = deque()  # (index, offset), increasing offset
        # The offset in use, in integer ns: host times count from the epoch (~1.8e18
        # ns), where a float resolves only 256 ns and would break the slew bound.
        self._offset_ns: int | None = None
        self._last_device_ns: int | None = None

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
        target = mins[0][1]
        if self._offset_ns is None or self._n < self.settle:
            self._offset_ns = target
        else:
            step = int(self.max_slew_ppm * 1e-6 * max(device - self._last_device_ns, 0))
            self._offset_ns = min(max(target, self._offset_ns - step), self._offset_ns + step)
        self._last_device_ns = device
        self._n += 1
        return device + self._offset_ns
