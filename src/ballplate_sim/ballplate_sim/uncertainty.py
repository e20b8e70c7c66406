"""The uncertainty set Ξ of the robustness study: what a built rig may differ by.

The paper's claim (§II, Statement) is that one fixed gain set keeps the error bounded
for every plant in a compact uncertainty set. Ξ makes that set concrete for this rig
(docs/benchmarks.md, "Robustness over Ξ"); every entry is drawn independently per
plant, uniformly unless the table says otherwise:

==========================  ==============================  ==============================
entry                       range                           enters as
==========================  ==============================  ==============================
ball                        solid or hollow (½ each)        k = 5/7 or 3/5 in (30a)–(30b)
ball mass                   × 0.5 … 2 (log-uniform)         PlantParams.ball_mass_kg
linkage gain r_arm/L        × 0.7 … 1.3                     PlantParams.servo_arm_m
plate level error           ±2° per axis                    Plant(level_error_rad=…)
servo bandwidth             × 0.5 … 2 (log-uniform)         PlantParams.servo_bandwidth_rad_s
servo slew (no-load speed)  × 0.5 … 1                       PlantParams.servo_speed_…
extra delay                 0, 1 or 2 samples               the loop delays the command
screen noise                0.5 … 2 mm std                  TouchScreenParams.noise_std_m
screen quantisation         native (0.36 mm) … 1 mm         TouchScreenParams.counts_per_m
contact dropouts            0 … 5 % of samples start one,   the loop drops the measurement
                            1–3 samples long (≤ 60 ms)
rolling resistance c_rr     0 … 0.004                       Plant(rolling_resistance=…)
ball start                  anywhere within 70 % of the     the loop's initial position
                            plate's half sizes, at rest
==========================  ==============================  ==============================

Cross-axis coupling (30a)–(30d) is always on (fidelity ``full``).

Seeding: plant k of the sample drawn with seed s uses only the generator
``default_rng([s, k])``, so a plant does not depend on how many are drawn (rows are
independent of N), and two seeds give two disjoint samples (the tuner's training and
test samples). Pure: numpy only.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from ballplate_sim.plant import PlantParams
from ballplate_sim.touchscreen import TouchScreenParams

__all__ = ["XI_RANGES", "Dropouts", "RigVariant", "nominal_variant", "sample_xi"]

#: The ranges of the table above, for reports and tests.
XI_RANGES = {
    "ball_mass": (0.5, 2.0),
    "linkage_gain": (0.7, 1.3),
    "level_error_deg": (-2.0, 2.0),
    "servo_bandwidth": (0.5, 2.0),
    "servo_speed": (0.5, 1.0),
    "extra_delay_samples": (0, 2),
    "noise_mm": (0.5, 2.0),
    "quantisation_mm": (None, 1.0),  # lower end: the screen's native step
    "dropout_rate": (0.0, 0.05),
    "rolling_resistance": (0.0, 0.004),
    "start_fraction": (-0.7, 0.7),
}
#: Longest contact dropout (samples): well inside the controllers' 0.2 s lost timeout.
MAX_DROPOUT_SAMPLES = 3


@dataclass(frozen=True)
class RigVariant:
    """One plant of Ξ: everything the robustness loop needs to build and run it."""

    index: int
    plant: PlantParams
    screen: TouchScreenParams
    level_error_rad: tuple[float, float]
    rolling_resistance: float
    extra_delay_samples: int
    dropout_rate: float
    initial_position_m: tuple[float, float]
    screen_seed: int
    dropout_seed: int
    # The drawn factors, for the report of the worst plants.
    factors: tuple[tuple[str, float | str], ...] = ()

    def describe(self) -> str:
        """One line for a report: the drawn factors with units."""
        return ", ".join(f"{k} {v}" for k, v in self.factors)


def _log_uniform(rng: np.random.Generator, low: float, high: float) -> float:
    return float(math.exp(rng.uniform(math.log(low), math.log(high))))


def _draw(seed: int, k: int, base: PlantParams, screen: TouchScreenParams) -> RigVariant:
    # The order of the draws is fixed: changing it changes every sample (documented).
    rng = np.random.default_rng([seed, k])
    ball = "hollow" if rng.random() < 0.5 else "solid"
    mass = _log_uniform(rng, *XI_RANGES["ball_mass"])
    linkage = float(rng.uniform(*XI_RANGES["linkage_gain"]))
    level_deg = rng.uniform(*XI_RANGES["level_error_deg"], size=2)
    bandwidth = _log_uniform(rng, *XI_RANGES["servo_bandwidth"])
    speed = float(rng.uniform(*XI_RANGES["servo_speed"]))
    delay = int(rng.integers(0, XI_RANGES["extra_delay_samples"][1] + 1))
    noise_mm = float(rng.uniform(*XI_RANGES["noise_mm"]))
    native_mm = 1e3 / min(screen.counts_per_m)
    quant_mm = float(rng.uniform(native_mm, XI_RANGES["quantisation_mm"][1]))
    dropout = float(rng.uniform(*XI_RANGES["dropout_rate"]))
    crr = float(rng.uniform(*XI_RANGES["rolling_resistance"]))
    start = rng.uniform(*XI_RANGES["start_fraction"], size=2)
    screen_seed = int(rng.integers(0, 2**31 - 1))
    dropout_seed = int(rng.integers(0, 2**31 - 1))

    # A coarser screen: fewer counts per metre on both axes, same centre.
    scale = native_mm / quant_mm
    plant = base.scaled(ball_mass=mass, linkage_gain=linkage, servo_speed=speed,
                        servo_bandwidth=bandwidth, ball=ball)
    scr = replace(screen, noise_std_m=noise_mm * 1e-3,
                  counts_per_m=tuple(g * scale for g in screen.counts_per_m))
    half = plant.plate_half_size_m
    factors = (
        ("ball", ball), ("mass ×", round(mass, 3)), ("linkage ×", round(linkage, 3)),
        ("level error x, y (°)", f"{level_deg[0]:+.2f}, {level_deg[1]:+.2f}"),
        ("servo bandwidth ×", round(bandwidth, 3)), ("slew ×", round(speed, 3)),
        ("extra delay (samples)", delay), ("noise (mm)", round(noise_mm, 2)),
        ("quantisation (mm)", round(quant_mm, 2)), ("dropout rate", round(dropout, 3)),
        ("c_rr", round(crr, 4)),
        ("start (mm)", f"{start[0] * half[0] * 1e3:+.0f}, {start[1] * half[1] * 1e3:+.0f}"),
    )
    return RigVariant(
        index=k, plant=plant, screen=scr,
        level_error_rad=(math.radians(level_deg[0]), math.radians(level_deg[1])),
        rolling_resistance=crr, extra_delay_samples=delay, dropout_rate=dropout,
        initial_position_m=(float(start[0] * half[0]), float(start[1] * half[1])),
        screen_seed=screen_seed, dropout_seed=dropout_seed, factors=factors,
    )


def sample_xi(seed: int, n: int, base: PlantParams | None = None,
              screen: TouchScreenParams | None = None, start: int = 0) -> list[RigVariant]:
    """Plants ``start … start + n − 1`` of the Ξ sample with ``seed``; see the module
    docstring. ``base``/``screen``: the nominal rig the factors multiply."""
    if n < 0 or start < 0:
        raise ValueError(f"n = {n} and start = {start} must be ≥ 0")
    base = PlantParams() if base is None else base
    screen = TouchScreenParams() if screen is None else screen
    return [_draw(int(seed), k, base, screen) for k in range(start, start + n)]


def nominal_variant(seed: int = 1, initial_position_m: tuple[float, float] = (0.0, 0.0),
                    noise_std_m: float | None = None) -> RigVariant:
    """The nominal rig in the same form (no level error, delay, dropouts or friction)."""
    screen = TouchScreenParams() if noise_std_m is None else TouchScreenParams(
        noise_std_m=noise_std_m)
    return RigVariant(index=0, plant=PlantParams(), screen=screen, level_error_rad=(0.0, 0.0),
                      rolling_resistance=0.0, extra_delay_samples=0, dropout_rate=0.0,
                      initial_position_m=initial_position_m, screen_seed=seed,
                      dropout_seed=seed, factors=(("nominal", "rig"),))


#: Samples whose dropout draws a plant takes at a time (one call per plant per block).
DROPOUT_BLOCK = 64


class Dropouts:
    """Ξ's contact dropouts, per plant (the studies' loop and the emulator's hidden
    rig draw them alike): a dropout of 1 … MAX_DROPOUT_SAMPLES samples
    starts with probability ``dropout_rate`` at each sample outside one.

    Each plant's stream (``dropout_seed``) gives every sample two uniforms, whether or
    not they are needed: u₁ < rate starts a dropout, u₂ sets its length. So the draws
    come in blocks, a plant's independent of the others and of N."""

    def __init__(self, rates: Sequence[float], seeds: Sequence[int]) -> None:
        self.rng = [np.random.default_rng(s) for s in seeds]
        self.rate = np.asarray(rates, dtype=float)
        self.left = np.zeros(len(self.rng), dtype=np.int64)  # samples still to withhold
        self._next = DROPOUT_BLOCK

    @classmethod
    def of(cls, variants: Sequence[RigVariant]) -> Dropouts:
        """The dropouts of plants of Ξ, each with its ``dropout_rate`` and ``dropout_seed``."""
        return cls([v.dropout_rate for v in variants], [v.dropout_seed for v in variants])

    def withheld_rows(self) -> np.ndarray:
        """(N,) bool: the plants whose measurement is withheld at this sample."""
        if self._next == DROPOUT_BLOCK:
            self._draws = np.stack([rng.random((DROPOUT_BLOCK, 2)) for rng in self.rng],
                                   axis=1)  # (block, N, 2)
            self._next = 0
        u = self._draws[self._next]
        self._next += 1
        inside = self.left > 0  # inside a dropout: no measurement, command held
        start = ~inside & (u[:, 0] < self.rate)
        length = (u[:, 1] * MAX_DROPOUT_SAMPLES).astype(np.int64)  # 0 … MAX − 1 more
        self.left = np.where(inside, self.left - 1, np.where(start, length, 0))
        return inside | start
