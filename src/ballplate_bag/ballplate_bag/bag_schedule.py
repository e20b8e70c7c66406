"""When ``play`` sends each message of a bag: ``--start-offset``, ``--rate``, ``--loop``.

Pure timing, no ROS: ``play`` feeds it the monotonic clock and publishes what is due.

- ``from_start_offset`` keeps the messages logged at least ``--start-offset`` s after
  the bag's first message (on any topic, played or not).
- ``PassClock`` times one pass through the messages to play, in play order: message
  *i* is due ``(log_i - log_0) / rate`` after the pass started, where ``log_0`` is the
  first message played (so play starts at once, whatever the offset skipped).  With
  ``--loop`` a new pass starts when the previous one ended, from the first message again.
- ``timeline`` is what a ``PassClock`` gives on a clock where nothing is late.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol


class _Logged(Protocol):
    log_time_ns: int


def from_start_offset(messages: list[_Logged], bag_start_ns: int,
                      start_offset_s: float) -> list[_Logged]:
    """The messages logged ``start_offset_s`` or more after ``bag_start_ns``."""
    t_first = bag_start_ns + round(start_offset_s * 1e9)
    return [m for m in messages if m.log_time_ns >= t_first]


class PassClock:
    """Due times of the messages of the current pass, on the caller's monotonic clock.

    ``start(now)`` begins a pass (False when there is none left: after the first
    without ``loop``); ``due_ns(i)`` is when message *i* of it goes out; ``hold``
    moves the rest of the pass later by a wait the bag does not know about (a
    lockstep answer), so the bag's spacing resumes after it.
    """

    def __init__(self, log_times_ns: Sequence[int], rate: float, loop: bool = False):
        if not log_times_ns:
            raise ValueError("PassClock needs at least one message")
        if rate <= 0:
            raise ValueError(f"rate must be > 0, not {rate}")
        self.log_times_ns = list(log_times_ns)
        self.rate = rate
        self.loop = loop
        self.t0_bag_ns = self.log_times_ns[0]  # every pass replays from the same message
        self.t0_wall_ns = 0
        self.passes_started = 0

    def start(self, now_ns: int) -> bool:
        if self.passes_started and not self.loop:
            return False
        self.passes_started += 1
        self.t0_wall_ns = now_ns
        return True

    def due_ns(self, index: int) -> int:
        return self.t0_wall_ns + round((self.log_times_ns[index] - self.t0_bag_ns) / self.rate)

    def bag_time_ns(self, now_ns: int) -> float:
        """The bag time the pass has reached at ``now_ns`` (what a synthetic /clock says)."""
        return self.t0_bag_ns + (now_ns - self.t0_wall_ns) * self.rate

    def hold(self, waited_ns: int) -> None:
        self.t0_wall_ns += waited_ns


def timeline(clock: PassClock, passes: int = 1) -> list[tuple[int, int, int]]:
    """(pass, message index, ns after play began) at which each message goes out, for
    the first ``passes`` passes of a fresh ``clock``, when sending takes no time and
    nothing waits.

    A message is sent at its due time or, if the one before went out later (play
    order is not always log-time order), right after that one: ``play`` sends them
    in sequence, and starts a pass once the previous one is sent.
    """
    now, sent = 0, []
    while clock.passes_started < passes and clock.start(now):
        for i in range(len(clock.log_times_ns)):
            now = max(now, clock.due_ns(i))
            sent.append((clock.passes_started - 1, i, now))
    return sent
