"""When `play` sends each message: --rate, --start-offset, --loop (bag_schedule, and
bag_play's selection and clock as ``main`` uses them), on a bag written to disk."""

from __future__ import annotations

from pathlib import Path

import pytest

from ballplate_bag import bag_io
from ballplate_bag.bag_play import messages_to_play, parse_args, pass_clock
from ballplate_bag.bag_schedule import PassClock, from_start_offset, timeline

T0 = 1_700_000_000_000_000_000  # an epoch receive time, as a recorder logs them
S = 1_000_000_000
MS = 1_000_000


def _bag(path: Path, position_ms: list[int], reference_ms: list[int] = ()) -> Path:
    """A bag with /ball/position and /reference messages logged at T0 + these ms;
    each message's data names it (topic@ms)."""
    w = bag_io.BagWriter(path)
    for name, times in (("/ball/position", position_ms), ("/reference", reference_ms)):
        i = w.add_topic(bag_io.TopicInfo(name, "geometry_msgs/msg/PointStamped", [], "", ""))
        for ms in times:
            w.write(i, f"{name}@{ms}".encode(), T0 + ms * MS)
    w.close()
    return path


def _played(bag: Path, *flags: str, passes: int = 1) -> list[tuple[int, str, int]]:
    """(pass, message, ms after play began) as ``play BAG *flags`` sends them."""
    args = parse_args([str(bag), *flags])
    messages = messages_to_play(bag_io.open_bag(bag), args)
    return [(p, messages[i].data.decode(), round(t / MS))
            for p, i, t in timeline(pass_clock(messages, args), passes)]


@pytest.mark.parametrize(("rate", "due_ms"), [("1", [0, 1000, 2500]),
                                              ("2", [0, 500, 1250]),
                                              ("0.5", [0, 2000, 5000])])
def test_rate_divides_the_bag_spacing(tmp_path, rate, due_ms):
    bag = _bag(tmp_path / "b", [0, 1000, 2500])
    got = [t for _p, _m, t in _played(bag, "--rate", rate)]
    assert got == due_ms, f"--rate {rate}: due at {got} ms, the bag at ×{rate} is {due_ms}"


def test_synthetic_clock_runs_at_rate_times_wall_time():
    clock = PassClock([T0, T0 + S], rate=2.0)
    assert clock.start(now_ns=7 * S)
    assert clock.due_ns(1) == 7 * S + S // 2
    assert clock.bag_time_ns(7 * S + S // 2) == T0 + S, "/clock must reach the bag's 1 s " \
        "mark when the message logged there goes out"


def test_start_offset_skips_what_precedes_it_and_play_starts_at_the_first_kept(tmp_path):
    bag = _bag(tmp_path / "b", [0, 500, 1000, 1600, 2000, 3100], reference_ms=[1400, 1500])
    got = _played(bag, "--start-offset", "1.5", "--rate", "2")
    # The first message kept goes out at once (play never idles through skipped
    # bag time); the rest keep their spacing from it, halved.
    assert got == [(0, "/reference@1500", 0), (0, "/ball/position@1600", 50),
                   (0, "/ball/position@2000", 250), (0, "/ball/position@3100", 800)], \
        f"--start-offset 1.5 --rate 2 sent {got}"


def test_start_offset_counts_from_the_bags_first_message_on_any_topic(tmp_path):
    # /reference starts the bag; playing /ball/position alone still skips 1.5 s of
    # the bag, not 1.5 s of /ball/position.
    bag = _bag(tmp_path / "b", [1000, 2000, 2600, 3000], reference_ms=[0])
    got = _played(bag, "--start-offset", "1.5", "--topics", "ball/position")
    assert got == [(0, "/ball/position@2000", 0), (0, "/ball/position@2600", 600),
                   (0, "/ball/position@3000", 1000)], f"--start-offset 1.5 sent {got}"


def test_from_start_offset_keeps_a_message_logged_exactly_at_the_offset():
    class M:
        def __init__(self, ms: int):
            self.log_time_ns = T0 + ms * MS

    kept = from_start_offset([M(ms) for ms in (0, 1499, 1500, 1501)], T0, 1.5)
    assert [round((m.log_time_ns - T0) / MS) for m in kept] == [1500, 1501]


def test_loop_plays_the_bag_again_in_order_when_it_ends(tmp_path):
    bag = _bag(tmp_path / "b", [200, 600, 1200], reference_ms=[400])
    one_pass = [(0, "/ball/position@200", 0), (0, "/reference@400", 100),
                (0, "/ball/position@600", 200), (0, "/ball/position@1200", 500)]
    # A pass lasts (1.2 - 0.2) s / 2 = 500 ms; the next starts as the last message goes.
    want = [(p, m, 500 * p + t) for p in range(3) for _p, m, t in one_pass]
    got = _played(bag, "--loop", "--rate", "2", passes=3)
    assert got == want, f"--loop --rate 2, three passes: {got}"
    assert _played(bag, "--rate", "2", passes=3) == one_pass, "without --loop, one pass"


def test_each_pass_starts_its_clock_when_it_begins():
    clock = PassClock([T0, T0 + S], rate=1.0, loop=True)
    assert clock.start(now_ns=5 * S) and clock.due_ns(1) == 6 * S
    assert clock.start(now_ns=9 * S), "--loop: a second pass"
    assert (clock.due_ns(0), clock.due_ns(1)) == (9 * S, 10 * S)
    assert clock.bag_time_ns(9 * S) == T0, "/clock goes back to the bag's start"
    once = PassClock([T0, T0 + S], rate=1.0)
    assert once.start(0) and not once.start(S), "without --loop, no second pass"


def test_a_wait_for_an_answer_delays_the_rest_of_the_pass():
    clock = PassClock([T0, T0 + S, T0 + 2 * S], rate=2.0)
    clock.start(S)
    clock.hold(3 * S)
    assert (clock.due_ns(1), clock.due_ns(2)) == (4 * S + S // 2, 5 * S)
    clock.hold(S)  # a second wait adds to the first
    assert clock.due_ns(2) == 6 * S


@pytest.mark.parametrize("times, rate, reason", [
    ([], 1.0, r"^PassClock needs at least one message$"),
    ([T0], 0.0, r"^rate must be > 0, not 0.0$"),
    ([T0], -2.0, r"^rate must be > 0, not -2.0$"),
])
def test_a_clock_without_messages_or_with_a_rate_of_zero_or_less_is_refused(times, rate, reason):
    with pytest.raises(ValueError, match=reason):
        PassClock(times, rate=rate)


def test_a_message_earlier_than_the_one_before_goes_right_after_it():
    # play order is the stamps' order under --await-answer, not always log order.
    sent = timeline(PassClock([T0, T0 + 2 * S, T0 + S], rate=1.0))
    assert sent == [(0, 0, 0), (0, 1, 2 * S), (0, 2, 2 * S)]
