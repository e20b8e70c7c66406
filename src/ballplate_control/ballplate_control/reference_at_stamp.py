"""The reference at a measurement's own stamp, on the wall clock (pure Python).

The law steps on y(t_k) and y_m(t_k) of one instant (the paper's (11)–(14)).  In
lockstep the reference node publishes y_m(t_k) for the plant's own t_k.  On the wall
clock its timer runs at its own phase against the device's samples, so the latest
reference a sample finds is a fixed 0 to h (plus its transport) old for the whole
run, and the ball follows the path that much behind: 14–24 ms of the circle in the
runs of docs/benchmarks.md ("Where the quiet machine's spread comes from").

:class:`ReferenceAtStamp` keeps the last few references (they are smooth functions of
their stamps) and gives the value at a measurement's stamp:

* a reference of that stamp, or the line between the two around it (error ≤ ⅛·|ÿ_m|·h²,
  3 µm on the paper's circle);
* past the newest, the parabola through the newest three, evaluated at most
  ``MAX_LEAD_PERIODS`` of their spacing ahead (error ≈ |y⃛_m|·lead³: under 1 µm on the
  circle at a 24 ms lead, where the newest reference is off by 1.4 mm; 0.1 mm at the
  rounded square's corners, where ÿ_m steps);
* held at the newest after a step: the parabola through the three before the newest
  must have foretold it within ``SMOOTH_TOLERANCE_M``, else the path jumped (a
  reference node restarted on the wall clock, a second publisher) and a parabola
  through the jump would overshoot it several times over.  Holding is the old
  latest-reference pairing, for the three references the history takes to be smooth
  again.

With ``extrapolate=False`` (ÿ_m, whose rounded-square corners are steps of their own)
it interpolates where it can and holds the newest otherwise.
"""

from __future__ import annotations

from collections import deque

__all__ = ["MAX_LEAD_PERIODS", "SMOOTH_TOLERANCE_M", "ReferenceAtStamp"]

Pair = tuple[float, float]

# How far past the newest reference a parabola is trusted, in reference spacings: the
# newest is at most a period plus its transport old when a sample comes.  A sample
# further ahead (the reference stalled) gets the value this far ahead.
MAX_LEAD_PERIODS = 2.0
# A smooth path's parabola foretells its next reference to well under a micrometre
# (the circle, min_jerk); a rounded-square corner's step in ÿ_m to ½·Δÿ·h², 48 µm at
# the defaults (0.06 m/s into 15 mm corners).  Beyond 0.1 mm the path stepped.
SMOOTH_TOLERANCE_M = 1e-4
_KEPT = 4  # the three of the parabola and the one before, to check it was smooth


def _parabola(points: list[tuple[int, Pair]], t_ns: int) -> Pair:
    """Lagrange's parabola through three (stamp, value) points, the newest last, at
    t_ns.  Times are in s from the newest stamp, so epoch nanoseconds lose no
    precision, and the newest's time is 0."""
    (s0, v0), (s1, v1), (s2, v2) = points
    t0, t1, t = ((stamp - s2) * 1e-9 for stamp in (s0, s1, t_ns))
    w0 = t * (t - t1) / (t0 * (t0 - t1))
    w1 = t * (t - t0) / (t1 * (t1 - t0))
    w2 = (t - t0) * (t - t1) / (t0 * t1)
    return (w0 * v0[0] + w1 * v1[0] + w2 * v2[0], w0 * v0[1] + w1 * v1[1] + w2 * v2[1])


def _line(a: tuple[int, Pair], b: tuple[int, Pair], t_ns: int) -> Pair:
    weight = (t_ns - a[0]) / (b[0] - a[0])
    return (a[1][0] + weight * (b[1][0] - a[1][0]), a[1][1] + weight * (b[1][1] - a[1][1]))


class ReferenceAtStamp:
    """The last references, and their value at any stamp near them.

    Counters (never reset): ``interpolated`` (a stamp within the history),
    ``extrapolated`` (past the newest, on a smooth path), ``held`` (the newest given,
    past it after a step or with fewer than four references; or the oldest, for a
    stamp older than all kept).
    """

    def __init__(self, extrapolate: bool = True) -> None:
        self._extrapolate = extrapolate
        self._recent: deque[tuple[int, Pair]] = deque(maxlen=_KEPT)
        self.interpolated = self.extrapolated = self.held = 0

    def __len__(self) -> int:
        return len(self._recent)

    def add(self, t_ns: int, value: Pair) -> None:
        """A reference; stamps come in order (a repeated one replaces its value)."""
        if self._recent and t_ns <= self._recent[-1][0]:
            self.forget_after(t_ns - 1)
        self._recent.append((t_ns, (value[0], value[1])))

    def forget_after(self, t_ns: int) -> None:
        """Drop the references stamped after t_ns (they belong to a run that ended)."""
        while self._recent and self._recent[-1][0] > t_ns:
            self._recent.pop()

    def clear(self) -> None:
        self._recent.clear()

    def at(self, t_ns: int) -> Pair | None:
        """y_m(t_ns), or None with no reference at all."""
        if not self._recent:
            return None
        newest = self._recent[-1]
        if t_ns <= newest[0]:
            return self._within(t_ns)
        if not (self._extrapolate and self._smooth()):
            self.held += 1
            return newest[1]
        self.extrapolated += 1
        points = list(self._recent)[-3:]
        lead_limit_ns = newest[0] + round(MAX_LEAD_PERIODS * (newest[0] - points[-2][0]))
        return _parabola(points, min(t_ns, lead_limit_ns))

    def _within(self, t_ns: int) -> Pair:
        """The value at a stamp no later than the newest's."""
        points = list(self._recent)
        if t_ns < points[0][0]:
            self.held += 1
            return points[0][1]  # older than all kept: the oldest is the nearest there is
        self.interpolated += 1
        k = next(i for i, (stamp, _) in enumerate(points) if stamp >= t_ns)
        return points[k][1] if points[k][0] == t_ns else _line(points[k - 1], points[k], t_ns)

    def _smooth(self) -> bool:
        """Whether the parabola through the three before the newest foretold it."""
        if len(self._recent) < _KEPT:
            return False
        points = list(self._recent)
        (x, y), (x_seen, y_seen) = _parabola(points[:3], points[3][0]), points[3][1]
        return max(abs(x - x_seen), abs(y - y_seen)) <= SMOOTH_TOLERANCE_M
