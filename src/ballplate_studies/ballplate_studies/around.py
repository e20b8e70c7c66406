"""The plants a fitted rig may be: an uncertainty set centred on a rig file (pure, no ROS).

``identify`` writes a rig file (docs/identification.md): the plant node's parameters of
the fitted rig, the controller's b̂, and under ``/**/identification`` each axis's fitted
values with their 95 % half-intervals. ``tune --around FILE`` tunes on plants drawn
around it instead of Ξ. Each fitted entry is drawn uniformly (the servo's bandwidth
log-uniformly) within a range:

- **the fit's intervals, widened ``margin`` times** (``--margin``, default 3): the fit's
  intervals hold the truth less often than 95 % (docs/identification.md: b's held it on
  14 of 24 axes);
- **both axes' fits**, for what the plant shares between the axes (the linkage gain, the
  servo, the rolling resistance, the dead time): the range is the hull of the two
  axes' widened intervals. Two axes that disagree say more about what is unknown than
  either interval (a servo that trades off against the dead time on one axis). An
  axis whose fit is poorly determined (``identify.poorly_determined``) is left out; if
  both are, the entry is drawn as widely as Ξ draws it, around the file's value;
- **at least the rig file's value ± a floor**: the accuracy the identification bench
  holds the fit to (b within 5 %, the servo's bandwidth and slew within 20 %, the level
  error within 0.2°); an interval narrower than that is not believed;
- **within the fit's own search bounds** (``identify.BOUNDS``; the level error within
  ±2° of the file's value, as wide as Ξ).

The rig file's values are used as they are for what was read off the readings or
stated: the ball, its mass, the screen's step and the dropout rate. The screen noise is
drawn within ±20 % of the file's (the bench's accuracy). The ball starts within
``START_FRACTION`` of the plate's half sizes: the set is for tuning the rig's tracking,
and picking the ball up from far off is the approach path's task, which Ξ's tuning
already covers (from anywhere within 70 %).

Seeding as in Ξ: plant k of seed s uses ``default_rng([s, k])`` only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from pathlib import Path

import numpy as np
import yaml

from ballplate_common.params import node_sections
from ballplate_sim.plant import PlantParams
from ballplate_sim.touchscreen import TouchScreenParams
from ballplate_sim.uncertainty import XI_RANGES, RigVariant
from ballplate_studies.identify import BOUNDS, poorly_determined

__all__ = ["DEFAULT_MARGIN", "RigModel", "read_rig_file", "sample_around"]

DEFAULT_MARGIN = 3.0
#: The floors of the ranges around the rig file's value: relative for the factors,
#: absolute for the level error (rad) and c_rr.
FLOORS = {"linkage_gain": 0.05, "servo_bandwidth": 0.2, "servo_speed": 0.2,
          "level_error_rad": math.radians(0.2), "rolling_resistance": 0.001,
          "dead_time_samples": 0.0}
#: Ξ's spread of the shared entries, for one neither axis determined: (low, high) as
#: factors on the file's value (the linkage, the servo), or outright (c_rr, samples).
XI_SPREAD = {"linkage_gain": (0.7, 1.3), "servo_bandwidth": (0.5, 2.0),
             "servo_speed": (2 / 3, 4 / 3), "rolling_resistance": XI_RANGES["rolling_resistance"],
             "dead_time_samples": XI_RANGES["extra_delay_samples"]}
NOISE_SPREAD = 0.2
START_FRACTION = 0.2
LEVEL_CAP_RAD = math.radians(2.0)
#: The longest dead time the studies' delay line is drawn with (samples).
MAX_DEAD_TIME_SAMPLES = 5
#: The entries drawn as factors on the nominal rig (the fit's units).
FACTORS = ("linkage_gain", "servo_bandwidth", "servo_speed")
SHARED = (*FACTORS, "rolling_resistance", "dead_time_samples")
_FITTED = (*SHARED, "level_error_rad")


@dataclass(frozen=True)
class RigModel:
    """A rig file read back: the fitted rig, and each axis's fit (value, 95 %
    half-interval) of every entry of ``_FITTED``, in the fit's units (the factors are
    on the nominal rig, with the ball as stated)."""

    plant: PlantParams
    screen: TouchScreenParams
    level_error_rad: tuple[float, float]
    rolling_resistance: float
    dead_time_samples: int
    dropout_rate: float
    b_hat: float
    fits: dict[str, tuple[tuple[float, float], tuple[float, float]]]
    source: str

    def centre(self, name: str) -> float:
        """The rig file's value of a shared entry, in the fit's units."""
        nominal = PlantParams()
        return {"linkage_gain": self.plant.servo_arm_m / nominal.servo_arm_m,
                "servo_bandwidth": self.plant.servo_bandwidth_rad_s
                / nominal.servo_bandwidth_rad_s,
                "servo_speed": nominal.servo_speed_s_per_60deg
                / self.plant.servo_speed_s_per_60deg,
                "rolling_resistance": self.rolling_resistance,
                "dead_time_samples": float(self.dead_time_samples)}[name]

    def fitted_variant(self, seed: int = 1) -> RigVariant:
        """The fitted rig itself, the ball at the centre: where ``tune --around``
        checks a jitter limit (a lab's rig is its nominal rig)."""
        return RigVariant(index=0, plant=self.plant, screen=self.screen,
                          level_error_rad=self.level_error_rad,
                          rolling_resistance=self.rolling_resistance,
                          extra_delay_samples=self.dead_time_samples,
                          dropout_rate=self.dropout_rate, initial_position_m=(0.0, 0.0),
                          screen_seed=seed, dropout_seed=seed,
                          factors=(("fitted", Path(self.source).name),))

    def shared_range(self, name: str, margin: float) -> tuple[float, float]:
        """(low, high) of a shared entry: the module docstring's rules."""
        values, halves = self.fits[name]
        c = self.centre(name)
        known = [(v, h) for v, h in zip(values, halves, strict=True)
                 if not poorly_determined(name, v, h)]
        if not known:
            low, high = XI_SPREAD[name]
            return (c * low, c * high) if name in FACTORS else (float(low), float(high))
        floor = FLOORS[name] * (c if name in FACTORS else 1.0)
        low = min(min(v - margin * h for v, h in known), c - floor)
        high = max(max(v + margin * h for v, h in known), c + floor)
        bound_low, bound_high = BOUNDS[name]
        return max(low, bound_low), min(high, bound_high)

    def level_range(self, axis: int, margin: float) -> tuple[float, float]:
        """(low, high) of one axis's level error (rad)."""
        (values, halves), c = self.fits["level_error_rad"], self.level_error_rad[axis]
        half = max(margin * halves[axis], abs(values[axis] - c), FLOORS["level_error_rad"])
        half = min(half, LEVEL_CAP_RAD)
        return c - half, c + half

    def dead_times(self, margin: float) -> list[int]:
        """The whole samples of dead time the set draws from."""
        low, high = self.shared_range("dead_time_samples", margin)
        return list(range(max(0, round(low)), min(MAX_DEAD_TIME_SAMPLES, round(high)) + 1))


def _section(data: dict, node: str, source: str) -> dict:
    for params in node_sections(data, node):
        return params
    raise ValueError(f"{source}: no /**/{node} section: not a rig file of `identify` "
                     "(docs/identification.md)")


def _pair(record: dict, name: str, source: str) -> tuple[tuple[float, float], tuple[float, float]]:
    """((x value, y value), (x half, y half)) of a fitted entry."""
    try:
        values = [record[f"{axis}.{name}"] for axis in "xy"]
        out = tuple(tuple(float(v[i]) for v in values) for i in (0, 1))
    except (KeyError, TypeError, IndexError, ValueError) as exc:
        raise ValueError(f"{source}: identification.{{x,y}}.{name} must be [value, "
                         f"half-interval] ({exc})") from None
    if not all(math.isfinite(v) for pair in out for v in pair):
        raise ValueError(f"{source}: identification.{{x,y}}.{name} is not finite")
    return out  # type: ignore[return-value]


def _plant(section: dict, source: str) -> tuple[PlantParams, TouchScreenParams]:
    names = {f.name for f in fields(PlantParams)}
    screen_names = {f.name for f in fields(TouchScreenParams)}
    plant_values = {k: v for k, v in section.items() if k in names}
    screen_values = {k[len("screen."):]: tuple(v) if isinstance(v, list) else v
                     for k, v in section.items() if k.startswith("screen.")
                     and k[len("screen."):] in screen_names}
    try:
        return PlantParams(**plant_values), TouchScreenParams(**screen_values)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{source}: the plant section: {exc}") from None


def read_rig_file(path: str | Path) -> RigModel:
    """The rig file ``identify`` wrote (ValueError naming the file and what is wrong)."""
    source = str(path)
    try:
        data = yaml.safe_load(Path(path).read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ValueError(f"{source}: cannot read it: {exc}") from None
    if not isinstance(data, dict):
        raise ValueError(f"{source}: not a ROS parameters file")
    plant_section = _section(data, "plant", source)
    record = _section(data, "identification", source)
    plant, screen = _plant(plant_section, source)
    fits = {name: _pair(record, name, source) for name in _FITTED}
    level = plant_section.get("level_error_rad", [0.0, 0.0])
    try:
        b_hat = float(_section(data, "controller", source)["b_hat"])
        dead_time = int(record["dead_time_samples"])
        dropout = float(record["dropout_rate"])
        model = RigModel(plant, screen, (float(level[0]), float(level[1])),
                         float(plant_section.get("rolling_resistance", 0.0)), dead_time,
                         dropout, b_hat, fits, source)
    except (KeyError, TypeError, IndexError, ValueError) as exc:
        raise ValueError(f"{source}: b_hat, dead_time_samples, dropout_rate and "
                         f"level_error_rad must be numbers ({exc})") from None
    if not (0 <= dead_time <= MAX_DEAD_TIME_SAMPLES and 0.0 <= dropout < 1.0 and b_hat > 0):
        raise ValueError(f"{source}: dead time {dead_time} samples, dropout rate {dropout:g} "
                         f"or b_hat {b_hat:g} out of range")
    return model


def _draw(model: RigModel, margin: float, seed: int, k: int) -> RigVariant:
    # The order of the draws is fixed: changing it changes every sample.
    rng = np.random.default_rng([seed, k])

    def draw(name: str) -> float:
        low, high = model.shared_range(name, margin)
        if name == "servo_bandwidth":
            return float(math.exp(rng.uniform(math.log(low), math.log(high))))
        return float(rng.uniform(low, high))

    # Factors on the nominal rig, as the fit has them; the plant scales the file's.
    linkage, bandwidth, speed = (draw(n) / model.centre(n) for n in FACTORS)
    crr = draw("rolling_resistance")
    level = tuple(float(rng.uniform(*model.level_range(a, margin))) for a in (0, 1))
    delay = int(rng.choice(model.dead_times(margin)))
    noise = model.screen.noise_std_m * float(rng.uniform(1 - NOISE_SPREAD, 1 + NOISE_SPREAD))
    start = rng.uniform(-START_FRACTION, START_FRACTION, size=2)
    screen_seed, dropout_seed = (int(s) for s in rng.integers(0, 2**31 - 1, size=2))
    plant = model.plant.scaled(linkage_gain=linkage, servo_bandwidth=bandwidth,
                               servo_speed=speed)
    half = plant.plate_half_size_m
    factors = (("around", Path(model.source).name), ("linkage ×", round(linkage, 3)),
               ("servo bandwidth ×", round(bandwidth, 3)), ("slew ×", round(speed, 3)),
               ("level error x, y (°)", f"{math.degrees(level[0]):+.2f}, "
                                        f"{math.degrees(level[1]):+.2f}"),
               ("c_rr", round(crr, 4)), ("extra delay (samples)", delay),
               ("noise (mm)", round(noise * 1e3, 2)),
               ("start (mm)", f"{start[0] * half[0] * 1e3:+.0f}, {start[1] * half[1] * 1e3:+.0f}"))
    return RigVariant(
        index=k, plant=plant, screen=replace(model.screen, noise_std_m=noise),
        level_error_rad=level, rolling_resistance=crr,
        extra_delay_samples=delay, dropout_rate=model.dropout_rate,
        initial_position_m=(float(start[0] * half[0]), float(start[1] * half[1])),
        screen_seed=screen_seed, dropout_seed=dropout_seed, factors=factors)


def sample_around(model: RigModel, seed: int, n: int,
                  margin: float = DEFAULT_MARGIN) -> list[RigVariant]:
    """Plants 0 … n − 1 of the set around ``model`` drawn with ``seed``."""
    if n < 0:
        raise ValueError(f"n = {n} must be ≥ 0")
    if not (math.isfinite(margin) and margin >= 0):
        raise ValueError(f"the margin must be a number ≥ 0, got {margin!r}")
    return [_draw(model, margin, int(seed), k) for k in range(n)]
