"""What a soak run must show, checked from what it heard (pure Python; bench_soak.py
is the ROS side).

The runner feeds :class:`SoakLedger` every message's arrival (wall seconds), each
node's diagnostics, each process's resident memory, and each change it makes with
the topics and nodes that change may disturb and for how long (a *cause*). The
ledger cuts the run into windows and reports:

- every periodic topic's rate in each window, against its nominal rate: outside a
  cause's window it must stay within ``RATE_TOLERANCE`` (10 %);
- every node's diagnostics: no gap longer than ``STALE_AFTER_S`` without a cause;
- every process's memory: the growth from the run's second quarter to its last,
  which must stay under ``MEMORY_GROWTH_LIMIT_MB`` (a leak grows with the run; the
  first quarter is left out, as Python and DDS warm up there).
"""

from __future__ import annotations

import bisect
import itertools
import statistics
from dataclasses import dataclass, field

RATE_TOLERANCE = 0.10
STALE_AFTER_S = 3.0  # the nodes report at 1 Hz or faster
MEMORY_GROWTH_LIMIT_MB = 20.0


@dataclass(frozen=True)
class Cause:
    """A change the run made, and what it may disturb from ``start_s`` to ``end_s``."""

    what: str
    start_s: float
    end_s: float
    topics: frozenset[str] = frozenset()
    nodes: frozenset[str] = frozenset()

    def covers(self, start_s: float, end_s: float) -> bool:
        return self.start_s < end_s and start_s < self.end_s


@dataclass
class SoakLedger:
    """Arrivals, reports and memory of one soak run, and what they add up to."""

    nominal_hz: dict[str, float]
    nodes: tuple[str, ...]
    window_s: float = 5.0
    warm_up_s: float = 5.0
    arrivals: dict[str, list[float]] = field(default_factory=dict)
    reports: dict[str, list[float]] = field(default_factory=dict)
    memory: dict[str, list[tuple[float, float]]] = field(default_factory=dict)
    causes: list[Cause] = field(default_factory=list)

    def heard(self, topic: str, t_s: float) -> None:
        """An arrival at ``t_s``, no earlier than the last one (a monotonic clock)."""
        self.arrivals.setdefault(topic, []).append(t_s)

    def reported(self, node: str, t_s: float) -> None:
        self.reports.setdefault(node, []).append(t_s)

    def resident(self, process: str, t_s: float, rss_mb: float) -> None:
        self.memory.setdefault(process, []).append((t_s, rss_mb))

    def caused(self, cause: Cause) -> None:
        self.causes.append(cause)

    def _excused(self, start_s: float, end_s: float, topic: str = "", node: str = "") -> str:
        for c in self.causes:
            if c.covers(start_s, end_s) and (topic in c.topics or node in c.nodes):
                return c.what
        return ""

    def rate_windows(self, end_s: float) -> list[dict]:
        """Per window and topic: the rate, its ratio to nominal, and any excuse."""
        rows = []
        n = int((end_s - self.warm_up_s) // self.window_s)
        for i in range(n):
            a = self.warm_up_s + i * self.window_s
            b = a + self.window_s
            for topic, hz in self.nominal_hz.items():
                # Arrivals come in time order: two bisections, not a pass over the run.
                times = self.arrivals.get(topic, [])
                count = bisect.bisect_left(times, b) - bisect.bisect_left(times, a)
                rate = count / self.window_s
                rows.append({"start_s": a, "topic": topic, "rate_hz": rate,
                             "ratio": rate / hz, "excused_by": self._excused(a, b, topic=topic)})
        return rows

    def stale_gaps(self, end_s: float) -> list[dict]:
        """Every gap in a node's diagnostics longer than ``STALE_AFTER_S``."""
        gaps = []
        for node in self.nodes:
            times = [self.warm_up_s, *[t for t in self.reports.get(node, ())
                                       if t >= self.warm_up_s], end_s]
            for a, b in itertools.pairwise(times):
                if b - a > STALE_AFTER_S:
                    gaps.append({"node": node, "from_s": a, "to_s": b,
                                 "excused_by": self._excused(a, b, node=node)})
        return gaps

    def memory_growth_mb(self) -> dict[str, float]:
        """Per process: median RSS of the last quarter minus that of the second."""
        growth = {}
        for process, samples in self.memory.items():
            if len(samples) < 8:
                continue
            q = len(samples) // 4
            second = [m for _t, m in samples[q:2 * q]]
            last = [m for _t, m in samples[3 * q:]]
            growth[process] = statistics.median(last) - statistics.median(second)
        return growth

    def verdict(self, end_s: float) -> dict:
        """Everything the run must show, and whether it did."""
        windows = self.rate_windows(end_s)
        off_rate = [w for w in windows if not w["excused_by"]
                    and abs(w["ratio"] - 1.0) > RATE_TOLERANCE]
        gaps = self.stale_gaps(end_s)
        unexcused = [g for g in gaps if not g["excused_by"]]
        growth = self.memory_growth_mb()
        leaking = {p: g for p, g in growth.items() if g > MEMORY_GROWTH_LIMIT_MB}
        return {
            "windows": len(windows), "windows_excused": sum(1 for w in windows if w["excused_by"]),
            "rates_off": off_rate, "stale_gaps": gaps, "stale_unexcused": unexcused,
            "memory_growth_mb": growth, "memory_leaking": leaking,
            "changes": len(self.causes),
            "passed": bool(windows) and not off_rate and not unexcused and not leaking,
        }

