"""Where a sample's time goes on its way to the servo: delays from the sample instant.

A rig's loop is sample → driver → controller → driver → device, in two or three
processes. Each node marks the points the sample passes in it on the host's wall
clock (``time.time_ns()``, the clock the driver maps the device's sample instants
onto, docs/interfaces.md), as a delay from the sample's own stamp. Two marks of one
node, or one mark each of two nodes, then say how long each hop took, from the
``/diagnostics`` that both publish (``<mark>_p50_ms``, ``<mark>_p99_ms``):

- the driver: ``sample_to_read`` (the frame read off the port: the device's read, the
  wire and the reader thread's wake-up), ``sample_to_published`` (ball/position
  published), ``sample_to_command_received`` (the answering servo/command taken by
  the driver's callback) and ``sample_to_command`` (its frame written to the port);
- the controller, for each sample it answers: ``sample_to_controller`` (its callback
  entered) and ``sample_to_answered`` (servo/command published).

Pure Python, no ROS.
"""

from __future__ import annotations

import collections
from collections.abc import Iterable

import numpy as np

LATENCY_WINDOW = 10_000  # latency percentiles cover the last this many samples
#: The points a sample passes in the driver, in order: read off the port, published,
#: its answer taken by the callback, that answer written to the port.
DRIVER_MARKS = ("sample_to_read", "sample_to_published", "sample_to_command_received",
                "sample_to_command")
#: The points a sample passes in the controller: its callback entered, its answer
#: published.
CONTROLLER_MARKS = ("sample_to_controller", "sample_to_answered")
#: The loop's marks in the order a sample passes them, with the node that marks each.
LOOP_MARKS = (*(("driver", m) for m in DRIVER_MARKS[:2]),
              *(("controller", m) for m in CONTROLLER_MARKS),
              *(("driver", m) for m in DRIVER_MARKS[2:]))
ENTERED_KEPT = 64  # samples waiting for their answer, at most


def percentiles_ms(name: str, values_ns: Iterable[int]) -> dict[str, str]:
    """``<name>_p50_ms`` and ``<name>_p99_ms`` of delays in ns, as diagnostics values."""
    values = np.fromiter(values_ns, dtype=float)
    if values.size == 0:
        return {f"{name}_p50_ms": "n/a", f"{name}_p99_ms": "n/a"}
    p50, p99 = np.percentile(values, [50, 99]) * 1e-6
    return {f"{name}_p50_ms": f"{p50:.2f}", f"{name}_p99_ms": f"{p99:.2f}"}


class HopMarks:
    """The delays from sample instants to the named marks, the last ``window`` each."""

    def __init__(self, marks: Iterable[str], window: int = LATENCY_WINDOW) -> None:
        self._delays_ns = {m: collections.deque(maxlen=window) for m in marks}

    def mark(self, name: str, sample_ns: int, now_ns: int) -> None:
        """The sample stamped ``sample_ns`` passed ``name`` at ``now_ns`` (same clock)."""
        self._delays_ns[name].append(now_ns - sample_ns)

    def delays_ns(self, name: str) -> list[int]:
        return list(self._delays_ns[name])

    def values(self) -> dict[str, str]:
        """Every mark's p50 and p99 (ms), in the order the marks were named."""
        out: dict[str, str] = {}
        for name, delays in self._delays_ns.items():
            out.update(percentiles_ms(name, delays))
        return out


class AnswerMarks:
    """The controller's marks, for the samples it answers: when each entered, kept
    until its answer is published, then both marked together. A sample dropped or
    superseded while it waited is no hop of the loop (its entry alone would make the
    entry's p99 exceed the answer's)."""

    def __init__(self, kept: int = ENTERED_KEPT) -> None:
        self.marks = HopMarks(CONTROLLER_MARKS)
        self._kept = kept
        self._entered_ns: collections.OrderedDict[int, int] = collections.OrderedDict()

    def entered(self, sample_ns: int, now_ns: int) -> None:
        self._entered_ns[sample_ns] = now_ns
        while len(self._entered_ns) > self._kept:
            self._entered_ns.popitem(last=False)

    def answered(self, sample_ns: int, now_ns: int) -> None:
        entered_ns = self._entered_ns.pop(sample_ns, None)
        if entered_ns is not None:
            self.marks.mark("sample_to_controller", sample_ns, entered_ns)
            self.marks.mark("sample_to_answered", sample_ns, now_ns)

    def values(self) -> dict[str, str]:
        return self.marks.values()
