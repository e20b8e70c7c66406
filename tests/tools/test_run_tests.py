"""`tools/run_tests.py`, make test's parts: those beside the realtime tests at nice 19,
each in a session of its own with its log printed after, every part run, the first
failure's exit status, and Ctrl-C passed on to every part."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tools"))

import run_tests  # noqa: E402

SAYS_HOW_IT_RUNS = ("import os; print('nice', os.nice(0)); "
                    "print('own session', os.getsid(0) == os.getpid())")


def python(code: str) -> tuple[str, ...]:
    return (sys.executable, "-c", code)


def test_parts_beside_run_at_nice_19_in_their_own_session_and_print_after(tmp_path, capfd):
    beside = [run_tests.Part("first", python(SAYS_HOW_IT_RUNS), tmp_path / "a.log", True),
              run_tests.Part("second", python("print('second ran')"), tmp_path / "b.log",
                             True)]
    foreground = run_tests.Part("front", python(SAYS_HOW_IT_RUNS))
    assert run_tests.run(beside, foreground) == 0
    out = capfd.readouterr().out
    # The foreground at the caller's priority, in its group (Ctrl-C reaches it);
    # before the logs of those beside, which come whole, in their order.
    own = os.nice(0)
    front = out.index(f"nice {own}\nown session False\n")
    first = out.index(f"nice {min(own + 19, 19)}\nown session True\n")
    assert front < out.index("run_tests: first (nice 19") < first < out.index("second ran")
    for name in ("first", "second", "front"):
        assert f"run_tests: {name}: passed in" in out


def test_every_part_runs_and_the_first_failure_is_the_exit_status(tmp_path, capfd):
    beside = [run_tests.Part("unit", python("raise SystemExit(3)"), tmp_path / "a.log", True),
              run_tests.Part("lockstep", python("print('lockstep ran')"), tmp_path / "b.log",
                             True)]
    foreground = run_tests.Part("realtime", python("raise SystemExit(5)"))
    assert run_tests.run(beside, foreground) == 3
    out = capfd.readouterr().out
    assert "lockstep ran" in out and "run_tests: lockstep: passed" in out
    assert "run_tests: unit: failed (exit 3)" in out
    assert "run_tests: realtime: failed (exit 5)" in out
    # A later part's failure alone is the exit status too.
    ok = [run_tests.Part("unit", python("pass"), tmp_path / "c.log", True)]
    assert run_tests.run(ok, run_tests.Part("realtime", python("raise SystemExit(5)"))) == 5
    # A part whose log cannot be opened did not run: that is a failure, not a pass.
    lost = [run_tests.Part("unit", python("pass"), tmp_path / "no" / "such.log", True)]
    assert run_tests.run(lost, run_tests.Part("realtime", python("pass"))) == 1
    out = capfd.readouterr().out
    assert "run_tests: unit: could not start (its log " in out, out


# A part that says it started, then waits; on SIGINT it writes how many times it was
# told, after a teardown of argv[2] s (a second SIGINT in it would cut it short),
# and exits 2 as pytest does.
WAITER = textwrap.dedent("""
    import pathlib, signal, sys, time
    mark = pathlib.Path(sys.argv[1])
    told = []
    def on_int(*_):
        told.append(1)
        if len(told) == 1:
            time.sleep(float(sys.argv[2]))
            mark.with_suffix(".told").write_text(str(len(told)))
            sys.exit(2)
    signal.signal(signal.SIGINT, on_int)
    mark.write_text("started")
    while True:
        time.sleep(0.05)
""")

DRIVER = textwrap.dedent("""
    import sys
    sys.path.insert(0, {tools!r})
    import run_tests
    run_tests.STOP_GRACE_S = 2.0  # the grace before a SIGINT the foreground may not have had
    waiter, tmp = {waiter!r}, {tmp!r}
    beside = [run_tests.Part("beside", (sys.executable, "-c", waiter, tmp + "/beside", "0.2"),
                             run_tests.Path(tmp) / "beside.log", True),
              run_tests.Part("never", (sys.executable, "-c", "open({tmp!r} + '/never', 'w')"),
                             run_tests.Path(tmp) / "never.log", True)]
    # The foreground's teardown outlasts the one beside: the driver is still waiting
    # on it when it has stopped those.
    front = run_tests.Part("front", (sys.executable, "-c", waiter, tmp + "/front", "1.5"))
    sys.exit(run_tests.run(beside, front))
""")


def _wait_for(*paths: Path, timeout_s: float = 60.0) -> None:
    end = time.monotonic() + timeout_s
    while not all(p.exists() for p in paths):
        assert time.monotonic() < end, f"not there after {timeout_s} s: {paths}"
        time.sleep(0.05)


@pytest.mark.parametrize("how", ["terminal", "the driver alone"])
def test_ctrl_c_stops_every_part_once_and_exits_130(tmp_path, how):
    """A terminal's Ctrl-C reaches the driver and the foreground (one process group),
    not the parts in their own sessions: the driver passes it on to those, and not a
    second time to the foreground. A SIGINT to the driver alone reaches the
    foreground through it too, after the grace period. No part starts after it."""
    driver = subprocess.Popen(
        [sys.executable, "-c", DRIVER.format(tools=str(ROOT / "tools"), waiter=WAITER,
                                             tmp=str(tmp_path))],
        start_new_session=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env=dict(os.environ, PYTHONUNBUFFERED="1"))
    _wait_for(tmp_path / "beside", tmp_path / "front")
    if how == "terminal":
        os.killpg(driver.pid, signal.SIGINT)
    else:
        driver.send_signal(signal.SIGINT)
    out, err = driver.communicate(timeout=3 * run_tests.STOP_GRACE_S + 30)
    assert driver.returncode == 130, (out, err)
    assert "stopped by Ctrl-C" in err and "Traceback" not in err, err
    assert (tmp_path / "beside.told").read_text() == "1"
    assert (tmp_path / "front.told").read_text() == "1"
    assert not (tmp_path / "never").exists()
    assert "run_tests: never: not run" in out
