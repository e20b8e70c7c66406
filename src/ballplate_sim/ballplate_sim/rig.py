"""Simulated rig: the one place where the plant and the touch screen meet.

One sample period h of ``SimulatedRig.advance(command, h)``, from t_k to t_{k+1}:

    plant.step(command, h − d)      d = screen x_to_y_read_offset_s
    sample X (ball x, contact)      at t_{k+1} − d
    plant.step(command, d)          same command: zero-order hold over the whole period
    sample Y (ball y, contact, F)   at t_{k+1}, the sample instant (Sample.time_s)
    screen.read(...)                noise, quantisation, pressure, spikes → raw counts

``measure_now()`` takes the initial sample at t_0 with X and Y at the same instant
(there is no earlier state to read X from). The sim ROS node, the serial device
emulator and the benchmarks all go through this class; for a given seed everything
it returns is deterministic.

Batch: with ``batch=N`` (or N plant parameter sets) Sample fields gain a leading
axis N. Each row has its own screen (its own parameters if a sequence is given) and
its own noise stream: ``seed`` is one seed per row, or an int s, which gives row k the
stream of ``SeedSequence(s, spawn_key=(k,))``. So row k depends on its own plant,
screen and seed only, never on N, and a row seeded s reads exactly what a one-plant
rig seeded s reads (batch 1 keeps the single ``default_rng(s)`` stream).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ballplate_sim.plant import Plant, PlantParams
from ballplate_sim.touchscreen import ScreenBank, TouchScreen, TouchScreenParams


@dataclass(frozen=True)
class Sample:
    """What the rig reports at one sample instant.

    For ``batch == 1`` the fields are plain Python values (tuples, float, bool, int);
    for a batch they are read-only numpy arrays with a leading axis N (compare those
    field by field; ``==`` on two batch Samples is ambiguous).

    - ``time_s``: sample instant t (the Y instant).
    - ``position_m``: (x, y) as the screen reports it through its calibration
      (meaningful only while ``contact``).
    - ``contact``: the screen's contact decision from the pressure reading.
    - ``counts``: raw ADC (x, y, z) counts.
    - ``true_position_m``: the ball's true (x, y) at t.
    - ``servo_angle_rad``: servo arm angles actually reached at t.
    """

    time_s: float
    position_m: tuple[float, float] | NDArray
    contact: bool | NDArray
    counts: tuple[int, int, int] | NDArray
    true_position_m: tuple[float, float] | NDArray
    servo_angle_rad: tuple[float, float] | NDArray


class SimulatedRig:
    """Plant + touch screen sampled the way the firmware samples the real rig."""

    def __init__(self, plant_params: PlantParams | Sequence[PlantParams] | None = None,
                 screen_params: TouchScreenParams | Sequence[TouchScreenParams] | None = None,
                 seed: int | Sequence[int] | None = 0, batch: int | None = None, *,
                 level_error_rad: ArrayLike = (0.0, 0.0),
                 rolling_resistance: ArrayLike = 0.0) -> None:
        self.plant = Plant(PlantParams() if plant_params is None else plant_params, batch,
                           level_error_rad=level_error_rad,
                           rolling_resistance=rolling_resistance)
        n = self.plant.batch
        if screen_params is None or isinstance(screen_params, TouchScreenParams):
            screen_list = [screen_params] * n
        else:
            screen_list = list(screen_params)
            if len(screen_list) != n:
                raise ValueError(f"{len(screen_list)} screen parameter sets for {n} plants")
        offsets = {(TouchScreenParams() if sp is None else sp).x_to_y_read_offset_s
                   for sp in screen_list}
        if len(offsets) != 1:
            raise ValueError("all screens of a batch must share x_to_y_read_offset_s "
                             f"(got {sorted(offsets)})")
        self.screens = [TouchScreen(sp, sd)
                        for sp, sd in zip(screen_list, self._row_seeds(seed), strict=True)]
        self.screen = self.screens[0]
        self._bank = ScreenBank(self.screens) if n > 1 else None

    def _row_seeds(self, seed: Any) -> list[Any]:
        n = self.plant.batch
        if seed is None or isinstance(seed, (int, np.integer)):
            if n == 1:
                return [seed]
            if seed is None:
                return [None] * n
            return [np.random.SeedSequence(int(seed), spawn_key=(k,)) for k in range(n)]
        seeds = list(seed)
        if len(seeds) != n:
            raise ValueError(f"{len(seeds)} seeds for {n} plants")
        return seeds

    @property
    def batch(self) -> int:
        return self.plant.batch

    @property
    def time_s(self) -> float:
        return self.plant.time_s

    @property
    def read_offset_s(self) -> float:
        return self.screen.params.x_to_y_read_offset_s

    def reset(self, ball_position: ArrayLike = (0.0, 0.0),
              ball_velocity: ArrayLike = (0.0, 0.0), servo_angle: ArrayLike = (0.0, 0.0),
              seed: int | None = None) -> None:
        """Reset the plant (see ``Plant.reset``); reseed the screen if ``seed`` is given."""
        self.plant.reset(ball_position, ball_velocity, servo_angle)
        if seed is not None:
            for screen, row_seed in zip(self.screens, self._row_seeds(seed), strict=True):
                screen.reseed(row_seed)
            if self._bank is not None:
                self._bank.restart()

    def measure_now(self) -> Sample:
        """Sample at the current instant (X and Y together); the plant does not move."""
        pos = self.plant.ball_position
        return self._sample(pos[:, 0], pos, self.plant.contact)

    def advance(self, servo_command_rad: ArrayLike, h: float) -> Sample:
        """Hold ``servo_command_rad`` for one period ``h`` and sample at its end."""
        d = self.read_offset_s
        if not h >= d:
            raise ValueError(f"sample period h={h!r} s must be >= the X-to-Y read offset "
                             f"{d} s (TouchScreenParams.x_to_y_read_offset_s)")
        plant = self.plant
        plant.step(servo_command_rad, h - d)
        x_at_x = plant.ball_position[:, 0]
        contact_x = plant.contact
        plant.step(servo_command_rad, d)
        return self._sample(x_at_x, plant.ball_position, contact_x & plant.contact)

    # Finer-grained pieces of ``advance`` for a real-time device (the serial emulator):
    # commands arrive at any instant within a period, and X and Y are read at their
    # own instants, so it holds each command only until the next event.
    def hold(self, servo_command_rad: ArrayLike, duration_s: float) -> None:
        """Hold ``servo_command_rad`` for ``duration_s`` (> 0) without sampling."""
        if duration_s > 0:
            self.plant.step(servo_command_rad, duration_s)

    def read_x(self) -> tuple[NDArray, NDArray]:
        """The X read now: (ball x, contact), to hand to ``read_y`` later."""
        return self.plant.ball_position[:, 0].copy(), self.plant.contact.copy()

    def read_y(self, x_read: tuple[NDArray, NDArray]) -> Sample:
        """The Y read now, completing the sample whose X was ``x_read``."""
        x_at_x, contact_x = x_read
        plant = self.plant
        return self._sample(x_at_x, plant.ball_position, contact_x & plant.contact)

    def _sample(self, x_at_x: NDArray, true_pos: NDArray, contact: NDArray) -> Sample:
        plant, screen = self.plant, self.screen
        force = plant.normal_force_n
        servo = plant.servo_angle
        if self.batch == 1:  # plain Python values, and one screen reading of plain floats
            (x, y), (servo_x, servo_y) = true_pos[0].tolist(), servo[0].tolist()
            counts = screen.read(float(x_at_x[0]), y, bool(contact[0]), float(force[0]))
            xc, yc, zc = (int(c) for c in counts)
            px, py = screen.counts_to_position(xc, yc)
            return Sample(
                time_s=self.time_s,
                position_m=(float(px), float(py)),
                contact=bool(screen.in_contact(zc)),
                counts=(xc, yc, zc),
                true_position_m=(x, y),
                servo_angle_rad=(servo_x, servo_y),
            )
        # Every row through its own screen's parameters and stream, at once (ScreenBank):
        # a row reads what a one-plant rig with its seed reads, whatever N.
        bank = self._bank
        xc, yc, zc = bank.read(x_at_x, true_pos[:, 1], contact, force)
        px, py = bank.to_position(xc, yc)
        counts = np.stack([xc, yc, zc], axis=1).astype(np.int64)
        pos = np.stack([px, py], axis=1)
        touch = bank.in_contact(zc)
        return Sample(
            time_s=self.time_s,
            position_m=_frozen(pos),
            contact=_frozen(touch),
            counts=_frozen(counts),
            true_position_m=_frozen(true_pos),
            servo_angle_rad=_frozen(servo),
        )


def _frozen(a: NDArray) -> NDArray:
    a = np.array(a)
    a.flags.writeable = False
    return a
