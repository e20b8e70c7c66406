"""The soak's checks: rates, stale diagnostics and memory, and what excuses them."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))

import pytest
from soak_checks import Cause, SoakLedger

NODES = ("/plant: simulated rig", "/controller: controller")


def _ledger(end_s: float = 40.0, hz: float = 50.0, gap=None, diag_gap=None) -> SoakLedger:
    """Every topic at its rate and every node reporting at 4 Hz, but for the gaps."""
    ledger = SoakLedger({"servo/state": hz, "servo/command": hz}, NODES)
    for topic in ("servo/state", "servo/command"):
        for k in range(int(end_s * hz)):
            t = k / hz
            if not (gap and topic == gap[0] and gap[1] <= t < gap[2]):
                ledger.heard(topic, t)
    for node in NODES:
        for k in range(int(end_s * 4)):
            t = k / 4
            if not (diag_gap and node == diag_gap[0] and diag_gap[1] <= t < diag_gap[2]):
                ledger.reported(node, t)
    return ledger


def test_a_steady_run_passes_every_check():
    v = _ledger().verdict(40.0)
    assert v["passed"] and v["windows"] == 14 and not v["rates_off"] and not v["stale_gaps"]


def test_a_topic_that_pauses_fails_its_window_unless_a_change_explains_it():
    ledger = _ledger(gap=("servo/command", 12.0, 13.0))  # 20 % of a 5 s window
    v = ledger.verdict(40.0)
    assert not v["passed"]
    (off,) = v["rates_off"]
    assert off["topic"] == "servo/command" and off["start_s"] == 10.0
    assert abs(off["ratio"] - 0.8) < 1e-9
    ledger.caused(Cause("controller killed", 11.5, 14.0, frozenset({"servo/command"})))
    assert ledger.verdict(40.0)["passed"]
    # A change that disturbs other topics excuses nothing here.
    other = _ledger(gap=("servo/command", 12.0, 13.0))
    other.caused(Cause("plant reset", 11.5, 14.0, frozenset({"ball/position"})))
    assert not other.verdict(40.0)["passed"]


def test_a_rate_off_by_less_than_ten_percent_passes_and_more_fails():
    assert _ledger(gap=("servo/state", 20.0, 20.4)).verdict(40.0)["passed"]  # −8 %
    assert not _ledger(gap=("servo/state", 20.0, 20.6)).verdict(40.0)["passed"]  # −12 %
    fast = _ledger()
    for k in range(40):  # 48 extra messages in 5 s would be +19 %; 40 is +16 %
        fast.heard("servo/state", 30.0 + k * 0.01)
    assert not fast.verdict(40.0)["passed"]


def test_time_a_cpu_was_frozen_comes_off_the_window_below_the_rate_and_not_above():
    # 0.6 s without servo/state in the window from 20 s: 220 of 250, off by 12 % ...
    ledger = _ledger(gap=("servo/state", 20.0, 20.6))
    assert not ledger.verdict(40.0)["passed"]
    # ... unless a CPU was frozen for most of it: 220 in 4.55 s is 0.967 of 50 Hz.
    ledger.froze(0, 20.0, 0.1)
    ledger.froze(1, 20.1, 0.2)
    ledger.froze(1, 20.35, 0.25)
    v = ledger.verdict(40.0)
    assert v["passed"], v["rates_off"]
    (w,) = [w for w in ledger.rate_windows(40.0)
            if w["start_s"] == 20.0 and w["topic"] == "servo/state"]
    assert v["rates_off_but_for_freezes"] == [w]  # said, not hidden
    assert w["frozen_s"] == pytest.approx(0.45) and w["ratio"] == pytest.approx(0.88)
    assert w["ratio_running"] == pytest.approx(220 / (4.55 * 50))
    assert v["frozen_s_by_cpu"] == {0: pytest.approx(0.1), 1: pytest.approx(0.45)}
    # The longest total of one CPU, not the sum over CPUs: a node runs on one at a time.
    spread = _ledger(gap=("servo/state", 20.0, 20.6))
    for cpu in range(4):
        spread.froze(cpu, 20.0 + cpu, 0.1)  # 220 in 4.9 s: 0.898; in 4.6 s it would pass
    assert not spread.verdict(40.0)["passed"]
    # A freeze across a window's edge counts in each window for its part there.
    edge = SoakLedger({"servo/state": 50.0}, ())
    edge.froze(0, 19.7, 0.6)
    assert edge.frozen_s(15.0, 20.0) == pytest.approx(0.3)
    assert edge.frozen_s(20.0, 25.0) == pytest.approx(0.3)
    assert edge.frozen_s(25.0, 30.0) == 0.0
    # A freeze the node did not feel (it ran on another CPU) leaves its rate nominal:
    # over the time the machine ran that is 11 % above, and no fault.
    unfelt = _ledger()
    unfelt.froze(0, 30.5, 0.5)
    assert unfelt.verdict(40.0)["passed"]
    # Above nominal a freeze excuses nothing: it cannot make a node publish more.
    fast = SoakLedger({"servo/state": 50.0}, ())
    extra = [30.0 + k * 0.01 for k in range(40)]
    for t in sorted([k / 50 for k in range(2000)] + extra):
        fast.heard("servo/state", t)
    fast.froze(0, 30.5, 0.5)
    assert [w["start_s"] for w in fast.verdict(40.0)["rates_off"]] == [30.0]


def test_diagnostics_that_stop_are_stale_unless_the_node_was_being_restarted():
    ledger = _ledger(diag_gap=("/plant: simulated rig", 20.0, 24.0))
    v = ledger.verdict(40.0)
    assert not v["passed"] and v["stale_unexcused"][0]["node"] == "/plant: simulated rig"
    ledger.caused(Cause("restarted", 19.0, 30.0, nodes=frozenset({"/plant: simulated rig"})))
    v = ledger.verdict(40.0)
    assert v["passed"] and v["stale_gaps"] and not v["stale_unexcused"]
    # A node that never reports is stale from the warm-up to the end.
    silent = SoakLedger({"servo/state": 50.0}, ("/reference: reference",))
    for k in range(2000):
        silent.heard("servo/state", k / 50)
    assert not silent.verdict(40.0)["passed"]


def test_memory_that_grows_through_the_run_is_a_leak_and_warm_up_is_not():
    ledger = _ledger()
    for k in range(40):  # +30 MB in the first quarter (warm-up), flat after it
        ledger.resident("plant#1", k, 100.0 + min(k, 10) * 3.0)
        ledger.resident("controller#1", k, 80.0 + k * 1.5)  # +1.5 MB a sample: a leak
        ledger.resident("reference#1", k, 60.0 + k * 0.5)  # +10 MB over the quarters
    growth = ledger.memory_growth_mb()
    assert growth == {"plant#1": 0.0, "controller#1": 30.0, "reference#1": 10.0}
    v = ledger.verdict(40.0)
    assert set(v["memory_leaking"]) == {"controller#1"} and not v["passed"]
    ledger.resident("controller#2", 0.0, 50.0)  # too few samples to judge: left out
    assert "controller#2" not in ledger.memory_growth_mb()
