"""The wall-clock reference's sample instants: on the grid whatever the timer does."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from ballplate_control.sample_grid import SampleGrid

H = 20_000_000  # 20 ms
T0 = 1_798_000_000_000_000_000  # an epoch stamp, as the wall clock gives


def test_callbacks_near_their_instants_publish_one_grid_stamp_each():
    grid = SampleGrid(H, 25)
    jitter = [0, 3_000_000, -4_000_000, 9_000_000, -9_900_000, 1]
    stamps = [s for k, j in enumerate(jitter) for s in grid.due(T0 + k * H + (j if k else 0))]
    assert stamps == [T0 + k * H for k in range(len(jitter))]
    assert grid.caught_up == grid.skipped == 0


def test_a_late_callback_publishes_the_instants_it_skipped_on_their_own_stamps():
    grid = SampleGrid(H, 25)
    grid.due(T0)
    grid.due(T0 + H)
    # Instant 2's callback 89 ms late (seen beside the suite's other work), at
    # 129 ms: instants 2 … 6 (120 ms, the nearest) are due, each on its own stamp.
    assert grid.due(T0 + 2 * H + 89_000_000) == [T0 + k * H for k in range(2, 7)]
    assert grid.caught_up == 4 and grid.skipped == 0
    assert grid.due(T0 + 7 * H) == [T0 + 7 * H]  # and back on time, nothing twice


def test_an_early_second_callback_for_an_instant_publishes_nothing():
    grid = SampleGrid(H, 25)
    grid.due(T0)
    assert grid.due(T0 + H - 2_000_000) == [T0 + H]
    assert grid.due(T0 + H + 1_000_000) == []
    assert grid.due(T0 + 2 * H) == [T0 + 2 * H]


def test_a_stall_longer_than_the_catch_up_gives_the_oldest_up_and_counts_them():
    grid = SampleGrid(H, 5)
    grid.due(T0)
    due = grid.due(T0 + 12 * H)
    assert due == [T0 + k * H for k in range(8, 13)]
    assert grid.skipped == 7 and grid.caught_up == 4


def test_a_wall_clock_set_back_starts_a_new_grid_instead_of_falling_silent():
    grid = SampleGrid(H, 25)
    for k in range(10):
        grid.due(T0 + k * H)
    back = T0 + 3 * H + 7_000_000
    assert grid.due(back) == [back] and grid.clock_set_back == 1
    assert grid.due(back + H) == [back + H]
    # One period's jitter back is not a set-back: the instant was published.
    assert grid.due(back + H - 11_000_000) == [] and grid.clock_set_back == 1


def test_a_grid_needs_a_period_and_a_catch_up():
    for h, n in ((0, 5), (-1, 5), (H, 0)):
        with pytest.raises(ValueError, match="h_ns > 0"):
            SampleGrid(h, n)


@given(st.lists(st.integers(min_value=-H // 2 + 1, max_value=30 * H), min_size=1,
                max_size=200))
def test_any_timer_that_keeps_within_the_catch_up_leaves_no_gap_and_no_repeat(delays):
    """Callbacks at the timer's grid instants, each late by up to 30 periods (or a
    little early): the stamps are the grid, each once, none in the future."""
    grid = SampleGrid(H, 40)
    stamps, now = [], T0
    grid.due(T0)
    stamps.append(T0)
    for k, delay in enumerate(delays, start=1):
        now = max(now, T0 + k * H + delay)  # a timer never calls back in time
        out = grid.due(now)
        assert all(s <= now + H // 2 for s in out)
        stamps += out
    assert stamps == [T0 + k * H for k in range(len(stamps))]
    assert grid.skipped == 0


def test_the_smallest_grid_works_and_every_count_adds_up_over_the_run():
    grid = SampleGrid(1, 1)  # 1 ns, no catch-up beyond the newest instant
    assert grid.due(T0) == [T0] and grid.due(T0 + 3) == [T0 + 3]
    assert grid.skipped == 2 and grid.caught_up == 0
    grid = SampleGrid(H, 3)
    grid.due(T0)
    assert grid.due(T0 + 3 * H) == [T0 + k * H for k in (1, 2, 3)]  # exactly the catch-up
    assert (grid.skipped, grid.caught_up) == (0, 2)
    assert grid.due(T0 + 7 * H) == [T0 + k * H for k in (5, 6, 7)]  # one more than it
    assert (grid.skipped, grid.caught_up) == (1, 4)
    assert grid.due(T0 + 7 * H) == []  # the same instant again: nothing, no count
    assert (grid.skipped, grid.caught_up) == (1, 4)
    assert grid.due(T0 + 12 * H) == [T0 + k * H for k in (10, 11, 12)]  # a second stall
    assert (grid.skipped, grid.caught_up) == (3, 6)
    grid.due(T0 + 10 * H)  # two periods back: a set-back
    grid.due(T0 + 7 * H)
    assert grid.clock_set_back == 2


def test_a_restart_begins_a_new_grid_at_the_next_call():
    grid = SampleGrid(H, 25)
    grid.due(T0)
    grid.due(T0 + H)
    grid.restart()
    later = T0 + H + 7_000_000  # off the old grid
    assert grid.due(later) == [later]
    assert grid.due(later + H) == [later + H] and grid.clock_set_back == 0
