"""An identification experiment's excitation on the controller's commands (pure, no ROS).

``identify --experiment`` (docs/identification.md) publishes ``servo/excitation``: an
angle per servo that the controller adds to every command it sends, clipped to
``u_limit_rad``, as the studies' experiment does (``robustness.record_run``). The
law itself is not told: for the consecutive compensator the excitation is a known
disturbance at the plant's input, which its observer (10) sees through the error only.

An excitation counts only while it is fresh: one older than ``timeout_s`` on the
controller's steady clock adds nothing. So a tool that stops, is killed or loses the
link stops exciting within ``timeout_s``, and the plate is the controller's again.
"""

from __future__ import annotations

import math

__all__ = ["EXCITATION_TIMEOUT_S", "MAX_EXCITATION_RAD", "Excitation"]

#: Five samples at the paper's h = 20 ms: the tool refreshes it every sample.
EXCITATION_TIMEOUT_S = 0.1
#: The largest excitation a tool may ask for (rad): a quarter of the servo's travel.
MAX_EXCITATION_RAD = math.pi / 8


class Excitation:
    """The latest excitation and when it came (steady clock, s)."""

    def __init__(self, timeout_s: float = EXCITATION_TIMEOUT_S) -> None:
        self.timeout_s = timeout_s
        self._value = (0.0, 0.0)
        self._received_s: float | None = None
        self.refused = 0  # messages that were not two finite angles within the maximum

    def receive(self, angles_rad, now_s: float) -> bool:
        """Take a new excitation; a malformed one is refused (counted) and clears the
        last, so a broken tool cannot leave an old excitation in force."""
        ok = (len(angles_rad) == 2 and all(math.isfinite(a) and abs(a) <= MAX_EXCITATION_RAD
                                           for a in angles_rad))
        if not ok:
            self.refused += 1
            self._received_s = None
            return False
        self._value = (float(angles_rad[0]), float(angles_rad[1]))
        self._received_s = now_s
        return True

    def fresh(self, now_s: float) -> bool:
        """Whether an excitation came within ``timeout_s``."""
        return self._received_s is not None and now_s - self._received_s <= self.timeout_s

    def current(self, now_s: float) -> tuple[float, float]:
        """What to add now: the latest excitation while fresh, else nothing."""
        return self._value if self.fresh(now_s) else (0.0, 0.0)

    def added(self, u, limit_rad: float, now_s: float) -> tuple[float, float]:
        """The command ``u`` with the excitation added, clipped to ±``limit_rad``."""
        e = self.current(now_s)
        return (min(max(float(u[0]) + e[0], -limit_rad), limit_rad),
                min(max(float(u[1]) + e[1], -limit_rad), limit_rad))
