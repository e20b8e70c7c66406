"""The sample instants a wall-clock reference owes (pure Python; the ``reference``
node is the ROS side).

On the wall clock the reference runs a timer at h. A timer callback on a busy
machine comes late, sometimes by several periods (89 ms seen beside the test
suite's other work), and stamping each sample with the callback's own time then
leaves a gap in the reference stream: measurements in it have no reference within
a period, and the metrics leave them out. The samples belong on the grid
t_k = t_0 + k·h instead, as in sim time (stamped exactly t_k): y_m(t_k) is a function
of t_k alone, whenever it is computed. :class:`SampleGrid` says, at each callback,
which grid instants are due: the one nearest now and any the late callback skipped,
up to ``max_catch_up``; after a longer stall the rest are given up and counted
(``skipped``), since a burst of a stale second of references helps no controller.
"""

from __future__ import annotations

__all__ = ["SampleGrid"]


class SampleGrid:
    """Grid instants t_k = t_0 + k·h (integer ns), t_0 the first call's time."""

    def __init__(self, h_ns: int, max_catch_up: int) -> None:
        if h_ns <= 0 or max_catch_up < 1:
            raise ValueError("SampleGrid needs h_ns > 0 and max_catch_up ≥ 1")
        self.h_ns = h_ns
        self.max_catch_up = max_catch_up
        self.origin_ns: int | None = None
        self._last_k = 0
        self.skipped = 0  # grid instants given up after stalls longer than the catch-up
        self.caught_up = 0  # grid instants published late, by a later callback
        self.clock_set_back = 0  # new grids begun because the wall clock went back

    def due(self, now_ns: int) -> list[int]:
        """The grid instants to publish at ``now_ns``, oldest first.

        A callback within half a period of instant k is k's, early or late, so the
        timer's own jitter never moves a sample to the next instant.
        """
        if self.origin_ns is None:
            self.origin_ns = now_ns
            return [now_ns]
        k_now = (now_ns - self.origin_ns + self.h_ns // 2) // self.h_ns
        if k_now < self._last_k - 1:
            # The wall clock was set back (by more than a period's jitter): a new
            # grid from now, rather than silence until the clock gets back here.
            self.clock_set_back += 1
            self.origin_ns, self._last_k = now_ns, 0
            return [now_ns]
        if k_now <= self._last_k:
            return []  # this instant was published already (a callback came early)
        # At most max_catch_up instants, the newest; the older ones are given up.
        first = max(self._last_k + 1, k_now - self.max_catch_up + 1)
        self.skipped += first - (self._last_k + 1)
        self.caught_up += k_now - first  # all but the newest are late
        self._last_k = k_now
        return [self.origin_ns + k * self.h_ns for k in range(first, k_now + 1)]

    def restart(self) -> None:
        """Start a new grid at the next call (the trajectory's origin moved)."""
        self.origin_ns = None
        self._last_k = 0
