"""What a soak run must show, checked from what it heard (pure Python; bench_soak.py
is the ROS side).

The runner feeds :class:`SoakLedger` every message's arrival (wall seconds), each
node's diagnostics, each process's resident memory, and each change it makes with
the topics and nodes that change may disturb and for how long (a *cause*). The
ledger cuts the run into windows and reports:

- every periodic topic's rate in each window, against its nominal rate: outside a
  cause's window it must stay within ``RATE_TOLERANCE`` (10 %). Below it, the rate
  counts over the time the machine ran: the time a CPU was frozen (the hypervisor
  took it, measured by a probe per CPU) comes off the window, the longest freeze
  total of any CPU, since no priority keeps a node running on a CPU that is not;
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
    # Per CPU, each time it was frozen: (start, duration) in the arrivals' seconds.
    freezes: dict[int, list[tuple[float, float]]] = field(default_factory=dict)

    def heard(self, topic: str, t_s: float) -> None:
        """An arrival at ``t_s``, no earlier than the last one (a monotonic clock)."""
        self.arrivals.setdefault(topic, []).append(t_s)

    def reported(self, node: str, t_s: float) -> None:
        self.reports.setdefault(node, []).append(t_s)

    def resident(self, process: str, t_s: float, rss_mb: float) -> None:
        self.memory.setdefault(process, []).append((t_s, rss_mb))

    def caused(self, cause: Cause) -> None:
        self.causes.append(cause)

    def froze(self, cpu: int, start_s: float, duration_s: float) -> None:
        self.freezes.setdefault(cpu, []).append((start_s, duration_s))

    def frozen_s(self, start_s: float, end_s: float) -> float:
        """The longest time any one CPU was frozen within [start_s, end_s)."""
        return max((sum(max(0.0, min(end_s, t + d) - max(start_s, t)) for t, d in spans)
                    for spans in self.freezes.values()), default=0.0)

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
            frozen = self.frozen_s(a, b)  # the window's, whichever topic
            for topic, hz in self.nominal_hz.items():
                # Arrivals come in time order: two bisections, not a pass over the run.
                times = self.arrivals.get(topic, [])
                count = bisect.bisect_left(times, b) - bisect.bisect_left(times, a)
                rate = count / self.window_s
                running = count / max(self.window_s - frozen, 1e-9)
                rows.append({"start_s": a, "topic": topic, "rate_hz": rate,
                             "ratio": rate / hz, "frozen_s": frozen,
                             "ratio_running": running / hz,
                             "excused_by": self._excused(a, b, topic=topic)})
        return rows

    @staticmethod
    def off_rate(window: dict) -> bool:
        """Above nominal by the tolerance, or below it over the time the machine ran."""
        return (window["ratio"] > 1.0 + RATE_TOLERANCE
                or window["ratio_running"] < 1.0 - RATE_TOLERANCE)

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
        off_rate = [w for w in windows if not w["excused_by"] and self.off_rate(w)]
        # Those the machine's freezes explain: below the tolerance over the whole window.
        frozen_off = [w for w in windows if not w["excused_by"] and not self.off_rate(w)
                      and w["ratio"] < 1.0 - RATE_TOLERANCE]
        gaps = self.stale_gaps(end_s)
        unexcused = [g for g in gaps if not g["excused_by"]]
        growth = self.memory_growth_mb()
        leaking = {p: g for p, g in growth.items() if g > MEMORY_GROWTH_LIMIT_MB}
        return {
            "windows": len(windows), "windows_excused": sum(1 for w in windows if w["excused_by"]),
            "rates_off": off_rate, "rates_off_but_for_freezes": frozen_off,
            "stale_gaps": gaps, "stale_unexcused": unexcused,
            "memory_growth_mb": growth, "memory_leaking": leaking,
            "frozen_s_by_cpu": {cpu: sum(d for _t, d in spans)
                                for cpu, spans in self.freezes.items()},
            "changes": len(self.causes),
            "passed": bool(windows) and not off_rate and not unexcused and not leaking,
        }

