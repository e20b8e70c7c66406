"""Level calibration: the servo angles that hold the plate level, and the trims that
make them zero (pure Python; the ``level`` executable is the ROS side).

A plate that is not quite level (a hobby rig is often 1–2° off) tilts the ball
towards one side with every servo at its level pulse. A controller with integral
action (``consecutive.<axis>.integral_rate``) learns that tilt and holds the ball at a
setpoint with a constant servo angle θ₀ per axis: the angle at which the plate is
level. Moving θ₀ into the driver's ``servo.trim_us`` makes the level pulse really
level, so the integrator starts from zero and a law without one (the paper's) has no
standing error:

    trim_us' = trim_us + direction · pulse_us_per_rad · θ₀      (servo_map's formula)

:class:`LevelFinder` decides when θ₀ can be read: the ball has stayed within
``band_m`` of a constant reference for ``settle_s``, and the commands are then
averaged over ``average_s`` (leaving the band, or a moved reference, starts over).
The band applies to the error smoothed over ``SMOOTHING_S``: the screen's own noise
(0.5 mm per reading) would otherwise leave a 1 mm band every few samples.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from ballplate_common.validation import positive
from ballplate_driver.servo_map import ServoMap

__all__ = ["SMOOTHING_S", "LevelFinder", "LevelResult", "trims_for_level"]

#: Time constant of the error smoothing the band applies to (s).
SMOOTHING_S = 0.25


@dataclass(frozen=True)
class LevelResult:
    angles_rad: tuple[float, float]   # θ₀, mean servo command while settled
    std_rad: tuple[float, float]      # its sample standard deviation
    samples: int


@dataclass
class LevelFinder:
    band_m: float = 0.001
    settle_s: float = 2.0
    average_s: float = 3.0
    _since: float | None = field(default=None, repr=False)
    _reference: tuple[float, float] | None = field(default=None, repr=False)
    _commands: list[tuple[float, float]] = field(default_factory=list, repr=False)
    _t_first: float | None = field(default=None, repr=False)
    _t_last: float = field(default=0.0, repr=False)
    _smoothed: tuple[float, float, float] | None = field(default=None, repr=False)  # t, ex, ey

    def __post_init__(self) -> None:
        positive("band_m", self.band_m, "m")
        positive("settle_s", self.settle_s, "s")
        positive("average_s", self.average_s, "s")

    def _restart(self) -> None:
        self._since, self._t_first = None, None
        self._commands.clear()

    def feed(self, t: float, position_m: tuple[float, float],
             reference_m: tuple[float, float], command_rad: tuple[float, float]) -> None:
        """One sample at time t (s): ball position, reference and the command sent."""
        if self._reference is not None and any(
                abs(a - b) > 1e-9 for a, b in zip(reference_m, self._reference)):  # noqa: B905
            self._restart()  # the reference moved: not a setpoint hold
        self._reference = tuple(reference_m)
        ex, ey = position_m[0] - reference_m[0], position_m[1] - reference_m[1]
        if self._smoothed is None or t <= self._smoothed[0]:
            self._smoothed = (t, ex, ey)
        else:
            t0, sx, sy = self._smoothed
            a = 1.0 - math.exp(-(t - t0) / SMOOTHING_S)
            self._smoothed = (t, sx + a * (ex - sx), sy + a * (ey - sy))
        if math.hypot(self._smoothed[1], self._smoothed[2]) > self.band_m:
            self._restart()
            return
        if self._since is None:
            self._since = t
        if t - self._since < self.settle_s:
            return
        if self._t_first is None:
            self._t_first = t
        self._t_last = t
        self._commands.append((float(command_rad[0]), float(command_rad[1])))

    @property
    def error_m(self) -> float | None:
        """The smoothed distance of the ball from the setpoint (None before a sample)."""
        return None if self._smoothed is None else math.hypot(*self._smoothed[1:])

    @property
    def averaged_s(self) -> float:
        """How long the commands have been averaged so far (s)."""
        return 0.0 if self._t_first is None else self._t_last - self._t_first

    @property
    def done(self) -> bool:
        return len(self._commands) >= 2 and self.averaged_s >= self.average_s

    def result(self) -> LevelResult:
        """θ₀ and its spread; ValueError before :attr:`done`."""
        if not self.done:
            raise ValueError("the ball has not been held at a setpoint long enough yet")
        n = len(self._commands)
        means, stds = [], []
        for axis in (0, 1):
            v = [c[axis] for c in self._commands]
            m = sum(v) / n
            means.append(m)
            stds.append(math.sqrt(sum((x - m) ** 2 for x in v) / (n - 1)))
        return LevelResult((means[0], means[1]), (stds[0], stds[1]), n)


def trims_for_level(servo: ServoMap, level_angles_rad: tuple[float, float]) -> tuple[float, float]:
    """The ``servo.trim_us`` that makes ``level_angles_rad`` the level pulse."""
    return tuple(servo.trim_us[a] + servo.direction[a] * servo.pulse_us_per_rad[a]
                 * level_angles_rad[a] for a in (0, 1))
