"""The plant's timing (``ballplate_sim.lockstep``): when it steps, what it offers, what
it holds and counts, in lockstep and in realtime (docs/interfaces.md, "Lockstep
timing").  The clocks are the test's own: nothing here waits on wall time."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from ballplate_control.algorithms import ALGORITHMS
from ballplate_control.trajectories import ReferenceConfig, ReferenceGenerator
from ballplate_sim import lockstep as lockstep_module
from ballplate_sim.lockstep import (
    CommandAnswer,
    LiveSettings,
    MissingJointPositionsError,
    NonFiniteCommandError,
    Pacer,
    PlantStepper,
    StartAnswer,
    TickAnswer,
    build_live_settings,
    servo_command,
)
from ballplate_sim.rig import SimulatedRig
from ballplate_studies.closed_loop import LoopSetup, simulate

H_NS = 20_000_000
ON_PLATE = (0.0, 0.0)
OFF_PLATE = (0.2, 0.0)  # beyond the 0.152 m half width: no contact


class Clock:
    """A clock the test moves by hand."""

    def __init__(self, now):
        self.now = now

    def __call__(self):
        return self.now


def make(lockstep=True, initial=ON_PLATE, timeout_s=10.0, start_timeout_s=30.0, rig=None,
         discovery_s=0.0):
    wall = Clock(1000.0)
    stamps = Clock(5_000_000_000_000)
    stepper = PlantStepper(rig or SimulatedRig(seed=1), H_NS,
                           LiveSettings(initial, 10.0, timeout_s), lockstep=lockstep,
                           start_timeout_s=start_timeout_s, discovery_s=discovery_s,
                           wall_clock_s=wall, stamp_clock_ns=stamps)
    return stepper, wall, stamps


def started(**kw):
    stepper, wall, stamps = make(**kw)
    assert stepper.start_tick(connected=True) is StartAnswer.START
    return stepper, wall, stamps


def answer(stepper, command):
    """The graph's answer to the offered step: the command stamped t_k, then the step."""
    assert stepper.command(stepper.t_ns, command) is CommandAnswer.STEP
    stepper.step()


# ------------------------------------------------------------------ start-up

def test_before_t_0_it_waits_for_the_graph_and_then_offers_t_0():
    stepper, wall, _ = make()
    wall.now += 5.0
    assert stepper.start_tick(connected=False) is StartAnswer.WAIT
    assert not stepper.started and not stepper.awaiting
    # A command before the start steps nothing.
    assert stepper.command(0, (0.3, 0.3)) is CommandAnswer.HELD
    assert stepper.k == 0
    assert stepper.start_tick(connected=True) is StartAnswer.START
    assert stepper.started and stepper.started_s == wall.now
    assert stepper.k == 0 and stepper.t_ns == 0 and stepper.awaiting  # the ball is on


def test_without_a_connected_graph_it_starts_once_the_start_timeout_has_passed():
    stepper, wall, _ = make(start_timeout_s=30.0)
    wall.now += 30.0
    assert stepper.start_tick(connected=False) is StartAnswer.WAIT
    wall.now += 0.01
    assert stepper.start_tick(connected=False) is StartAnswer.START_UNCONNECTED
    assert stepper.started and stepper.awaiting


def test_a_connected_graph_starts_no_sooner_than_the_discovery_time():
    """Until then another clock owner on the domain may not have been seen yet: a
    graph that connects at once must not let the plant offer t_0 before it looked."""
    stepper, wall, _ = make(discovery_s=1.0)
    wall.now += 0.99
    assert stepper.start_tick(connected=True) is StartAnswer.WAIT
    assert not stepper.started
    wall.now += 0.01
    assert stepper.start_tick(connected=True) is StartAnswer.START


# ------------------------------------------------------------------ lockstep

def test_only_the_command_stamped_with_the_offered_time_steps_the_plant():
    stepper, _, _ = started()
    # A command for a stamp not offered arrives first: held, but no step.
    assert stepper.command(1_000_000, (0.3, 0.3)) is CommandAnswer.HELD
    assert stepper.k == 0 and stepper.awaiting
    answer(stepper, (0.0, 0.0))  # the answer to t_0 replaces it
    assert stepper.k == 1 and stepper.t_ns == H_NS
    assert max(abs(a) for a in stepper.sample.servo_angle_rad) < 1e-3
    assert stepper.awaiting  # and step 1 waits for its own command


def test_the_step_holds_the_answer_over_the_period():
    stepper, _, _ = started()
    answer(stepper, (0.3, 0.3))
    # One period of 20 ms at 0.07 s per 60°: the servos are well on their way to 0.3.
    assert all(0.1 < a < 0.3 for a in stepper.sample.servo_angle_rad)
    assert stepper.sample.time_s == pytest.approx(0.02)


def test_a_command_for_a_step_already_taken_is_dropped_and_counted():
    stepper, _, _ = started()
    answer(stepper, (0.0, 0.0))
    assert stepper.command(0, (0.3, 0.3)) is CommandAnswer.LATE  # t_0 answered twice
    assert stepper.late_commands == 1
    assert stepper.held_command == (0.0, 0.0) and stepper.k == 1
    answer(stepper, (0.0, 0.0))
    assert max(abs(a) for a in stepper.sample.servo_angle_rad) < 1e-3


def test_an_unanswered_step_is_offered_again_until_its_command_is_overdue():
    """A reader matched (a controller restarted): it may have missed t_k's offer."""
    stepper, wall, _ = started(timeout_s=10.0)
    answer(stepper, (0.2, 0.2))
    stepper.reader_matched()
    began = wall.now
    wall.now = began + 0.25
    assert stepper.deadline_tick() is TickAnswer.REOFFER
    wall.now = began + 9.99
    assert stepper.deadline_tick() is TickAnswer.REOFFER
    assert stepper.reoffers == 2 and stepper.missed_commands == 0 and stepper.k == 1
    wall.now = began + 10.0
    assert stepper.deadline_tick() is TickAnswer.STEP_OVERDUE
    assert stepper.missed_commands == 1 and stepper.reoffers == 2
    before = stepper.sample.servo_angle_rad
    stepper.step()  # holding the last command: the servos go on towards 0.2
    assert stepper.k == 2
    assert all(b < a < 0.2 for a, b in zip(stepper.sample.servo_angle_rad, before, strict=True))
    # The new step's deadline runs from its own start.
    assert stepper.deadline_tick() is TickAnswer.REOFFER


def test_a_slow_answer_with_every_reader_matched_is_waited_for_not_offered_twice():
    """On a loaded machine the controller may take longer than the re-offer period
    to answer: each reader has the offer already (reliable), so a second copy would
    only be a duplicate sample in every recorder's bag."""
    stepper, wall, _ = started(timeout_s=10.0)
    for _ in range(2):  # step 2: the first no reader matched during or just before
        answer(stepper, (0.0, 0.0))
    for _ in range(20):  # 5 s unanswered
        wall.now += 0.25
        assert stepper.deadline_tick() is TickAnswer.WAIT
    assert stepper.reoffers == 0 and stepper.missed_commands == 0 and stepper.k == 2
    wall.now += 5.0  # still overdue at the timeout, as before
    assert stepper.deadline_tick() is TickAnswer.STEP_OVERDUE


@pytest.mark.parametrize("matched_before", [0, 1])
def test_a_reader_that_matched_during_this_step_or_the_one_before_gets_it_again(
        matched_before):
    stepper, wall, _ = started(timeout_s=10.0)
    for _ in range(3 - matched_before):
        answer(stepper, (0.0, 0.0))
    stepper.reader_matched()
    for _ in range(matched_before):
        answer(stepper, (0.0, 0.0))
    wall.now += 0.25
    assert stepper.deadline_tick() is TickAnswer.REOFFER and stepper.reoffers == 1
    answer(stepper, (0.0, 0.0))  # two steps after the match: nothing again
    wall.now += 0.25
    expected = TickAnswer.WAIT if matched_before else TickAnswer.REOFFER
    assert stepper.deadline_tick() is expected


def test_t_0_is_offered_again_for_as_long_as_it_takes():
    stepper, wall, _ = started(timeout_s=10.0)
    wall.now += 1000.0
    assert stepper.deadline_tick() is TickAnswer.REOFFER
    assert stepper.missed_commands == 0 and stepper.k == 0


def test_a_silent_controller_makes_the_plant_hold_and_its_return_resumes_the_steps():
    stepper, wall, _ = started(timeout_s=0.25)
    answer(stepper, (0.1, -0.1))
    for _ in range(5):  # the controller is gone: every step is overdue
        wall.now += 0.25
        assert stepper.deadline_tick() is TickAnswer.STEP_OVERDUE
        stepper.step()
    assert stepper.missed_commands == 5 and stepper.k == 6
    assert stepper.held_command == (0.1, -0.1)
    for _ in range(50):  # a controller answers again, at once
        answer(stepper, (0.0, 0.0))
    assert stepper.missed_commands == 5 and stepper.k == 56


def test_without_contact_a_step_goes_on_at_once_and_holds_what_comes_meanwhile():
    """The ball off the plate: nothing is measured, so nothing is awaited; the
    controller levelling the plate sends commands for stamps not offered."""
    stepper, _, _ = started(initial=OFF_PLATE)
    assert not stepper.sample.contact and not stepper.awaiting
    assert stepper.deadline_tick() is TickAnswer.STEP
    assert stepper.reoffers == 0 and stepper.missed_commands == 0
    assert stepper.command(stepper.t_ns, (0.1, -0.1)) is CommandAnswer.HELD
    for _ in range(25):
        assert stepper.deadline_tick() is TickAnswer.STEP
        stepper.step()
    assert math.dist(stepper.sample.servo_angle_rad, (0.1, -0.1)) < 0.01


def test_live_settings_take_effect_at_the_next_step():
    stepper, wall, _ = started(timeout_s=10.0)
    answer(stepper, (0.0, 0.0))
    quick = LiveSettings(ON_PLATE, 10.0, 0.5)
    stepper.propose(quick)
    wall.now += 0.6
    assert stepper.deadline_tick() is TickAnswer.REOFFER  # step 1 keeps its 10 s
    assert stepper.settings.lockstep_command_timeout_s == 10.0
    answer(stepper, (0.0, 0.0))
    assert stepper.settings is quick
    wall.now += 0.6
    assert stepper.deadline_tick() is TickAnswer.STEP_OVERDUE


def test_answered_at_every_stamp_the_stepper_is_the_ros_free_loop_bit_for_bit():
    """What the lockstep graph does: the controller answers each offered sample of t_k
    with the reference of t_k.  The measurements and commands are those of
    ``closed_loop.simulate`` (which ``make demo``'s bit-identity check uses)."""
    params = ALGORITHMS["consecutive"][0]()
    setup = LoopSetup(ReferenceConfig(trajectory="circle", h=0.02), "consecutive",
                      params, params, seed=3, initial_position=(0.01, -0.02))
    offline = simulate(setup, 2.0)
    law = ALGORITHMS["consecutive"][1](params, params)
    reference = ReferenceGenerator(setup.reference, time_origin=0.0)
    rig = SimulatedRig(setup.plant, setup.screen, seed=setup.seed)
    stepper, _, _ = make(initial=setup.initial_position, rig=rig)
    stepper.start_tick(connected=True)
    t_meas, ys, us = [], [], []
    while stepper.t_ns <= 2_000_000_000:
        t = stepper.t_ns * 1e-9
        ref = reference.sample(t)
        assert stepper.sample.contact
        u = law.step(t, stepper.sample.position_m, ref.position, ref.acceleration)
        t_meas.append(t)
        ys.append(stepper.sample.position_m)
        us.append(u)
        answer(stepper, u)
    assert np.array_equal(np.array(t_meas), offline.t_meas)
    assert np.array_equal(np.array(ys), offline.y)
    assert np.array_equal(np.array(us), offline.u)
    assert stepper.physics_ns > 0


# --------------------------------------------------------------------- reset

def test_reset_puts_the_ball_at_the_initial_position_at_rest_with_the_servos_level():
    stepper, _, _ = started()
    for _ in range(25):
        answer(stepper, (0.3, 0.3))  # the ball rolls off the centre, the plate tilted
    assert math.hypot(*stepper.sample.true_position_m) > 0.03
    stepper.propose(LiveSettings((0.05, -0.03), 10.0, 10.0))
    k = stepper.k
    # A command is awaited (the ball was on): its answer steps from the reset state.
    assert stepper.reset() is False
    assert stepper.settings.initial_position == (0.05, -0.03)
    assert stepper.sample.true_position_m == pytest.approx((0.05, -0.03))
    assert stepper.sample.servo_angle_rad == (0.0, 0.0) and stepper.held_command == (0.0, 0.0)
    assert math.dist(stepper.sample.position_m, (0.05, -0.03)) < 0.005  # what the screen says
    assert stepper.k == k and stepper.awaiting
    answer(stepper, (0.0, 0.0))
    assert math.dist(stepper.sample.true_position_m, (0.05, -0.03)) < 1e-3


def test_a_reset_with_no_command_awaited_offers_the_step_again():
    stepper, _, _ = started(initial=OFF_PLATE)
    stepper.propose(LiveSettings(ON_PLATE, 10.0, 10.0))
    assert stepper.reset() is True  # the node offers the new sample of t_k
    assert stepper.sample.contact and stepper.awaiting


def test_a_reset_before_t_0_or_in_realtime_offers_nothing_at_once():
    before_start, _, _ = make(initial=OFF_PLATE)
    assert before_start.reset() is False and not before_start.awaiting
    realtime, _, _ = make(lockstep=False)
    assert realtime.reset() is False


# ------------------------------------------------------------------ realtime

def test_realtime_steps_on_every_tick_and_stamps_each_sample_with_the_node_clock():
    stepper, wall, stamps = make(lockstep=False)
    assert stepper.started and stepper.started_s is None
    first = wall.now
    for i in range(3):
        stamps.now += 20_000_000 + i
        assert stepper.realtime_tick() == stamps.now
        wall.now += 0.02
    assert stepper.k == 3 and stepper.started_s == first


def test_realtime_holds_the_latest_command_whatever_its_stamp():
    stepper, _, _ = make(lockstep=False)
    assert stepper.command(123, (0.3, 0.3)) is CommandAnswer.HELD
    assert stepper.command(7, (0.1, -0.1)) is CommandAnswer.HELD
    for _ in range(25):
        stepper.realtime_tick()
    assert math.dist(stepper.sample.servo_angle_rad, (0.1, -0.1)) < 0.01


def test_realtime_counts_every_unanswered_sample_as_a_deadline_miss():
    stepper, _, stamps = make(lockstep=False)
    for _ in range(20):
        stamps.now += H_NS
        stepper.realtime_tick()
    assert stepper.deadline_misses == 19  # the 20th sample's tick has not come yet
    assert not stepper.answer_delays_ns
    stamp = stamps.now
    stamps.now += 3_000_000
    stepper.command(stamp - H_NS, (0.0, 0.0))  # an answer to an older sample: no answer
    stepper.command(stamp, (0.0, 0.0))
    stepper.command(stamp, (0.0, 0.0))  # a repeat is not timed twice
    assert list(stepper.answer_delays_ns) == [3_000_000]  # publish to arrival
    stamps.now += H_NS
    stepper.realtime_tick()
    assert stepper.deadline_misses == 19
    stamps.now += H_NS
    stepper.realtime_tick()  # this one's sample was not answered
    assert stepper.deadline_misses == 20


def test_realtime_samples_without_contact_await_no_command():
    stepper, _, _ = make(lockstep=False, initial=OFF_PLATE)
    for _ in range(5):
        stepper.realtime_tick()
    assert stepper.deadline_misses == 0


def test_realtime_live_settings_take_effect_at_the_next_tick():
    stepper, _, _ = make(lockstep=False)
    new = LiveSettings((0.05, 0.0), 20.0, 1.0)
    stepper.propose(new)
    assert stepper.settings is not new
    stepper.realtime_tick()
    assert stepper.settings is new


def test_the_delay_window_keeps_the_latest_delays():
    clock = Clock(0)
    stepper = PlantStepper(SimulatedRig(seed=1), H_NS, LiveSettings(ON_PLATE, 10.0, 10.0),
                           lockstep=False, discovery_s=0.0, wall_clock_s=Clock(0.0),
                           stamp_clock_ns=clock, delay_window=3)
    for i in range(5):
        clock.now = i * H_NS
        stamp = stepper.realtime_tick()
        clock.now += i
        stepper.command(stamp, (0.0, 0.0))
    assert list(stepper.answer_delays_ns) == [2, 3, 4]


# ------------------------------------------------------------------- decoding

def test_a_command_is_read_by_joint_name_or_in_joint_order():
    assert servo_command(["servo_y", "servo_x"], [0.2, -0.1]) == (-0.1, 0.2)
    assert servo_command([], [0.3, 0.4]) == (0.3, 0.4)
    assert servo_command(["servo_x", "other", "servo_y"], [1.0, 9.0, 2.0]) == (1.0, 2.0)


@pytest.mark.parametrize("names, positions", [
    (["servo_x"], [0.1]), (["servo_x", "wrist"], [0.1, 0.2]), ([], [0.1]),
    (["servo_x", "servo_y"], [0.1]),
])
def test_a_command_without_both_servo_positions_is_refused(names, positions):
    # What the plant logs: "servo/command dropped: it needs positions for …".
    with pytest.raises(MissingJointPositionsError, match="needs positions for servo_x, servo_y"):
        servo_command(names, positions)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_a_non_finite_command_is_refused(bad):
    with pytest.raises(NonFiniteCommandError, match=re.escape(f"non-finite command (0.0, {bad})")):
        servo_command(["servo_x", "servo_y"], [0.0, bad])


# --------------------------------------------------------------- live values

def test_live_settings_accept_a_start_on_the_plate():
    s = build_live_settings({"initial_position": [0.05, -0.03], "markers_rate_hz": 0.0,
                             "lockstep_command_timeout_s": 0.25}, (0.152, 0.114))
    assert s == LiveSettings((0.05, -0.03), 0.0, 0.25)


@pytest.mark.parametrize("change, name", [
    ({"initial_position": [math.nan, 1e9]}, "initial_position"),
    ({"initial_position": [0.3, 0.0]}, "initial_position"),
    ({"initial_position": [0.0, -0.114]}, "initial_position"),  # on the edge: off
    ({"markers_rate_hz": -1.0}, "markers_rate_hz"),
    ({"lockstep_command_timeout_s": 0.0}, "lockstep_command_timeout_s"),
])
def test_live_settings_refuse_a_value_naming_it(change, name):
    values = {"initial_position": [0.0, 0.0], "markers_rate_hz": 10.0,
              "lockstep_command_timeout_s": 10.0, **change}
    with pytest.raises(ValueError, match=name):
        build_live_settings(values, (0.152, 0.114))


@pytest.mark.parametrize("lockstep", [True, False])
def test_stop_at_ends_a_lockstep_run_with_the_sample_of_its_last_step(lockstep):
    """stop_at 10 periods: t_0 … t_10 are offered, t_10 is the end; realtime ignores it."""
    stepper = PlantStepper(SimulatedRig(seed=1), H_NS, LiveSettings(ON_PLATE, 10.0, 10.0),
                           lockstep=lockstep, discovery_s=0.0, stop_at_ns=10 * H_NS)
    ends = []
    for _ in range(10):
        ends.append(stepper.at_end)
        stepper.step()
    assert ends == [False] * 10 and stepper.t_ns == 10 * H_NS
    assert stepper.at_end is lockstep
    never = PlantStepper(SimulatedRig(seed=1), H_NS, LiveSettings(ON_PLATE, 10.0, 10.0),
                         lockstep=True, discovery_s=0.0)
    for _ in range(20):
        never.step()
    assert not never.at_end


class _FakeWall:
    def __init__(self) -> None:
        self.now_s = 100.0

    def __call__(self) -> float:
        return self.now_s


def test_the_pacer_holds_each_step_to_its_due_wall_time_at_the_given_pace():
    wall = _FakeWall()
    pacer = Pacer(2.0, wall_clock_s=wall)  # 2 sim s per wall s
    assert pacer.wait_s(0.02) == 0.0  # the first step anchors the pace
    assert pacer.wait_s(0.04) == pytest.approx(0.01)  # 0.02 sim s later: due 10 ms on
    wall.now_s += 0.004
    assert pacer.wait_s(0.04) == pytest.approx(0.006)
    wall.now_s += 0.3  # 1.02 sim s is due 0.5 s after the anchor: 0.196 s from now
    assert pacer.wait_s(1.02) == pytest.approx(0.196)


def test_an_unpaced_pacer_never_waits():
    wall = _FakeWall()
    pacer = Pacer(0.0, wall_clock_s=wall)
    assert [pacer.wait_s(k * 0.02) for k in range(1, 5)] == [0.0] * 4


def test_a_pacer_behind_by_more_than_its_lag_starts_afresh_instead_of_rushing():
    wall = _FakeWall()
    pacer = Pacer(1.0, wall_clock_s=wall, max_lag_s=0.5)
    pacer.wait_s(0.0)
    wall.now_s += 2.0  # a pause: 2 s of wall for no sim time
    assert pacer.wait_s(0.02) == 0.0  # re-anchored here, not 1.98 s of backlog
    assert pacer.wait_s(0.04) == pytest.approx(0.02)  # paced again from the new anchor
    wall.now_s += 0.3  # behind, but within the lag: no wait, no re-anchor
    assert pacer.wait_s(0.06) == 0.0
    assert pacer.wait_s(0.40) == pytest.approx(0.38 - 0.3)


def test_a_pacer_refuses_a_negative_or_non_finite_pace():
    for pace in (-1.0, math.nan, math.inf):
        with pytest.raises(ValueError, match="lockstep_pace"):
            Pacer(pace)


def test_a_start_on_the_plate_edge_or_past_a_limit_is_refused():
    base = {"initial_position": [0.0, 0.0], "markers_rate_hz": 10.0,
            "lockstep_command_timeout_s": 10.0}
    for change in ({"initial_position": [0.152, 0.0]}, {"initial_position": [0.0, -0.114]},
                   {"markers_rate_hz": 100.5}, {"lockstep_command_timeout_s": 600.5}):
        with pytest.raises(ValueError, match=next(iter(change))):
            build_live_settings({**base, **change}, (0.152, 0.114))
    edge = build_live_settings({**base, "markers_rate_hz": 100.0,
                                "lockstep_command_timeout_s": 600.0}, (0.152, 0.114))
    assert (edge.markers_rate_hz, edge.lockstep_command_timeout_s) == (100.0, 600.0)


def test_a_fresh_stepper_holds_the_plate_level_and_has_counted_nothing():
    stepper, _, _ = make()
    assert stepper.held_command == (0.0, 0.0)
    assert stepper.physics_ns == 0 and stepper.late_commands == 0


def test_the_physics_time_adds_up_each_steps_own(monkeypatch):
    ticks = iter(range(0, 10**9, 1000))  # each reading 1 µs after the last
    monkeypatch.setattr(lockstep_module.time, "perf_counter_ns", lambda: next(ticks))
    stepper, _, _ = started()
    for _ in range(5):
        answer(stepper, (0.0, 0.0))
    assert stepper.physics_ns == 5 * 1000


def test_an_answered_step_is_not_awaited_and_late_commands_add_up():
    stepper, _, _ = started()
    assert stepper.command(stepper.t_ns, (0.0, 0.0)) is CommandAnswer.STEP
    assert not stepper.awaiting and stepper.deadline_tick() is TickAnswer.STEP
    stepper.step()
    for _ in range(3):
        assert stepper.command(0, (0.1, 0.1)) is CommandAnswer.LATE
    assert stepper.late_commands == 3


def test_without_a_controller_the_stepper_starts_at_its_default_start_timeout():
    wall = Clock(1000.0)
    stepper = PlantStepper(SimulatedRig(seed=1), H_NS, LiveSettings(ON_PLATE, 10.0, 10.0),
                           lockstep=True, discovery_s=0.0, wall_clock_s=wall)
    wall.now += 30.0
    assert stepper.start_tick(connected=False) is StartAnswer.WAIT
    wall.now += 0.5
    assert stepper.start_tick(connected=False) is StartAnswer.START_UNCONNECTED


def test_the_default_pacer_starts_afresh_after_half_a_second_behind():
    wall = _FakeWall()
    pacer = Pacer(1.0, wall_clock_s=wall)
    pacer.wait_s(0.0)
    wall.now_s += 0.02 + 0.45  # 0.45 s behind: within the lag, no wait, no new anchor
    assert pacer.wait_s(0.02) == 0.0
    assert pacer.wait_s(0.6) == pytest.approx(0.6 - 0.47)
    wall.now_s += 1.2  # 1.03 s behind 0.64's due time: past the lag
    assert pacer.wait_s(0.64) == 0.0  # re-anchored here
    assert pacer.wait_s(0.66) == pytest.approx(0.02)
