"""When the simulated plant steps and what it offers: the plant node's timing, no ROS.

The contract is docs/interfaces.md, "Lockstep timing".  The ``plant`` node feeds a
:class:`PlantStepper` its events (a start-up tick, a deadline tick, a command with its
stamp, a reset, accepted live settings) and does what the answer says: publish the
sample of t_k, offer it again, announce t_{k+1} and step, or nothing.  The stepper
holds the :class:`~ballplate_sim.rig.SimulatedRig`, the command held over each period
and the counts the node reports in its diagnostics.

* lockstep: step k offers the sample of t_k = k·h (integer ns, exact whatever k) and
  waits for the command stamped t_k, which steps the rig to t_{k+1} under it.  A
  command for an older stamp is dropped and counted; one for a stamp not offered yet
  (none is while the ball is off the plate) is held from then on.  A step with
  nothing to answer (no contact) goes on at once.  While a command is awaited, a
  deadline tick offers t_k again if a reader matched the plant's writers during this
  step or the one before (``reader_matched``; that reader may have missed the
  offer: a restarted controller), and otherwise waits: every reader has the offer
  (reliable), and a second copy would only be a duplicate in every recorder.  Past
  ``lockstep_command_timeout_s`` since the step began the step goes on holding the
  last command, counted as missed.  t_0 is offered again for as long as it takes
  (the graph may still be connecting).  Before t_0 it waits for the node to find
  the graph connected, at most ``lockstep_start_timeout_s`` from its creation, and at
  least ``discovery_s``.
* realtime: each tick of the node's wall timer steps the rig under the latest command
  and stamps the new sample with the node's clock; a sample whose command had not
  come by the next tick is a deadline miss, and the sample → command delays of those
  answered are kept.

Accepted live settings take effect at the next sample (the next step begun, the next
realtime tick) or at a reset, whichever comes first.

Wall time enters only through the clocks given to the constructor, and only where the
contract lets it: the two timeouts and the realtime stamps.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from enum import Enum

from ballplate_common.topics import SERVO_JOINTS
from ballplate_common.validation import in_range, vec2
from ballplate_sim.rig import Sample, SimulatedRig


@dataclass(frozen=True)
class LiveSettings:
    """The plant node's writable parameters, validated as one set."""

    initial_position: tuple[float, float]
    markers_rate_hz: float
    lockstep_command_timeout_s: float


def build_live_settings(values: dict, plate_half_size_m) -> LiveSettings:
    """Proposed values → LiveSettings, or ValueError with the reason."""
    x, y = vec2("initial_position", values["initial_position"])
    hx, hy = plate_half_size_m
    if not (abs(x) < hx and abs(y) < hy):
        raise ValueError(
            f"initial_position = ({x}, {y}) m is off the plate (|x| < {hx}, |y| < {hy} m)"
        )
    return LiveSettings(
        (x, y),
        in_range("markers_rate_hz", values["markers_rate_hz"], 0.0, 100.0),
        in_range("lockstep_command_timeout_s", values["lockstep_command_timeout_s"], 1e-3, 600.0),
    )


class Pacer:
    """Lockstep no faster than ``pace`` sim seconds per wall second; 0: as fast as the
    graph answers.  For a person watching a live view (``demo --live``).

    Only the wall time of each step depends on it, never a value: every node of the
    graph waits for the plant's next offer whatever the pace, so a paced run equals
    an unpaced one bit for bit.  A step found more than ``max_lag_s`` behind its due
    time (a slow machine, a paused graph) starts the pace afresh from there instead
    of rushing through the backlog.
    """

    def __init__(self, pace: float, wall_clock_s: Callable[[], float] = time.monotonic,
                 max_lag_s: float = 0.5) -> None:
        if not (math.isfinite(pace) and pace >= 0.0):
            raise ValueError(f"lockstep_pace = {pace!r} must be ≥ 0 (0: unpaced)")
        self.pace = pace
        self._wall_clock_s = wall_clock_s
        self._max_lag_s = max_lag_s
        self._anchor: tuple[float, float] | None = None  # (wall s, sim s)

    def wait_s(self, sim_s: float) -> float:
        """How long to wait (wall s) before offering the sample of ``sim_s``."""
        if self.pace == 0.0:
            return 0.0
        now_s = self._wall_clock_s()
        if self._anchor is None:
            self._anchor = (now_s, sim_s)
            return 0.0
        wall0_s, sim0_s = self._anchor
        due_s = wall0_s + (sim_s - sim0_s) / self.pace
        if now_s - due_s > self._max_lag_s:
            self._anchor = (now_s, sim_s)
            return 0.0
        return max(0.0, due_s - now_s)


class MissingJointPositionsError(ValueError):
    """A servo command without a position for each of SERVO_JOINTS."""


class NonFiniteCommandError(ValueError):
    """A servo command with a NaN or infinite position."""


def servo_command(names: Sequence[str], positions: Sequence[float]) -> tuple[float, float]:
    """The (servo_x, servo_y) command of a JointState's names and positions.

    Without names the positions are taken in SERVO_JOINTS order.  Raises
    MissingJointPositionsError or NonFiniteCommandError for a command the plant must drop.
    """
    try:
        idx = [names.index(j) for j in SERVO_JOINTS] if names else [0, 1]
        command = (float(positions[idx[0]]), float(positions[idx[1]]))
    except (ValueError, IndexError) as exc:
        raise MissingJointPositionsError(
            f"it needs positions for {', '.join(SERVO_JOINTS)}") from exc
    if not all(math.isfinite(c) for c in command):
        raise NonFiniteCommandError(f"non-finite command {command}")  # the node logs it
    return command


class StartAnswer(Enum):
    """What to do on a start-up tick (lockstep, before t_0)."""

    WAIT = "wait"  # the graph is still connecting
    START = "start"  # offer t_0
    START_UNCONNECTED = "start unconnected"  # offer t_0 anyway: the start-up wait is over


class TickAnswer(Enum):
    """What to do when the deadline of step k comes (lockstep)."""

    REOFFER = "reoffer"  # publish /clock = t_k and its measurement again
    WAIT = "wait"  # every reader has the offer: keep waiting for its command
    STEP = "step"  # nothing to answer (no contact): announce t_{k+1} and step
    STEP_OVERDUE = "step overdue"  # the command is overdue (counted): step holding the last


class CommandAnswer(Enum):
    """What a command did."""

    STEP = "step"  # the answer to t_k (lockstep): announce t_{k+1} and step
    HELD = "held"  # held from now on (realtime: every command)
    LATE = "late"  # answers a step already taken (lockstep): dropped and counted


class PlantStepper:
    """The rig's sample times and held command, in lockstep or realtime.

    Read by the node: ``k`` (the step, t_k = k·h; also the number of steps taken),
    ``t_ns``, ``sample`` (the rig's sample of t_k, or realtime: of the last tick),
    ``held_command``, ``awaiting`` (lockstep: the command of t_k is awaited),
    ``started`` and ``started_s`` (wall clock at t_0, realtime: at the first tick),
    ``at_end`` (lockstep: ``stop_at_ns`` reached, no further step),
    ``settings`` (the live settings in force), and the counts: ``missed_commands``,
    ``late_commands``, ``reoffers``, ``deadline_misses``, ``answer_delays_ns`` (the
    latest ``delay_window`` realtime sample → command delays) and ``physics_ns``
    (wall time inside the rig's step).

    ``wall_clock_s`` times the two timeouts; ``stamp_clock_ns`` stamps realtime samples
    and the arrival of their commands (the node's clock).
    """

    def __init__(self, rig: SimulatedRig, h_ns: int, settings: LiveSettings, *,
                 lockstep: bool, discovery_s: float, start_timeout_s: float = 30.0,
                 stop_at_ns: int = 0,
                 wall_clock_s: Callable[[], float] = time.monotonic,
                 stamp_clock_ns: Callable[[], int] = time.time_ns,
                 delay_window: int = 10_000) -> None:
        self.rig = rig
        self.h_ns = h_ns
        self.lockstep = lockstep
        self.stop_at_ns = stop_at_ns  # lockstep: no step past this sim time (0: never)
        self.settings = settings
        self._pending: LiveSettings | None = None
        self._start_timeout_s = start_timeout_s
        self._discovery_s = discovery_s
        self._wall_clock_s = wall_clock_s
        self._stamp_clock_ns = stamp_clock_ns
        rig.reset(settings.initial_position)
        self.sample: Sample = rig.measure_now()
        self.k = 0
        self.held_command = (0.0, 0.0)
        self.awaiting = False
        self.started = not lockstep
        self.started_s: float | None = None
        self._created_s = wall_clock_s()
        self._step_began_s = self._created_s
        self.missed_commands = self.late_commands = self.reoffers = 0
        self.deadline_misses = 0
        self.answer_delays_ns: deque[int] = deque(maxlen=delay_window)
        self.physics_ns = 0
        self._unanswered_ns: int | None = None  # realtime: the stamp awaiting its command
        self._matched_at_k = 0  # the step during which a reader last matched

    @property
    def t_ns(self) -> int:
        return self.k * self.h_ns

    @property
    def at_end(self) -> bool:
        """Lockstep: t_k has reached ``stop_at_ns``; its sample is the run's last, and
        no step follows it (a run of 30 s ends with the sample of t = 30 s)."""
        return self.lockstep and 0 < self.stop_at_ns <= self.t_ns

    # ------------------------------------------------------------- settings
    def propose(self, settings: LiveSettings) -> None:
        """Accepted live settings: in force from the next sample (or reset) on."""
        self._pending = settings

    def _apply_pending(self) -> None:
        if self._pending is not None:
            self.settings, self._pending = self._pending, None

    # ------------------------------------------------------------- lockstep
    def start_tick(self, connected: bool) -> StartAnswer:
        """Before t_0: start once the graph is connected or the wait is over, and
        never before ``discovery_s``: until then the node may not have found every
        node already on the domain (another clock owner, which it must refuse)."""
        now_s = self._wall_clock_s()
        waited_s = now_s - self._created_s
        if waited_s < self._discovery_s or not (connected or waited_s > self._start_timeout_s):
            return StartAnswer.WAIT
        self.started = True
        self.started_s = now_s
        self._begin_step()
        return StartAnswer.START if connected else StartAnswer.START_UNCONNECTED

    def deadline_tick(self) -> TickAnswer:
        """The deadline timer of step k fired (periodic while a command is awaited)."""
        if self.awaiting:
            waited_s = self._wall_clock_s() - self._step_began_s
            if self.k == 0 or waited_s < self.settings.lockstep_command_timeout_s:
                # A reader that matched just before t_k was offered may still have
                # missed it (matching is not seen at once on both sides): hence k − 1,
                # which also offers t_0 (and t_1) again for as long as it takes.
                if self._matched_at_k < self.k - 1:
                    return TickAnswer.WAIT
                self.reoffers += 1
                return TickAnswer.REOFFER
            self.missed_commands += 1
            return TickAnswer.STEP_OVERDUE
        return TickAnswer.STEP

    def reader_matched(self) -> None:
        """A new reader matched the writer of the clock or of the measurement."""
        self._matched_at_k = self.k

    def step(self) -> None:
        """t_k → t_{k+1} under the held command, then begin step k+1 (its ``sample``)."""
        self._advance()
        self._begin_step()

    def _begin_step(self) -> None:
        self._apply_pending()
        self.awaiting = bool(self.sample.contact)
        self._step_began_s = self._wall_clock_s()

    # ------------------------------------------------------------- realtime
    def realtime_tick(self) -> int:
        """One period h on the wall timer; returns the new sample's stamp (ns)."""
        if self.started_s is None:
            self.started_s = self._wall_clock_s()
        self._apply_pending()
        if self._unanswered_ns is not None:
            # The command for the last sample did not come within h: the servo held
            # the one before for a whole period.
            self.deadline_misses += 1
        self._advance()
        # Stamped once integrated, as it goes out: the delay runs from the publish.
        stamp_ns = self._stamp_clock_ns()
        self._unanswered_ns = stamp_ns if self.sample.contact else None
        return stamp_ns

    # ---------------------------------------------------------------- both
    def command(self, stamp_ns: int, command: tuple[float, float]) -> CommandAnswer:
        """A servo command stamped ``stamp_ns`` (a finite (x, y) in rad)."""
        if not self.lockstep:
            self.held_command = command
            if stamp_ns == self._unanswered_ns:
                self.answer_delays_ns.append(self._stamp_clock_ns() - stamp_ns)
                self._unanswered_ns = None
            return CommandAnswer.HELD
        if self.awaiting and stamp_ns == self.t_ns:
            self.held_command = command
            self.awaiting = False
            return CommandAnswer.STEP
        if stamp_ns < self.t_ns:
            self.late_commands += 1
            return CommandAnswer.LATE
        # Not an answer to a measurement (none was published: the controller
        # levelling the plate after losing the ball): hold it from now on.
        self.held_command = command
        return CommandAnswer.HELD

    def reset(self) -> bool:
        """The ball back to ``settings.initial_position`` at rest, the servos levelled.

        True when the node must offer the new sample as step k (announcing t_k): in
        lockstep once started, unless a command is awaited (its answer steps from
        the reset state).
        """
        self._apply_pending()
        self.rig.reset(self.settings.initial_position)
        self.held_command = (0.0, 0.0)
        self.sample = self.rig.measure_now()
        if self.lockstep and self.started and not self.awaiting:
            self._begin_step()
            return True
        return False

    def _advance(self) -> None:
        start_ns = time.perf_counter_ns()
        self.sample = self.rig.advance(self.held_command, self.h_ns * 1e-9)
        self.physics_ns += time.perf_counter_ns() - start_ns
        self.k += 1
