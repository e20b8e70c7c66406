"""The identification experiment on a running rig, as a pure state machine (no ROS).

``identify`` without ``--from-bag`` (``ballplate_bringup.identify``) feeds it the ball
readings and the reference it hears, and asks it, at each of its ticks, what
excitation to publish on ``servo/excitation`` (``ballplate_control.excitation``):

1. **waiting**: the ball must be held by the controller within ``hold_band_m`` of the
   reference for ``hold_s`` before anything is recorded or excited; past
   ``wait_timeout_s`` the experiment is refused (a ball not on the plate, or not under
   control). Then it is **ready**, until the tool calls ``start``.
2. **exciting**: the random binary excitation of the studies' experiment
   (``identify.prbs``: the same signal the bench fits) for ``duration_s``, while the
   reference leads the ball along the experiment's path. A ball that strays more than
   ``abort_band_m`` from the reference, or that the screen has not seen for
   ``LOST_S``, ends it at once: the excitation stops and the controller has the plate
   to itself.
3. **done**, **refused** or **aborted**: nothing more is excited.
"""

from __future__ import annotations

import math
from enum import Enum

from ballplate_studies.identify import EXPERIMENT_AMPLITUDE_RAD, prbs

__all__ = ["Experiment", "Phase"]

ZERO = (0.0, 0.0)
#: No reading for this long while exciting: the ball may be off the plate. Longer
#: than the controller's lost-ball timeout (0.2 s): a loaded host can stall the link
#: that long and the controller then levels the plate by itself.
LOST_S = 1.0


class Phase(Enum):
    WAITING = "waiting"
    READY = "ready"
    EXCITING = "exciting"
    DONE = "done"
    REFUSED = "refused"
    ABORTED = "aborted"


class Experiment:
    """Feed ``reading`` and ``reference``; ``tick(now_s)`` gives the excitation."""

    def __init__(self, duration_s: float, h: float,
                 amplitude_rad: float = EXPERIMENT_AMPLITUDE_RAD, seed: int = 3,
                 hold_band_m: float = 0.015, hold_s: float = 1.0, abort_band_m: float = 0.05,
                 wait_timeout_s: float = 30.0) -> None:
        for name, value in (("duration_s", duration_s), ("h", h), ("hold_band_m", hold_band_m),
                            ("abort_band_m", abort_band_m), ("wait_timeout_s", wait_timeout_s)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a number > 0, got {value!r}")
        self.signal = prbs(seed, duration_s, h, amplitude_rad)
        self.duration_s, self.h = duration_s, h
        self.hold_band_m, self.hold_s = hold_band_m, hold_s
        self.abort_band_m, self.wait_timeout_s = abort_band_m, wait_timeout_s
        self.phase = Phase.WAITING
        self.why = ""
        self._reference: tuple[float, float] | None = None
        self._distance_m: float | None = None
        self._held_since: float | None = None
        self._last_reading: float | None = None
        self._first_tick: float | None = None
        self._started: float | None = None

    @property
    def distance_m(self) -> float | None:
        """The ball's distance from the reference at the last reading (None: none yet)."""
        return self._distance_m

    def elapsed_s(self, now_s: float) -> float:
        """Seconds of excitation so far."""
        return 0.0 if self._started is None else min(now_s - self._started, self.duration_s)

    def reference(self, position_m) -> None:
        self._reference = (float(position_m[0]), float(position_m[1]))

    def reading(self, position_m, now_s: float) -> None:
        """A ball reading (the screen reports none while the ball is off it)."""
        if self._reference is None:
            return
        d = math.dist(position_m, self._reference)
        self._distance_m, self._last_reading = d, now_s
        if self.phase is Phase.WAITING:
            if d > self.hold_band_m:
                self._held_since = None
            elif self._held_since is None:
                self._held_since = now_s
        elif self.phase is Phase.EXCITING and d > self.abort_band_m:
            self.phase = Phase.ABORTED
            self.why = (f"the ball strayed {d * 1e3:.0f} mm from the reference "
                        f"(more than {self.abort_band_m * 1e3:g} mm)")

    def tick(self, now_s: float) -> tuple[float, float]:
        """The excitation to publish now (rad per servo)."""
        if self._first_tick is None:
            self._first_tick = now_s
        if self.phase is Phase.WAITING:
            self._wait(now_s)
        if self.phase is Phase.EXCITING and now_s - self._last_reading > LOST_S:
            self.phase = Phase.ABORTED
            self.why = f"no ball reading for {now_s - self._last_reading:.1f} s"
        if self.phase is not Phase.EXCITING:
            return ZERO
        k = round((now_s - self._started) / self.h)
        if k >= len(self.signal):
            self.phase = Phase.DONE
            return ZERO
        return float(self.signal[k, 0]), float(self.signal[k, 1])

    def _wait(self, now_s: float) -> None:
        if self._held_since is not None and now_s - self._held_since >= self.hold_s:
            self.phase = Phase.READY
        elif now_s - self._first_tick > self.wait_timeout_s:
            self.phase = Phase.REFUSED
            where = ("no ball reading" if self._distance_m is None else
                     f"the ball {self._distance_m * 1e3:.0f} mm from the reference")
            self.why = (f"the ball was not held within {self.hold_band_m * 1e3:g} mm of the "
                        f"reference for {self.hold_s:g} s in {self.wait_timeout_s:g} s "
                        f"({where}): put it on the plate and let the controller hold it")

    def start(self, now_s: float) -> None:
        """From ready: the excitation begins now."""
        if self.phase is not Phase.READY:
            raise RuntimeError(f"the experiment is {self.phase.value}, not ready")
        self.phase, self._started, self._last_reading = Phase.EXCITING, now_s, now_s

    def stop(self) -> None:
        """Ctrl-C: nothing more is excited."""
        if self.phase in (Phase.WAITING, Phase.READY, Phase.EXCITING):
            self.phase, self.why = Phase.ABORTED, "stopped"
