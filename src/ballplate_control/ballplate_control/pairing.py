"""Which reference answers which measurement (pure Python; the ``controller`` node is
the ROS side).

docs/interfaces.md, "Lockstep timing": each measurement y(t_k) is answered with the
reference y_m(t_k) of the same stamp, and ÿ_m(t_k) when the running law uses it.
:class:`MeasurementPairing` holds what that takes: the references and accelerations
received, the measurement waiting for its own, the stamp answered last.  Fed the
inputs (stamps in integer ns, values as tuples), it says what to do with each
(:class:`Action`); timers, logging and publishing stay with the node.

* Exact pairing (lockstep): a measurement waits for its reference and acceleration;
  only when the node's sync timeout fires does it take the latest ones, counted in
  ``fallbacks``.
* Stamp pairing (the wall clock): at once, the reference at the measurement's own
  stamp, interpolated between the references around it or extrapolated past the
  newest (``ballplate_control.reference_at_stamp``, which says how, and what it does
  at a step).
* Latest pairing: the latest reference at once, whatever its stamp.  On the wall
  clock that is a reference a fixed 0 to h old, and the ball tracks the path that
  much behind; kept to measure against.
* A re-offered stamp that was answered already is to be answered again with the same
  command: the law never steps twice on one sample (``duplicates``).
* A measurement stamp that goes back is a restart of the plant (``restarts``): the
  references stored after it are forgotten and every law starts afresh.  A reference
  stamp that goes back forgets them too (the reference restarted).
* A non-finite or off-plate measurement and a non-finite reference or reference
  acceleration are dropped, counted per reason in ``dropped``.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, replace
from enum import Enum

from ballplate_control.reference_at_stamp import ReferenceAtStamp

__all__ = [
    "DROP_REASONS",
    "EXACT",
    "LATEST",
    "NON_FINITE_MEASUREMENT",
    "NON_FINITE_REFERENCE",
    "OFF_PLATE_MEASUREMENT",
    "PAIRING_MODES",
    "PERIOD_HISTORY",
    "REFERENCE_HISTORY",
    "STAMP",
    "Action",
    "Decision",
    "MeasurementPairing",
    "Sample",
    "pairing_mode",
]

REFERENCE_HISTORY = 200  # references (and accelerations) kept for exact pairing
PERIOD_HISTORY = 25  # stamps kept per input to check its period against h

NON_FINITE_MEASUREMENT = "non_finite_measurement"
OFF_PLATE_MEASUREMENT = "off_plate_measurement"
NON_FINITE_REFERENCE = "non_finite_reference"
DROP_REASONS = (NON_FINITE_MEASUREMENT, OFF_PLATE_MEASUREMENT, NON_FINITE_REFERENCE)

_NOTHING_ANSWERED_NS = -1

EXACT, STAMP, LATEST = "exact", "stamp", "latest"
PAIRING_MODES = (EXACT, STAMP, LATEST)

Pair = tuple[float, float]


def pairing_mode(reference_sync: str, sim_time: bool) -> str:
    """The pairing of the (validated) parameter ``reference_sync``: ``auto`` is exact on
    sim time (lockstep) and the reference at the measurement's stamp on the wall
    clock; the others name their mode."""
    if reference_sync == "auto":
        return EXACT if sim_time else STAMP
    return reference_sync


class Action(Enum):
    READY = "ready"  # hand Decision.sample to the law and publish its answer
    WAIT = "wait"  # a measurement waits for its reference: arm the sync timeout
    NOTHING = "nothing"  # no measurement waiting, or no reference at all yet
    REPEAT = "repeat"  # the stamp was answered already: publish that answer again
    DROPPED = "dropped"  # the input was refused: Decision.reason says why


@dataclass(frozen=True)
class Sample:
    """What the law steps on: the measurement and the reference paired with it."""

    t_ns: int
    y: Pair
    y_m: Pair
    ydd_m: Pair

    @property
    def t(self) -> float:
        return self.t_ns * 1e-9


@dataclass(frozen=True)
class Decision:
    action: Action
    sample: Sample | None = None  # READY
    reason: str | None = None  # DROPPED: one of DROP_REASONS
    fell_back: bool = False  # READY with the latest reference, the exact one missing
    # Set when a measurement's stamp went back: the plant restarted, and this is the
    # stamp answered last in the old run.  Reset every law before acting on action.
    restarted_from_ns: int | None = None


_WAIT = Decision(Action.WAIT)
_NOTHING = Decision(Action.NOTHING)


class MeasurementPairing:
    """Pairs ball/position with reference and reference/accel by stamp.

    ``mode``: one of PAIRING_MODES; ``measurement_bound_m``: the half extents (x, y)
    beyond which a measurement is off the plate; ``uses_accel``: whether the running
    law takes ÿ_m (then exact pairing waits for it too).  Counters: ``duplicates``,
    ``fallbacks``, ``restarts`` and ``dropped`` (per reason of DROP_REASONS), never
    reset; ``reference_track`` counts how stamp pairing found its references.
    """

    def __init__(self, mode: str, measurement_bound_m: Pair, uses_accel: bool) -> None:
        self._mode = _checked(mode)
        self._bound_m = (float(measurement_bound_m[0]), float(measurement_bound_m[1]))
        self._uses_accel = uses_accel
        self._refs: dict[int, Pair] = {}
        self._accels: dict[int, Pair] = {}
        self._latest_ref: tuple[int, Pair] | None = None
        self._latest_accel: Pair = (0.0, 0.0)
        # Fed in every mode, so a switch to stamp pairing has its history at once.
        self.reference_track = ReferenceAtStamp()
        self._accel_track = ReferenceAtStamp(extrapolate=False)
        self._waiting: tuple[int, Pair] | None = None
        self._last_answered_ns = _NOTHING_ANSWERED_NS
        self._measurement_stamps: deque[int] = deque(maxlen=PERIOD_HISTORY)
        self._reference_stamps: deque[int] = deque(maxlen=PERIOD_HISTORY)
        self.duplicates = self.fallbacks = self.restarts = 0
        self.dropped = dict.fromkeys(DROP_REASONS, 0)

    @property
    def mode(self) -> str:
        return self._mode

    @property
    def measurement_stamps_ns(self) -> list[int]:
        """The last PERIOD_HISTORY accepted measurement stamps of this run."""
        return list(self._measurement_stamps)

    @property
    def reference_stamps_ns(self) -> list[int]:
        """The last PERIOD_HISTORY accepted reference stamps of this run."""
        return list(self._reference_stamps)

    def configure(self, mode: str, measurement_bound_m: Pair, uses_accel: bool) -> None:
        """New settings, in force from the next input on (none of them for a mode
        that is not one of PAIRING_MODES)."""
        mode = _checked(mode)
        if self._uses_accel and not uses_accel:
            # No more ÿ_m arrives: what is stored would be stale if a law took it up again.
            self._accels.clear()
            self._accel_track.clear()
            self._latest_accel = (0.0, 0.0)
        self._mode = mode
        self._bound_m = (float(measurement_bound_m[0]), float(measurement_bound_m[1]))
        self._uses_accel = uses_accel

    # ------------------------------------------------------------------ inputs
    def on_measurement(self, t_ns: int, y: Pair) -> Decision:
        restarted_from_ns = None
        if t_ns < self._last_answered_ns:
            restarted_from_ns = self._last_answered_ns
            self._restart(t_ns)
        if t_ns <= self._last_answered_ns:
            # Answered already: the lockstep plant re-offers a step while the graph
            # connects (our answer may have reached it before it was listening).
            self.duplicates += 1
            return Decision(Action.REPEAT, restarted_from_ns=restarted_from_ns)
        reason = self._measurement_fault(y)
        if reason is not None:
            self.dropped[reason] += 1
            return Decision(Action.DROPPED, reason=reason, restarted_from_ns=restarted_from_ns)
        self._measurement_stamps.append(t_ns)
        self._waiting = (t_ns, (y[0], y[1]))
        decision = self._try_answer(force=False)
        if restarted_from_ns is None:
            return decision
        return replace(decision, restarted_from_ns=restarted_from_ns)

    def on_reference(self, t_ns: int, y_m: Pair) -> Decision:
        if not all(math.isfinite(v) for v in y_m):
            self.dropped[NON_FINITE_REFERENCE] += 1
            return Decision(Action.DROPPED, reason=NON_FINITE_REFERENCE)
        if self._latest_ref is not None and t_ns < self._latest_ref[0]:
            self._forget_after(t_ns)
        self._reference_stamps.append(t_ns)
        self._refs[t_ns] = (y_m[0], y_m[1])
        _keep_latest(self._refs)
        self.reference_track.add(t_ns, y_m)
        if self._latest_ref is None or t_ns >= self._latest_ref[0]:
            self._latest_ref = (t_ns, (y_m[0], y_m[1]))
        return self._try_answer(force=False)

    def on_accel(self, t_ns: int, ydd_m: Pair) -> Decision:
        # ÿ_m is part of the reference (it feeds u_ff = ÿ_m / b̂): a non-finite one is
        # dropped and counted like a non-finite y_m, never handed to the law.
        if not all(math.isfinite(v) for v in ydd_m):
            self.dropped[NON_FINITE_REFERENCE] += 1
            return Decision(Action.DROPPED, reason=NON_FINITE_REFERENCE)
        self._accels[t_ns] = (ydd_m[0], ydd_m[1])
        _keep_latest(self._accels)
        self._accel_track.add(t_ns, ydd_m)
        self._latest_accel = (ydd_m[0], ydd_m[1])
        return self._try_answer(force=False)

    def on_sync_timeout(self) -> Decision:
        """The waiting measurement has waited sync_timeout_s: answer it with what there is."""
        return self._try_answer(force=True)

    # ---------------------------------------------------------------- internals
    def _measurement_fault(self, y: Pair) -> str | None:
        if not all(math.isfinite(v) for v in y):
            return NON_FINITE_MEASUREMENT
        bound_x_m, bound_y_m = self._bound_m
        if abs(y[0]) > bound_x_m or abs(y[1]) > bound_y_m:
            return OFF_PLATE_MEASUREMENT
        return None

    def _try_answer(self, force: bool) -> Decision:
        if self._waiting is None:
            return _NOTHING
        t_ns, y = self._waiting
        exact_ref = self._refs.get(t_ns) if self._mode == EXACT else None
        accel_missing = self._uses_accel and t_ns not in self._accels
        if self._mode == EXACT and not force and (exact_ref is None or accel_missing):
            return _WAIT  # for y_m(t_k) and ÿ_m(t_k), at most sync_timeout_s
        if exact_ref is None and self._latest_ref is None:
            return _NOTHING  # no reference at all yet: nothing sensible to track
        if self._mode == STAMP:
            accel = self._accel_track.at(t_ns) or (0.0, 0.0)
            return self._ready(t_ns, y, self.reference_track.at(t_ns), accel, False)
        # Exact past the timeout: the pairing now depends on wall time (the node says so).
        fell_back = self._mode == EXACT and exact_ref is None
        if fell_back:
            self.fallbacks += 1
        ref = self._latest_ref[1] if exact_ref is None else exact_ref
        return self._ready(t_ns, y, ref, self._accels.get(t_ns, self._latest_accel), fell_back)

    def _ready(self, t_ns: int, y: Pair, ref: Pair, accel: Pair, fell_back: bool) -> Decision:
        self._waiting = None
        self._last_answered_ns = t_ns
        return Decision(Action.READY, Sample(t_ns, y, ref, accel), fell_back=fell_back)

    def _restart(self, t_ns: int) -> None:
        self.restarts += 1
        self._forget_after(t_ns)
        self._waiting = None
        self._last_answered_ns = _NOTHING_ANSWERED_NS

    def _forget_after(self, t_ns: int) -> None:
        """A stamp went back to t_ns: what is stored after it belongs to the old run."""
        for store in (self._refs, self._accels):
            for stamp in [s for s in store if s > t_ns]:
                del store[stamp]
        self.reference_track.forget_after(t_ns)
        self._accel_track.forget_after(t_ns)
        if self._latest_ref is not None and self._latest_ref[0] > t_ns:
            self._latest_ref = None
        self._measurement_stamps.clear()
        self._reference_stamps.clear()


def _checked(mode: str) -> str:
    if mode not in PAIRING_MODES:
        raise ValueError(f"pairing mode '{mode}' is not one of {', '.join(PAIRING_MODES)}")
    return mode


def _keep_latest(store: dict[int, Pair]) -> None:
    if len(store) > REFERENCE_HISTORY:
        del store[min(store)]
