"""Servo arm angle (rad) ↔ pulse width (µs), per servo; pure Python.

    pulse_us = center_pulse_us + trim_us + direction · pulse_us_per_rad · θ

clipped to the angle limit (the same clip the firmware applies to pulses) and to a
slew limit relative to the pulse sent before.  ``to_angles`` inverts it for what
the device reports as applied.  Index 0 is servo_x, 1 is servo_y.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ballplate_common.validation import direction, float_tuple, positive

Pair = tuple[float, float]


@dataclass(frozen=True)
class ServoMap:
    center_pulse_us: Pair = (1500.0, 1500.0)
    trim_us: Pair = (0.0, 0.0)
    direction: tuple[int, int] = (1, 1)
    pulse_us_per_rad: Pair = (500.0 / (math.pi / 4), 500.0 / (math.pi / 4))
    angle_limit_rad: float = math.pi / 4
    slew_rad_s: float = 13.0  # HS-8330SH no-load speed, 0.08 s/60°

    def __post_init__(self) -> None:
        for name in ("center_pulse_us", "trim_us", "pulse_us_per_rad"):
            object.__setattr__(self, name, float_tuple(name, getattr(self, name), 2))
        object.__setattr__(self, "direction", tuple(
            direction(d, f"direction[{i}]") for i, d in enumerate(self.direction)))
        if len(self.direction) != 2:
            raise ValueError(f"direction must have 2 entries, got {list(self.direction)}")
        for i, g in enumerate(self.pulse_us_per_rad):
            positive(f"pulse_us_per_rad[{i}]", g)
        positive("angle_limit_rad", self.angle_limit_rad)
        positive("slew_rad_s", self.slew_rad_s)
        for axis in (0, 1):
            lo, hi = self.limits_us(axis)
            if not 500 <= lo < hi <= 2500:
                raise ValueError(f"servo {'xy'[axis]}: the angle limit maps to {lo}..{hi} µs, "
                                 "outside the 500..2500 µs a servo accepts")

    def level_pulse_us(self, axis: int) -> int:
        return round(self.center_pulse_us[axis] + self.trim_us[axis])

    def limits_us(self, axis: int) -> tuple[int, int]:
        span = self.angle_limit_rad * self.pulse_us_per_rad[axis]
        level = self.center_pulse_us[axis] + self.trim_us[axis]
        return math.ceil(level - span), math.floor(level + span)

    def slew_us_per_s(self, axis: int) -> int:
        return max(1, round(self.slew_rad_s * self.pulse_us_per_rad[axis]))

    def to_pulses(self, angles_rad: Pair, previous_us: tuple[int, int] | None,
                  dt_s: float) -> tuple[int, int]:
        """Pulses for two finite angles; ValueError for a non-finite one."""
        out = []
        for axis in (0, 1):
            theta = angles_rad[axis]
            if not math.isfinite(theta):
                raise ValueError(f"servo {'xy'[axis]} angle is {theta}")
            pulse = (self.center_pulse_us[axis] + self.trim_us[axis]
                     + self.direction[axis] * self.pulse_us_per_rad[axis] * theta)
            lo, hi = self.limits_us(axis)
            pulse = min(max(pulse, lo), hi)
            if previous_us is not None:
                step = self.slew_us_per_s(axis) * dt_s
                pulse = min(max(pulse, previous_us[axis] - step), previous_us[axis] + step)
            out.append(round(pulse))
        return out[0], out[1]

    def to_angles(self, pulses_us: tuple[int, int]) -> Pair:
        return tuple(
            (pulses_us[a] - self.center_pulse_us[a] - self.trim_us[a])
            / (self.direction[a] * self.pulse_us_per_rad[a]) for a in (0, 1))
