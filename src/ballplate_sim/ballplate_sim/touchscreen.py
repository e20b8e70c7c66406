"""4-wire resistive touch screen (AST-150C class) read by a 10-bit ADC.

Forward model (metres → raw counts), per read and per screen axis:

    counts = clip(round(offset + gain · (p + n + spike)), 0, 2^bits − 1)

- ``p`` is the ball position on that axis at the instant the axis is sampled. A
  4-wire screen cannot read both axes at once (paper §III): it drives one layer and
  senses the other, so X is sampled ``x_to_y_read_offset_s`` before Y. The caller
  passes x at the X instant and y at the Y instant (``SimulatedRig`` does this).
- ``n`` ~ N(0, noise_std_m²), independent per axis and read. Noise is added before
  the ADC, so reported positions lie on the lattice offset + k/gain (quantisation).
- Pressure: z = round(z_counts_per_newton · F + N(0, z_noise_std_counts²)) from the
  normal force F of the ball (its weight, m g cos α cos β). Larger z = firmer touch.
  While z < ``low_pressure_threshold_counts`` the contact resistance is high and each
  axis reading, with probability ``spike_probability``, jumps by ±``spike_magnitude_m``
  × U(0.5, 1.5).
- No contact (the ball is off the plate, or outside the active area): the layers do
  not touch, z = 0 and the floating sense line reads 0 counts on both axes.
  ``in_contact(z)`` is the host-side test ``z >= contact_threshold_counts``.

Calibration: the screen axes are mounted along the plate axes, so the forward map
is per-axis affine (gain counts/m > 0, offset = counts at the plate centre). The
inverse, counts → metres, is an ``AffineCalibration`` (a general 2×3 map, the form
the host driver fits by least squares). It lives in ``ballplate_common.calibration``
so the screen model, the emulator and the driver share one map without the driver
importing the simulator.

Randomness: one ``numpy.random.Generator`` per screen (``default_rng(seed)``); every
``read()`` takes the same number of variates whatever the contact state (3 normals, 6
uniforms), drawn ``READ_BLOCK`` reads at a time, so a seed fixes the whole stream and a
batch (``ScreenBank``) draws a row's variates in one call per block, not per read.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ballplate_common.calibration import AffineCalibration
from ballplate_common.components import ARRAY_OPS, FLOAT_OPS, Ops
from ballplate_common.params import check_ranges, ranged

__all__ = ["READ_BLOCK", "AffineCalibration", "ScreenBank", "TouchScreen", "TouchScreenParams",
           "forward_counts"]

#: Reads whose variates a screen draws at a time (a batch draws each row's in one call).
READ_BLOCK = 64

_SCALAR_TYPES = (int, float, np.generic)  # inputs of shape () without asking numpy


@dataclass(frozen=True)
class TouchScreenParams:
    """Screen, ADC and pressure model; validated on construction.

    Defaults: a 15" 4:3 AST-150C (active area 0.304 × 0.228 m, the plate) on a 10-bit
    ADC whose usable span is ≈ 94…930 counts in x and ≈ 102…922 in y (the bus bars
    and the divider take the rest), i.e. 0.36 mm and 0.28 mm per count. Noise 0.5 mm.
    X is sampled 2 ms before Y (layer switch + settling of the screen's RC filter).
    Pressure: 400 counts/N puts the default 0.11 kg ball at ≈ 430 counts; below 200
    (≈ 0.5 N, a ball half as heavy) readings get spiky; below 60 (≈ 0.15 N, the
    activation force) the host calls it no contact.
    """

    adc_bits: int = ranged(10, 1, 24)
    counts_per_m: tuple[float, float] = (2750.0, 3600.0)
    counts_offset: tuple[float, float] = (512.0, 512.0)
    active_half_size_m: tuple[float, float] = (0.152, 0.114)
    noise_std_m: float = ranged(0.0005, 0.0, 0.1)
    x_to_y_read_offset_s: float = ranged(0.002, 0.0, 0.1)
    z_counts_per_newton: float = ranged(400.0, 0.0, 1e6)
    z_noise_std_counts: float = ranged(25.0, 0.0, 1e6)
    nominal_load_n: float = ranged(0.11 * 9.80665, 0.0, 1000.0)
    contact_threshold_counts: int = ranged(60, 1, 2**24 - 1)
    low_pressure_threshold_counts: int = ranged(200, 1, 2**24 - 1)
    spike_probability: float = ranged(0.3, 0.0, 1.0)
    spike_magnitude_m: float = ranged(0.02, 0.0, 1.0)

    def __post_init__(self) -> None:
        def bad(name: str, why: str) -> ValueError:
            return ValueError(f"TouchScreenParams.{name} {why} (got {getattr(self, name)!r})")

        if not (isinstance(self.adc_bits, int) and 1 <= self.adc_bits <= 24):
            raise bad("adc_bits", "must be an integer in 1..24")
        for name in ("counts_per_m", "counts_offset", "active_half_size_m"):
            try:
                pair = tuple(float(v) for v in getattr(self, name))
            except (TypeError, ValueError):
                raise bad(name, "must be a pair of numbers") from None
            if len(pair) != 2 or not all(math.isfinite(v) for v in pair):
                raise bad(name, "must be two finite numbers (x, y)")
            if name != "counts_offset" and min(pair) <= 0:
                raise bad(name, "entries must be > 0")
            object.__setattr__(self, name, pair)
        for name in ("noise_std_m", "x_to_y_read_offset_s", "z_counts_per_newton",
                     "z_noise_std_counts", "nominal_load_n", "spike_magnitude_m"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise bad(name, "must be a finite number >= 0")
        if not 0.0 <= self.spike_probability <= 1.0:
            raise bad("spike_probability", "must be in [0, 1]")
        top = self.counts_max
        for name in ("contact_threshold_counts", "low_pressure_threshold_counts"):
            v = getattr(self, name)
            if not (isinstance(v, int) and 1 <= v <= top):
                raise bad(name, f"must be an integer in 1..{top}")
        check_ranges(self)  # the ranges the ROS descriptors show (plant_node)
        for axis, (g, o, half) in enumerate(zip(self.counts_per_m, self.counts_offset,
                                                self.active_half_size_m, strict=True)):
            if o - g * half < 0 or o + g * half > top:
                raise bad("counts_per_m", f"maps axis {'xy'[axis]} of the active area to "
                          f"{o - g * half:.0f}..{o + g * half:.0f}, outside the ADC's 0..{top}")

    @property
    def counts_max(self) -> int:
        return 2**self.adc_bits - 1

    @property
    def position_step_m(self) -> tuple[float, float]:
        """Quantisation step (m per count) on each axis."""
        return (1.0 / self.counts_per_m[0], 1.0 / self.counts_per_m[1])

    @property
    def calibration(self) -> AffineCalibration:
        """The screen's true counts → metres map."""
        return AffineCalibration.from_axes(self.counts_per_m, self.counts_offset)


class TouchScreen:
    """Stateful noise source around the forward model; see the module docstring."""

    def __init__(self, params: TouchScreenParams | None = None, seed: int | None = 0) -> None:
        self.params = TouchScreenParams() if params is None else params
        self._calibration = self.params.calibration
        self.reseed(seed)

    def reseed(self, seed: int | None) -> None:
        self._rng = np.random.default_rng(seed)
        self._noise = self._uniform = np.empty((0, 0))
        self._next = READ_BLOCK  # the block is used up: the next read draws a new one

    @property
    def at_block_start(self) -> bool:
        """No read has taken a variate of the current block (a new block is due)."""
        return self._next == READ_BLOCK

    def draw_block(self) -> tuple[NDArray, NDArray]:
        """The variates of the next ``READ_BLOCK`` reads, (READ_BLOCK, 3) normals and
        (READ_BLOCK, 6) uniforms, from this screen's stream; ``read`` takes them one read
        at a time, a :class:`ScreenBank` a row of a batch at a time."""
        noise = self._rng.standard_normal((READ_BLOCK, 3))
        # Columns: spike draw ×2, spike size ×2 (U(0.5, 1.5) = 0.5 + u), spike sign ×2.
        return noise, self._rng.random((READ_BLOCK, 6))

    def _take(self, count: int) -> tuple[NDArray, NDArray]:
        """The next ``count`` reads' variates, (count, 3) and (count, 6)."""
        noise, uniform = [], []
        while count:
            if self._next == READ_BLOCK:
                self._noise, self._uniform = self.draw_block()
                self._next = 0
            m = min(count, READ_BLOCK - self._next)
            noise.append(self._noise[self._next:self._next + m])
            uniform.append(self._uniform[self._next:self._next + m])
            self._next += m
            count -= m
        return np.concatenate(noise), np.concatenate(uniform)

    def read(self, x_at_x_instant: ArrayLike, y_at_y_instant: ArrayLike,
             contact: ArrayLike = True,
             normal_force_n: ArrayLike | None = None) -> tuple[NDArray, NDArray, NDArray]:
        """Raw (x_counts, y_counts, z_counts), int64 arrays of the inputs' broadcast shape.

        ``contact``: the ball is on the plate (bool). ``normal_force_n``: force pressing
        the ball into the screen; ``params.nominal_load_n`` when omitted. An array of
        readings takes the variates of as many single reads, in C order.
        """
        force = self.params.nominal_load_n if normal_force_n is None else normal_force_n
        inputs = (x_at_x_instant, y_at_y_instant, contact, force)
        if all(isinstance(v, _SCALAR_TYPES) for v in inputs):
            # One reading: plain floats cost far less than 0-d arrays.
            noise, uniform = self._take(1)
            xc, yc, zc = forward_counts(self.params, float(x_at_x_instant),
                                        float(y_at_y_instant), bool(contact), float(force),
                                        noise[0].tolist(), uniform[0].tolist(), FLOAT_OPS)
        else:
            shape = np.broadcast_shapes(*(np.shape(v) for v in inputs))
            noise, uniform = self._take(math.prod(shape))
            xc, yc, zc = forward_counts(
                self.params, np.asarray(x_at_x_instant, dtype=float),
                np.asarray(y_at_y_instant, dtype=float), np.asarray(contact, dtype=bool),
                np.asarray(force, dtype=float), noise.T.reshape(3, *shape),
                uniform.T.reshape(6, *shape), ARRAY_OPS)
        return (np.array(xc, dtype=np.int64), np.array(yc, dtype=np.int64),
                np.array(zc, dtype=np.int64))

    def counts_to_position(self, x_counts: ArrayLike,
                           y_counts: ArrayLike) -> tuple[NDArray, NDArray]:
        """The screen's own calibration inverse, counts → plate metres."""
        return self._calibration.to_position(x_counts, y_counts)

    def in_contact(self, z_counts: ArrayLike) -> NDArray:
        return np.asarray(z_counts) >= self.params.contact_threshold_counts


def forward_counts(p: Any, x: Any, y: Any, contact: Any, force: Any, noise: Sequence[Any],
                   uniform: Sequence[Any], ops: Ops) -> tuple[Any, Any, Any]:
    """The forward model on floats or arrays (``ops`` to match): integral-valued
    (x, y, z) counts from positions, contact, force and one read's variates. ``p`` is a
    :class:`TouchScreenParams` or a :class:`ScreenBank` (per-row arrays of its fields)."""
    top = p.counts_max * 1.0  # a float, whether counts_max is an int or an array
    hx, hy = p.active_half_size_m
    # NaN and ±inf positions fail the comparisons, so they read as no contact.
    touching = contact & (abs(x) <= hx) & (abs(y) <= hy)
    z = ops.rint(p.z_counts_per_newton * force + p.z_noise_std_counts * noise[2])
    z = ops.where(touching, ops.clip(z, 0.0, top), 0.0)
    low = touching & (z < p.low_pressure_threshold_counts)
    spiky = [low & (uniform[axis] < p.spike_probability) for axis in (0, 1)]
    spikes = [ops.where(spiky[axis], ops.where(uniform[4 + axis] < 0.5, -1.0, 1.0)
                        * (0.5 + uniform[2 + axis]) * p.spike_magnitude_m, 0.0)
              for axis in (0, 1)]
    xm = ops.where(touching, x, 0.0) + p.noise_std_m * noise[0] + spikes[0]
    ym = ops.where(touching, y, 0.0) + p.noise_std_m * noise[1] + spikes[1]
    (gx, gy), (ox, oy) = p.counts_per_m, p.counts_offset
    xc = ops.where(touching, ops.clip(ops.rint(ox + gx * xm), 0.0, top), 0.0)
    yc = ops.where(touching, ops.clip(ops.rint(oy + gy * ym), 0.0, top), 0.0)
    return xc, yc, z


class ScreenBank:
    """N screens read at once, as arrays: row k reads exactly what its own
    :class:`TouchScreen` would (same parameters, same stream of variates, the same
    ``forward_counts``), so a row never depends on N.

    The bank draws each screen's blocks itself: once it is made, read the rows only
    through it, and call :meth:`restart` after reseeding the screens.
    """

    _FIELDS = ("z_counts_per_newton", "z_noise_std_counts", "low_pressure_threshold_counts",
               "spike_probability", "spike_magnitude_m", "noise_std_m",
               "contact_threshold_counts")

    def __init__(self, screens: Sequence[TouchScreen]) -> None:
        self.screens = list(screens)
        params = [sc.params for sc in self.screens]
        for name in self._FIELDS:
            setattr(self, name, np.array([getattr(q, name) for q in params], dtype=float))
        self.counts_max = np.array([float(q.counts_max) for q in params])
        for name in ("active_half_size_m", "counts_per_m", "counts_offset"):
            pairs = np.array([getattr(q, name) for q in params], dtype=float)
            setattr(self, name, (pairs[:, 0], pairs[:, 1]))
        # counts → metres, each row its own screen's map (AffineCalibration.to_position).
        matrices = np.array([q.calibration.matrix for q in params])
        self._map = [matrices[:, r, c] for r in range(2) for c in range(3)]
        self.restart()

    def restart(self) -> None:
        """Continue from where each screen's stream stands (after a reseed)."""
        if not all(sc.at_block_start for sc in self.screens):
            raise ValueError("a ScreenBank starts each screen at a new block: read the "
                             "screens only through the bank")
        self._next = READ_BLOCK

    def read(self, x: NDArray, y: NDArray, contact: NDArray,
             force: NDArray) -> tuple[NDArray, NDArray, NDArray]:
        """(N,) raw counts (float, integral-valued) of one read of every row."""
        if self._next == READ_BLOCK:
            blocks = [sc.draw_block() for sc in self.screens]
            self._noise = np.stack([b[0] for b in blocks], axis=2)    # (block, 3, N)
            self._uniform = np.stack([b[1] for b in blocks], axis=2)  # (block, 6, N)
            self._next = 0
        k = self._next
        self._next += 1
        return forward_counts(self, x, y, contact, force, self._noise[k], self._uniform[k],
                              ARRAY_OPS)

    def to_position(self, xc: NDArray, yc: NDArray) -> tuple[NDArray, NDArray]:
        """counts → metres through each row's own calibration."""
        a, b, c, d, e, f = self._map
        return a * xc + b * yc + c, d * xc + e * yc + f

    def in_contact(self, z_counts: NDArray) -> NDArray:
        return z_counts >= self.contact_threshold_counts
