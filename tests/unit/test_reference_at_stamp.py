"""The reference at a measurement's stamp (ballplate_control.reference_at_stamp).

On the wall clock the controller answers each sample at once with the reference at the
sample's own stamp, interpolated or extrapolated from the references the reference
node published on its own grid.  The errors asserted are against the analytic path
at that stamp, for every trajectory the reference node has, at the phases seen on the
emulated rig (docs/benchmarks.md: −2.4 to 24.4 ms).
"""

from __future__ import annotations

import pytest

from ballplate_control.reference_at_stamp import (
    MAX_LEAD_PERIODS,
    SMOOTH_TOLERANCE_M,
    ReferenceAtStamp,
)
from ballplate_control.trajectories import TRAJECTORIES, ReferenceConfig

H_NS = 20_000_000
MS = 1_000_000
EPOCH_NS = 1_766_000_000_000_000_000  # wall-clock stamps: precision must survive them


def grid_track(path, count: int, extrapolate: bool = True) -> ReferenceAtStamp:
    track = ReferenceAtStamp(extrapolate)
    for k in range(count):
        track.add(EPOCH_NS + k * H_NS, path(k * H_NS))
    return track


def circle(t_ns: int) -> tuple[float, float]:
    return ReferenceConfig(trajectory="circle").build().at(t_ns * 1e-9).position


def worst_error_m(trajectory: str, lead_ns: int, samples: int = 600) -> float:
    """Largest error of the value at each sample's stamp, a sample lead_ns after each
    reference (after the first three), against the path there."""
    path = ReferenceConfig(trajectory=trajectory).build()
    track, worst = ReferenceAtStamp(), 0.0
    for k in range(samples):
        track.add(EPOCH_NS + k * H_NS, path.at(k * H_NS * 1e-9).position)
        if k >= 3:
            t_ns = k * H_NS + lead_ns
            got, true = track.at(EPOCH_NS + t_ns), path.at(t_ns * 1e-9).position
            worst = max(worst, abs(got[0] - true[0]), abs(got[1] - true[1]))
    return worst


@pytest.mark.parametrize("lead_ms", [-7, 3, 14, 24])
@pytest.mark.parametrize("trajectory", TRAJECTORIES)
def test_every_trajectory_is_found_at_the_samples_stamp_to_a_tenth_of_a_millimetre(
        trajectory, lead_ms):
    # The newest reference is lead·speed off: 1.4 mm at 24 ms on the 0.06 m/s paths.
    assert worst_error_m(trajectory, lead_ms * MS) <= 1e-4


@pytest.mark.parametrize("lead_ms, bound_um", [(-7, 3.0), (3, 0.1), (14, 0.3), (24, 1.0)])
def test_on_the_circle_it_is_within_micrometres(lead_ms, bound_um):
    assert worst_error_m("circle", lead_ms * MS) <= bound_um * 1e-6


def test_a_stamp_of_a_reference_gets_that_reference_and_one_between_two_their_line():
    track = grid_track(lambda t: (t * 1e-9, -2.0 * t * 1e-9), 3)
    assert track.at(EPOCH_NS + H_NS) == (0.02, -0.04)
    x, y = track.at(EPOCH_NS + H_NS + H_NS // 4)
    assert x == pytest.approx(0.025, abs=1e-12) and y == pytest.approx(-0.05, abs=1e-12)
    assert (track.interpolated, track.extrapolated, track.held) == (2, 0, 0)


def test_the_newest_and_the_oldest_stamp_get_their_own_references_interpolated():
    track = grid_track(lambda t: (t * 1e-9, -2.0 * t * 1e-9), 6)  # keeps stamps 2..5
    assert track.at(EPOCH_NS + 5 * H_NS) == (0.1, -0.2)
    assert track.at(EPOCH_NS + 2 * H_NS) == (0.04, -0.08)
    assert (track.interpolated, track.extrapolated, track.held) == (2, 0, 0)


def test_a_stamp_older_than_every_reference_kept_gets_the_oldest_and_is_counted_held():
    track = grid_track(lambda t: (t * 1e-9, 0.0), 6)  # keeps stamps 2..5
    assert track.at(EPOCH_NS) == (0.04, 0.0)
    assert track.at(EPOCH_NS + H_NS) == (0.04, 0.0)
    assert (track.interpolated, track.held) == (0, 2)


def test_past_the_newest_it_extrapolates_only_with_four_references():
    track = grid_track(circle, 3)
    lead = EPOCH_NS + 2 * H_NS + 14 * MS
    assert track.at(lead) == circle(2 * H_NS)  # three: held at the newest
    track.add(EPOCH_NS + 3 * H_NS, circle(3 * H_NS))
    x, y = track.at(lead + H_NS)
    true = circle(3 * H_NS + 14 * MS)
    assert abs(x - true[0]) < 1e-6 and abs(y - true[1]) < 1e-6
    assert (track.extrapolated, track.held) == (1, 1)
    track.at(lead + H_NS + MS)
    assert (track.extrapolated, track.held) == (2, 1)


def test_a_sample_far_past_a_stalled_reference_gets_the_path_a_bounded_lead_ahead():
    track = grid_track(circle, 8)
    newest_ns = 7 * H_NS
    limit_ns = newest_ns + round(MAX_LEAD_PERIODS * H_NS)
    far = track.at(EPOCH_NS + newest_ns + 1_000 * MS)  # a second after the newest
    assert far == track.at(EPOCH_NS + limit_ns)
    true = circle(limit_ns)
    assert abs(far[0] - true[0]) < 5e-6 and abs(far[1] - true[1]) < 5e-6


@pytest.mark.parametrize("jump_m", [0.3e-3, 5e-3, -0.08])
def test_after_a_step_the_newest_is_held_until_the_path_is_smooth_again(jump_m):
    """A reference node restarted on the wall clock: the path jumps, the stamps go on.
    A parabola through the jump would overshoot it; the value stays between the old
    path and the new one, then extrapolates again on four smooth references."""
    old = grid_track(lambda t: (0.01 + 0.06 * t * 1e-9, 0.0), 10)
    start_ns = 10 * H_NS

    def new_path(t_ns):
        return (0.01 + 0.06 * start_ns * 1e-9 + jump_m + 0.06 * (t_ns - start_ns) * 1e-9, 0.0)

    extrapolated = old.extrapolated
    for k in range(10, 13):  # the jump, and the two after it: held at the newest
        old.add(EPOCH_NS + k * H_NS, new_path(k * H_NS))
        assert old.at(EPOCH_NS + k * H_NS + 14 * MS) == new_path(k * H_NS)
    assert old.extrapolated == extrapolated and old.held == 3
    old.add(EPOCH_NS + 13 * H_NS, new_path(13 * H_NS))
    x = old.at(EPOCH_NS + 13 * H_NS + 14 * MS)[0]
    assert x == pytest.approx(new_path(13 * H_NS + 14 * MS)[0], abs=1e-9)
    assert old.extrapolated == extrapolated + 1


@pytest.mark.parametrize("deviation_m, held", [
    (0.9 * SMOOTH_TOLERANCE_M, 0), (SMOOTH_TOLERANCE_M, 0), (1.1 * SMOOTH_TOLERANCE_M, 1)])
@pytest.mark.parametrize("axis", [0, 1])
def test_a_deviation_past_the_tolerance_on_either_axis_is_a_step_and_up_to_it_is_not(
        deviation_m, held, axis):
    track = grid_track(lambda t: (0.0, 0.0), 3)  # its parabola foretells 0 exactly
    deviated = (deviation_m, 0.0) if axis == 0 else (0.0, -deviation_m)
    track.add(EPOCH_NS + 3 * H_NS, deviated)
    track.at(EPOCH_NS + 3 * H_NS + 5 * MS)
    assert track.held == held


def test_without_extrapolation_it_interpolates_and_holds_the_newest():
    track = grid_track(lambda t: (t * 1e-9, 1.0), 5, extrapolate=False)
    assert track.at(EPOCH_NS + 4 * H_NS + 10 * MS) == (0.08, 1.0)
    assert track.at(EPOCH_NS + 3 * H_NS + 10 * MS)[0] == pytest.approx(0.07, abs=1e-12)
    assert (track.interpolated, track.extrapolated, track.held) == (1, 0, 1)


def test_a_reference_of_a_stamp_again_replaces_its_value_and_keeps_the_older_ones():
    track = grid_track(circle, 4)
    track.add(EPOCH_NS + 3 * H_NS, (0.5, 0.5))
    assert len(track) == 4 and track.at(EPOCH_NS + 3 * H_NS) == (0.5, 0.5)
    track.add(EPOCH_NS + 3 * H_NS + 1, (0.6, 0.6))  # a nanosecond later: both kept
    track.add(EPOCH_NS + 3 * H_NS + 1, (0.7, 0.7))
    assert len(track) == 4 and track.at(EPOCH_NS + 3 * H_NS) == (0.5, 0.5)
    assert track.at(EPOCH_NS + 3 * H_NS + 1) == (0.7, 0.7)


def test_forgetting_after_a_stamp_keeps_that_stamps_reference():
    track = grid_track(lambda t: (t * 1e-9, 0.0), 4)
    track.forget_after(EPOCH_NS + 2 * H_NS)
    assert len(track) == 3 and track.at(EPOCH_NS + 3 * H_NS) == (0.04, 0.0)


def test_a_stamp_that_goes_back_forgets_what_came_after_it():
    track = grid_track(lambda t: (t * 1e-9, 0.0), 6)
    track.add(EPOCH_NS + 2 * H_NS, (0.5, 0.5))  # the reference restarted at stamp 2
    assert len(track) == 1 and track.at(EPOCH_NS + 4 * H_NS) == (0.5, 0.5)
    track.forget_after(EPOCH_NS)
    assert len(track) == 0 and track.at(EPOCH_NS) is None
