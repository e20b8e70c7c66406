"""Each sample's delays to the marks it passes: what the driver and controller report."""

import pytest

from ballplate_common.hops import LOOP_MARKS, AnswerMarks, HopMarks, percentiles_ms


def test_each_mark_reports_the_percentiles_of_its_own_delays_in_ms():
    hops = HopMarks(("read", "written"))
    for k in range(100):
        sample_ns = 1_000_000_000 + k * 20_000_000
        hops.mark("read", sample_ns, sample_ns + (k + 1) * 10_000)          # 0.01 … 1 ms
        hops.mark("written", sample_ns, sample_ns + 5_000_000)             # 5 ms each
    assert list(hops.values()) == ["read_p50_ms", "read_p99_ms",
                                   "written_p50_ms", "written_p99_ms"]
    v = hops.values()
    assert v["read_p50_ms"] == "0.51" and v["read_p99_ms"] == "0.99"
    assert v["written_p50_ms"] == v["written_p99_ms"] == "5.00"
    assert hops.delays_ns("written") == [5_000_000] * 100


def test_the_median_is_the_50th_percentile_of_the_delays():
    hops = HopMarks(("read",))
    hops.mark("read", 0, 0)
    hops.mark("read", 0, 10_000_000)
    assert hops.values()["read_p50_ms"] == "5.00"  # halfway between 0 and 10 ms


def test_the_window_keeps_the_latest_delays_only():
    hops = HopMarks(("read",), window=3)
    for delay_ns in (9_000_000, 1_000_000, 2_000_000, 3_000_000):
        hops.mark("read", 0, delay_ns)
    assert hops.delays_ns("read") == [1_000_000, 2_000_000, 3_000_000]
    assert hops.values()["read_p99_ms"] == "2.98"


def test_a_mark_never_passed_reports_na_and_an_unknown_mark_is_refused():
    hops = HopMarks(("read", "written"))
    hops.mark("read", 10, 20)
    assert hops.values()["written_p50_ms"] == "n/a" == percentiles_ms("x", [])["x_p99_ms"]
    with pytest.raises(KeyError):
        hops.mark("sent", 0, 1)


def test_the_controller_marks_only_the_samples_it_answers_entry_and_answer_together():
    marks = AnswerMarks(kept=2)
    marks.entered(100, 1_100)
    marks.entered(200, 1_300)      # 100 waited and was superseded: never answered
    marks.answered(200, 2_300)
    marks.answered(200, 9_999)     # a repeat of an answer is not a second hop
    assert marks.marks.delays_ns("sample_to_controller") == [1_100]
    assert marks.marks.delays_ns("sample_to_answered") == [2_100]
    for stamp in (300, 400, 500):  # only the last `kept` entries wait
        marks.entered(stamp, stamp + 10)
    marks.answered(300, 1_000)
    marks.answered(400, 1_000)
    marks.answered(500, 1_000)
    assert marks.marks.delays_ns("sample_to_answered") == [2_100, 600, 500]
    assert list(marks.values()) == ["sample_to_controller_p50_ms", "sample_to_controller_p99_ms",
                                    "sample_to_answered_p50_ms", "sample_to_answered_p99_ms"]


def test_the_loop_s_marks_run_driver_controller_driver_in_the_order_a_sample_passes():
    assert LOOP_MARKS == (("driver", "sample_to_read"), ("driver", "sample_to_published"),
                          ("controller", "sample_to_controller"),
                          ("controller", "sample_to_answered"),
                          ("driver", "sample_to_command_received"),
                          ("driver", "sample_to_command"))
