"""The controller's pairing of measurement and reference (ballplate_control.pairing).

What the controller node does with each input follows from the decision asserted
here: READY is a command for that stamp computed from the sample given, WAIT arms the
sync timeout, REPEAT re-sends the last command, DROPPED is counted and logged, and
the counters are the node's diagnostics values (docs/interfaces.md, "Lockstep timing").
"""

from __future__ import annotations

import math

import pytest

from ballplate_control.pairing import (
    NON_FINITE_MEASUREMENT,
    NON_FINITE_REFERENCE,
    OFF_PLATE_MEASUREMENT,
    Action,
    MeasurementPairing,
    Sample,
    pairing_mode,
)

H_NS = 20_000_000
BOUND_M = (0.15, 0.11)
BALL = (0.03, -0.01)


def stamp(k: int) -> int:
    return k * H_NS


def ref_at(k: int) -> tuple[float, float]:
    """A reference that tells its stamp by its value."""
    return (0.001 * k, -0.002 * k)


def pairing(mode: str = "exact", uses_accel: bool = False) -> MeasurementPairing:
    return MeasurementPairing(mode, BOUND_M, uses_accel)


def answered(p: MeasurementPairing, k: int, y=BALL) -> Sample:
    """Step k as the lockstep graph offers it: reference, then measurement."""
    p.on_reference(stamp(k), ref_at(k))
    decision = p.on_measurement(stamp(k), y)
    assert decision.action is Action.READY, decision
    return decision.sample


# ------------------------------------------------------------------ exact pairing

def test_a_measurement_waits_for_the_reference_of_its_own_stamp_and_gets_it():
    p = pairing()
    assert p.on_reference(stamp(0), ref_at(0)).action is Action.NOTHING  # nobody waits
    # The latest reference is of another stamp: not the one to track.
    assert p.on_measurement(stamp(1), BALL).action is Action.WAIT
    assert p.on_reference(stamp(2), ref_at(2)).action is Action.WAIT
    decision = p.on_reference(stamp(1), ref_at(1))
    assert decision.action is Action.READY and not decision.fell_back
    assert decision.sample == Sample(stamp(1), BALL, ref_at(1), (0.0, 0.0))
    assert decision.sample.t == pytest.approx(0.02, abs=1e-15)
    # Answered once: a later reference of that stamp steps nothing.
    assert p.on_reference(stamp(1), ref_at(1)).action is Action.NOTHING
    assert p.fallbacks == 0


def test_a_reference_that_came_first_is_paired_by_stamp_not_by_arrival():
    p = pairing()
    for k in range(5):
        p.on_reference(stamp(k), ref_at(k))
    decision = p.on_measurement(stamp(2), BALL)
    assert decision.action is Action.READY
    assert decision.sample.t_ns == stamp(2) and decision.sample.y_m == ref_at(2)


def test_every_answer_carries_the_stamp_and_values_of_its_measurement():
    p = pairing()
    for k in range(40):
        y = (0.02 * math.sin(0.07 * k), -0.01 + 0.015 * math.cos(0.05 * k))
        sample = answered(p, k, y)
        assert (sample.t_ns, sample.y, sample.y_m) == (stamp(k), y, ref_at(k))


def test_exact_pairing_waits_for_the_acceleration_of_the_stamp_when_the_law_uses_it():
    p = pairing(uses_accel=True)
    p.on_reference(stamp(1), ref_at(1))
    assert p.on_measurement(stamp(1), BALL).action is Action.WAIT
    assert p.on_accel(stamp(0), (9.0, 9.0)).action is Action.WAIT  # another stamp's
    decision = p.on_accel(stamp(1), (0.2, -0.2))
    assert decision.action is Action.READY
    assert decision.sample.y_m == ref_at(1) and decision.sample.ydd_m == (0.2, -0.2)
    # Acceleration and reference first: answered on the measurement.
    p.on_accel(stamp(2), (0.3, 0.1))
    p.on_reference(stamp(2), ref_at(2))
    decision = p.on_measurement(stamp(2), BALL)
    assert decision.action is Action.READY and decision.sample.ydd_m == (0.3, 0.1)


def test_a_law_without_the_acceleration_is_answered_on_the_reference_alone():
    p = pairing(uses_accel=False)
    p.on_reference(stamp(1), ref_at(1))
    decision = p.on_measurement(stamp(1), BALL)
    assert decision.action is Action.READY and decision.sample.ydd_m == (0.0, 0.0)


def test_a_newer_measurement_replaces_the_one_waiting():
    p = pairing()
    assert p.on_measurement(stamp(1), BALL).action is Action.WAIT
    assert p.on_measurement(stamp(2), (0.04, 0.0)).action is Action.WAIT
    assert p.on_reference(stamp(1), ref_at(1)).action is Action.WAIT  # 1 is not answered
    decision = p.on_reference(stamp(2), ref_at(2))
    assert decision.sample == Sample(stamp(2), (0.04, 0.0), ref_at(2), (0.0, 0.0))


# ---------------------------------------------------------------- sync timeout

def test_past_the_sync_timeout_the_latest_reference_answers_and_is_counted():
    p = pairing()
    p.on_reference(stamp(0), ref_at(0))
    p.on_reference(stamp(1), ref_at(1))
    assert p.on_measurement(stamp(3), BALL).action is Action.WAIT
    decision = p.on_sync_timeout()
    assert decision.action is Action.READY and decision.fell_back
    assert decision.sample.t_ns == stamp(3) and decision.sample.y_m == ref_at(1)
    assert p.fallbacks == 1
    assert p.on_sync_timeout().action is Action.NOTHING  # nothing waits any more
    p.on_measurement(stamp(4), BALL)
    p.on_sync_timeout()
    assert p.fallbacks == 2


def test_a_timeout_with_the_reference_but_no_acceleration_is_no_fallback():
    p = pairing(uses_accel=True)
    p.on_accel(stamp(0), (0.5, -0.5))
    p.on_reference(stamp(1), ref_at(1))
    assert p.on_measurement(stamp(1), BALL).action is Action.WAIT
    decision = p.on_sync_timeout()
    assert decision.action is Action.READY and not decision.fell_back
    assert decision.sample.y_m == ref_at(1)  # its own reference
    assert decision.sample.ydd_m == (0.5, -0.5)  # the latest acceleration
    assert p.fallbacks == 0


def test_with_no_reference_at_all_a_measurement_waits_for_one():
    p = pairing()
    assert p.on_measurement(stamp(0), BALL).action is Action.WAIT
    assert p.on_sync_timeout().action is Action.NOTHING  # nothing sensible to track
    assert p.fallbacks == 0
    # Still waiting: a reference of another stamp re-arms the timeout, whose end
    # answers with it.
    assert p.on_reference(stamp(5), ref_at(5)).action is Action.WAIT
    decision = p.on_sync_timeout()
    assert decision.action is Action.READY and decision.sample.y_m == ref_at(5)
    assert p.fallbacks == 1


# ----------------------------------------------------------------- latest mode

def test_latest_pairing_answers_at_once_with_the_newest_reference_uncounted():
    p = pairing(mode="latest", uses_accel=True)
    p.on_reference(stamp(0), ref_at(0))
    p.on_reference(stamp(1), ref_at(1))
    p.on_accel(stamp(1), (0.1, 0.2))
    p.on_accel(stamp(2), (0.3, 0.4))
    decision = p.on_measurement(stamp(1), BALL)
    assert decision.action is Action.READY and not decision.fell_back
    assert decision.sample.y_m == ref_at(1)
    assert decision.sample.ydd_m == (0.1, 0.2)  # the acceleration of its stamp, if any
    decision = p.on_measurement(stamp(5), BALL)  # no reference of stamp 5: the latest
    assert decision.action is Action.READY and not decision.fell_back
    assert decision.sample.y_m == ref_at(1) and decision.sample.ydd_m == (0.3, 0.4)
    assert p.fallbacks == 0


def test_latest_pairing_takes_the_reference_received_last_even_for_a_stamp_seen_before():
    p = pairing(mode="latest")
    p.on_reference(stamp(4), ref_at(4))
    p.on_reference(stamp(4), (0.06, 0.06))  # the same stamp again, a new value
    assert p.on_measurement(stamp(4), BALL).sample.y_m == (0.06, 0.06)


def test_latest_pairing_with_no_reference_yet_answers_nothing_until_one_comes():
    p = pairing(mode="latest")
    assert p.on_measurement(stamp(0), BALL).action is Action.NOTHING
    decision = p.on_reference(stamp(0), ref_at(3))
    assert decision.action is Action.READY
    assert decision.sample.t_ns == stamp(0) and decision.sample.y_m == ref_at(3)


@pytest.mark.parametrize("reference_sync, sim_time, mode", [
    ("exact", False, "exact"), ("exact", True, "exact"), ("auto", True, "exact"),
    ("auto", False, "stamp"), ("stamp", True, "stamp"), ("latest", True, "latest"),
    ("latest", False, "latest")])
def test_auto_waits_for_the_stamp_on_sim_time_and_takes_it_at_once_on_the_wall_clock(
        reference_sync, sim_time, mode):
    assert pairing_mode(reference_sync, sim_time) == mode


@pytest.mark.parametrize("mode", ["soon", "", "Exact", "auto"])
def test_an_unknown_mode_is_refused(mode):
    with pytest.raises(ValueError, match="is not one of exact, stamp, latest"):
        MeasurementPairing(mode, BOUND_M, uses_accel=False)
    p = pairing(uses_accel=True)
    p.on_accel(stamp(1), (0.7, 0.7))
    p.on_reference(stamp(1), ref_at(1))
    with pytest.raises(ValueError, match="is not one of"):
        p.configure(mode, (0.01, 0.01), uses_accel=False)
    # Nothing of the refused settings took: the mode, the bound, the stored ÿ_m.
    assert p.mode == "exact"
    assert p.on_measurement(stamp(1), BALL).sample.ydd_m == (0.7, 0.7)


def test_a_changed_mode_and_bound_apply_from_the_next_input():
    p = pairing(mode="exact")
    p.on_reference(stamp(0), ref_at(0))
    p.configure("latest", (0.2, 0.2), uses_accel=False)
    assert p.mode == "latest"
    decision = p.on_measurement(stamp(3), (0.18, -0.19))  # inside the new bound
    assert decision.action is Action.READY and decision.sample.y_m == ref_at(0)


def test_a_law_that_stops_using_the_acceleration_forgets_the_stored_ones():
    p = pairing(uses_accel=True)
    p.on_accel(stamp(1), (0.7, 0.7))
    p.on_accel(stamp(2), (0.8, 0.8))
    p.on_reference(stamp(1), ref_at(1))
    p.on_reference(stamp(2), ref_at(2))
    p.configure("exact", BOUND_M, uses_accel=False)
    assert p.on_measurement(stamp(1), BALL).sample.ydd_m == (0.0, 0.0)
    # And the latest one is gone too: a timeout answer gets no stale ÿ_m.
    p.configure("exact", BOUND_M, uses_accel=True)
    p.on_measurement(stamp(2), BALL)
    assert p.on_sync_timeout().sample.ydd_m == (0.0, 0.0)


# --------------------------------------------------------- re-offered samples

def test_a_re_offered_stamp_is_repeated_and_the_law_never_steps_twice():
    p = pairing()
    answered(p, 0)
    # The lockstep plant offers t_0 again: reference, acceleration, measurement.
    assert p.on_reference(stamp(0), ref_at(0)).action is Action.NOTHING
    assert p.on_measurement(stamp(0), BALL).action is Action.REPEAT
    assert p.on_measurement(stamp(0), BALL).action is Action.REPEAT
    assert p.on_sync_timeout().action is Action.NOTHING
    assert p.duplicates == 2 and p.restarts == 0
    assert answered(p, 1).t_ns == stamp(1)  # and the loop goes on
    assert p.duplicates == 2


# ------------------------------------------------------------------ bad inputs

@pytest.mark.parametrize("y, reason", [
    ((0.1501, 0.0), OFF_PLATE_MEASUREMENT), ((-0.1501, 0.0), OFF_PLATE_MEASUREMENT),
    ((0.0, 0.1101), OFF_PLATE_MEASUREMENT), ((0.0, -0.1101), OFF_PLATE_MEASUREMENT),
    ((1.7e308, 0.0), OFF_PLATE_MEASUREMENT),
    ((math.nan, 0.0), NON_FINITE_MEASUREMENT), ((0.0, math.nan), NON_FINITE_MEASUREMENT),
    ((math.inf, 0.0), NON_FINITE_MEASUREMENT), ((0.0, -math.inf), NON_FINITE_MEASUREMENT)])
def test_off_plate_and_non_finite_measurements_are_dropped_and_counted_by_reason(y, reason):
    p = pairing()
    p.on_reference(stamp(1), ref_at(1))
    decision = p.on_measurement(stamp(1), y)
    assert decision.action is Action.DROPPED and decision.reason == reason
    assert p.dropped == {NON_FINITE_MEASUREMENT: 0, OFF_PLATE_MEASUREMENT: 0,
                         NON_FINITE_REFERENCE: 0, reason: 1}
    # Nothing waits, nothing counts as answered: the stamp's next offer is answered.
    assert p.on_sync_timeout().action is Action.NOTHING
    assert p.on_measurement(stamp(1), BALL).action is Action.READY


def test_a_measurement_on_the_edge_of_the_plate_is_answered():
    p = pairing()
    p.on_reference(stamp(0), ref_at(0))
    assert p.on_measurement(stamp(0), (-0.15, 0.11)).action is Action.READY
    assert p.dropped[OFF_PLATE_MEASUREMENT] == 0


@pytest.mark.parametrize("y_m", [(math.nan, 0.0), (0.0, math.inf)])
def test_a_non_finite_reference_is_dropped_counted_and_never_tracked(y_m):
    p = pairing()
    decision = p.on_reference(stamp(1), y_m)
    assert decision.action is Action.DROPPED and decision.reason == NON_FINITE_REFERENCE
    assert p.dropped == {NON_FINITE_MEASUREMENT: 0, OFF_PLATE_MEASUREMENT: 0,
                         NON_FINITE_REFERENCE: 1}
    assert p.on_measurement(stamp(1), BALL).action is Action.WAIT
    assert p.on_sync_timeout().action is Action.NOTHING  # not even as the latest
    latest = pairing(mode="latest")
    latest.on_reference(stamp(1), y_m)
    assert latest.on_measurement(stamp(1), BALL).action is Action.NOTHING


@pytest.mark.parametrize("ydd_m", [(math.nan, 0.0), (0.0, -math.inf)])
def test_a_non_finite_reference_acceleration_is_dropped_and_never_fed_forward(ydd_m):
    p = pairing(uses_accel=True)
    p.on_accel(stamp(0), (0.2, -0.2))
    decision = p.on_accel(stamp(1), ydd_m)
    assert decision.action is Action.DROPPED and decision.reason == NON_FINITE_REFERENCE
    assert p.dropped[NON_FINITE_REFERENCE] == 1
    p.on_reference(stamp(1), ref_at(1))
    assert p.on_measurement(stamp(1), BALL).action is Action.WAIT  # still waits for ÿ_m(t_1)
    forced = p.on_sync_timeout()
    assert forced.action is Action.READY and forced.sample.ydd_m == (0.2, -0.2)  # the latest


def test_the_counters_are_the_diagnostics_values_and_start_at_zero():
    p = pairing()
    assert (p.duplicates, p.fallbacks, p.restarts) == (0, 0, 0)
    assert {f"dropped_{reason}": n for reason, n in p.dropped.items()} == {
        "dropped_non_finite_measurement": 0, "dropped_off_plate_measurement": 0,
        "dropped_non_finite_reference": 0}


# -------------------------------------------------------------------- restarts

def test_a_measurement_stamp_that_goes_back_restarts_and_is_answered_afresh():
    p = pairing()
    for k in range(10):
        answered(p, k)
    p.on_reference(stamp(0), (0.05, 0.05))  # the restarted reference's y_m(t_0)
    decision = p.on_measurement(stamp(0), BALL)
    assert decision.action is Action.READY and decision.restarted_from_ns == stamp(9)
    assert decision.sample.y_m == (0.05, 0.05)
    assert (p.restarts, p.duplicates) == (1, 0)
    sample = answered(p, 1)
    assert sample.t_ns == stamp(1)
    assert p.restarts == 1


def test_a_restart_forgets_the_references_stored_after_the_new_stamp():
    p = pairing()
    for k in range(6):
        answered(p, k)
    # The plant restarts at t_2 before the reference does: the old run's
    # references of t_3 … t_5 are forgotten, so t_3 waits for the new one.
    assert p.on_measurement(stamp(2), BALL).restarted_from_ns == stamp(5)
    assert p.on_measurement(stamp(3), BALL).action is Action.WAIT
    decision = p.on_reference(stamp(3), (0.09, 0.09))
    assert decision.action is Action.READY and decision.sample.y_m == (0.09, 0.09)


def test_a_restart_forgets_the_latest_reference_too():
    p = pairing(mode="latest")
    for k in range(6):
        answered(p, k)
    decision = p.on_measurement(stamp(1), BALL)
    assert decision.restarted_from_ns == stamp(5)
    assert decision.action is Action.NOTHING  # t_5's reference is the old run's
    decision = p.on_reference(stamp(1), (0.04, 0.0))
    assert decision.action is Action.READY and decision.sample.y_m == (0.04, 0.0)


def test_a_restart_is_decided_before_the_checks_of_the_measurement():
    p = pairing()
    for k in range(3):
        answered(p, k)
    decision = p.on_measurement(stamp(0), (math.nan, 0.0))
    assert decision.action is Action.DROPPED and decision.restarted_from_ns == stamp(2)
    # The restart already happened: t_0's next offer is a new sample, not a repeat.
    decision = p.on_measurement(stamp(0), BALL)
    assert decision.action is Action.READY and decision.restarted_from_ns is None
    assert (p.restarts, p.duplicates) == (1, 0)


def test_a_reference_stamp_that_goes_back_forgets_what_came_after_it_without_a_restart():
    p = pairing(uses_accel=True)
    for k in range(6):
        p.on_reference(stamp(k), ref_at(k))
        p.on_accel(stamp(k), (0.1 * k, 0.0))
    p.on_reference(stamp(1), (0.07, 0.07))  # the reference started again
    # What was stored up to the new stamp stays: t_1's acceleration.
    decision = p.on_measurement(stamp(1), BALL)
    assert decision.sample.y_m == (0.07, 0.07) and decision.sample.ydd_m == (0.1, 0.0)
    p.on_reference(stamp(3), (0.08, 0.08))
    assert p.on_measurement(stamp(3), BALL).action is Action.WAIT  # t_3's ÿ_m is gone
    decision = p.on_accel(stamp(3), (0.9, 0.9))
    assert decision.sample.y_m == (0.08, 0.08) and decision.sample.ydd_m == (0.9, 0.9)
    assert p.restarts == 0


def test_the_period_check_sees_only_this_runs_accepted_stamps():
    p = pairing()
    for k in range(30):
        answered(p, k)
    assert p.measurement_stamps_ns == [stamp(k) for k in range(5, 30)]
    assert p.reference_stamps_ns == [stamp(k) for k in range(5, 30)]
    p.on_measurement(stamp(30), (math.nan, 0.0))
    p.on_reference(stamp(31), (math.nan, 0.0))
    assert p.measurement_stamps_ns[-1] == stamp(29) and p.reference_stamps_ns[-1] == stamp(29)
    p.on_measurement(stamp(0), BALL)  # a restart
    assert p.measurement_stamps_ns == [stamp(0)] and p.reference_stamps_ns == []
    p.on_reference(stamp(0), ref_at(0))
    p.on_reference(stamp(1), ref_at(1))
    p.on_measurement(stamp(1), BALL)
    p.on_reference(stamp(0), ref_at(0))  # the reference goes back: both start afresh
    assert p.reference_stamps_ns == [stamp(0)] and p.measurement_stamps_ns == []


# ------------------------------------------------------------------- history

def test_the_last_200_references_are_kept_for_pairing():
    p = pairing()
    for k in range(200):
        p.on_reference(stamp(k), ref_at(k))
    assert p.on_measurement(stamp(0), BALL).sample.y_m == ref_at(0)
    p = pairing()
    for k in range(201):
        p.on_reference(stamp(k), ref_at(k))
    assert p.on_measurement(stamp(0), BALL).action is Action.WAIT  # the oldest is gone
    assert p.on_measurement(stamp(1), BALL).sample.y_m == ref_at(1)


def test_the_last_200_accelerations_are_kept_for_pairing():
    def first_sample_waits(accelerations: int) -> bool:
        p = pairing(uses_accel=True)
        for k in range(200):
            p.on_reference(stamp(k), ref_at(k))
        for k in range(accelerations):
            p.on_accel(stamp(k), (0.01 * k, 0.0))
        return p.on_measurement(stamp(0), BALL).action is Action.WAIT

    assert not first_sample_waits(200)
    assert first_sample_waits(201)


# ------------------------------------------------------------------ stamp mode

def test_stamp_pairing_answers_at_once_with_the_reference_at_the_measurements_stamp():
    p = pairing(mode="stamp", uses_accel=True)
    for k in range(4):  # a straight path: its parabola is the line itself
        p.on_reference(stamp(k), ref_at(k))
        p.on_accel(stamp(k), (0.25 * k, 0.0))
    decision = p.on_measurement(stamp(2) + H_NS // 4, BALL)  # between two: their line
    assert decision.action is Action.READY and not decision.fell_back
    assert decision.sample.y_m == pytest.approx(ref_at(2.25), abs=1e-12)
    assert decision.sample.ydd_m == pytest.approx((0.5625, 0.0), abs=1e-12)
    decision = p.on_measurement(stamp(3) + H_NS // 2, BALL)  # half a period past the newest
    assert decision.action is Action.READY and not decision.fell_back
    assert decision.sample.y_m == pytest.approx(ref_at(3.5), abs=1e-12)
    assert decision.sample.ydd_m == (0.75, 0.0)  # ÿ_m is held, not extrapolated
    assert p.reference_track.extrapolated == 1 and p.reference_track.interpolated == 1
    assert p.fallbacks == 0


def test_stamp_pairing_with_no_reference_yet_answers_nothing_until_one_comes():
    p = pairing(mode="stamp")
    assert p.on_measurement(stamp(5), BALL).action is Action.NOTHING
    decision = p.on_reference(stamp(0), ref_at(0))
    assert decision.action is Action.READY and decision.sample.y_m == ref_at(0)


def test_stamp_pairing_forgets_the_references_of_a_restarted_run():
    p = pairing(mode="stamp")
    for k in range(10, 14):
        p.on_reference(stamp(k), ref_at(k))
    answered_stamp = p.on_measurement(stamp(13), BALL).sample.t_ns
    decision = p.on_measurement(stamp(2), BALL)  # the plant restarted
    assert decision.restarted_from_ns == answered_stamp
    assert decision.action is Action.NOTHING  # nothing of the new run yet
    p.on_reference(stamp(2), (0.5, 0.5))
    assert p.on_measurement(stamp(3), BALL).sample.y_m == (0.5, 0.5)


def test_a_switch_to_stamp_pairing_has_the_references_received_before_it():
    p = pairing(mode="latest")
    for k in range(4):
        p.on_reference(stamp(k), ref_at(k))
    assert p.on_measurement(stamp(1), BALL).sample.y_m == ref_at(3)
    p.configure("stamp", BOUND_M, uses_accel=False)
    assert p.on_measurement(stamp(2), BALL).sample.y_m == ref_at(2)


def test_stamp_pairing_without_any_acceleration_feeds_forward_nothing():
    p = pairing(mode="stamp", uses_accel=True)
    p.on_reference(stamp(0), ref_at(0))
    decision = p.on_measurement(stamp(0) + H_NS // 2, BALL)
    assert decision.sample.ydd_m == (0.0, 0.0) and decision.sample.y == BALL


# ------------------------------------------------ counters and edges, each mode

def test_each_drop_is_counted_not_only_the_first():
    p = pairing(uses_accel=True)
    for k in range(3):
        p.on_reference(stamp(k), (math.nan, 0.0))
        p.on_accel(stamp(k), (0.0, math.inf))
        p.on_measurement(stamp(k), (math.nan, 0.0))
        p.on_measurement(stamp(k), (0.5, 0.0))
    assert p.dropped == {NON_FINITE_MEASUREMENT: 3, OFF_PLATE_MEASUREMENT: 3,
                         NON_FINITE_REFERENCE: 6}


def test_each_restart_is_counted():
    p = pairing()
    for _ in range(3):
        answered(p, 5)
        p.on_reference(stamp(2), ref_at(2))
        assert p.on_measurement(stamp(2), BALL).restarted_from_ns == stamp(5)
    assert p.restarts == 3


def test_restarts_one_after_another_each_answered_from_what_is_stored_for_them():
    p = pairing(mode="exact")
    for k in range(7):
        answered(p, k)
    # The plant restarts at t_2, then at t_1: each answered at once with the stored
    # reference of its stamp; the old run's later ones (and the latest) are forgotten.
    for k in (2, 1):
        decision = p.on_measurement(stamp(k), BALL)
        assert decision.restarted_from_ns is not None
        assert decision.action is Action.READY and decision.sample.y_m == ref_at(k)
    assert p.restarts == 2
    assert p.on_measurement(stamp(3), BALL).action is Action.WAIT


def test_latest_pairing_after_a_restart_keeps_the_reference_of_the_restart_stamp():
    p = pairing(mode="latest")
    for k in range(6):
        p.on_reference(stamp(k), ref_at(k))
    p.on_measurement(stamp(8), BALL)
    decision = p.on_measurement(stamp(5), BALL)  # the plant restarted at t_5
    assert decision.restarted_from_ns == stamp(8) and decision.sample.y_m == ref_at(5)


def test_a_restart_on_a_refused_measurement_leaves_nothing_of_the_old_run_waiting():
    p = pairing(mode="exact")
    answered(p, 5)
    p.on_measurement(stamp(6), BALL)  # waits for its reference
    decision = p.on_measurement(stamp(2), (0.9, 0.0))  # back in time, and off the plate
    assert decision.action is Action.DROPPED and decision.restarted_from_ns == stamp(5)
    assert p.on_reference(stamp(6), ref_at(6)).action is Action.NOTHING
    assert p.on_sync_timeout().action is Action.NOTHING


def test_a_reference_offered_again_for_its_stamp_keeps_the_period_history():
    p = pairing(mode="exact")
    for k in range(5):
        answered(p, k)
    p.on_reference(stamp(4), ref_at(4))  # the same stamp again
    assert p.reference_stamps_ns == [stamp(k) for k in range(5)] + [stamp(4)]
    assert p.measurement_stamps_ns == [stamp(k) for k in range(5)]


def test_a_changed_bound_applies_to_each_axis_its_own():
    p = pairing(mode="latest")
    p.on_reference(stamp(0), ref_at(0))
    p.configure("latest", (0.2, 0.05), uses_accel=False)
    assert p.on_measurement(stamp(1), (0.18, 0.0)).action is Action.READY
    assert p.on_measurement(stamp(2), (0.0, 0.06)).reason == OFF_PLATE_MEASUREMENT


def test_a_law_that_keeps_using_the_acceleration_keeps_the_stored_ones():
    p = pairing(uses_accel=True)
    p.on_accel(stamp(1), (0.7, 0.7))
    p.on_reference(stamp(1), ref_at(1))
    p.configure("exact", (0.2, 0.2), uses_accel=True)  # another bound, ÿ_m still used
    assert p.on_measurement(stamp(1), BALL).sample.ydd_m == (0.7, 0.7)
