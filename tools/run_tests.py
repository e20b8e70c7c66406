"""`make test`'s three pytest parts (docs/testing.md), the realtime one beside the others.

The unit tests and the lockstep integration tests keep no wall-clock pace: how fast
the machine runs them changes how long they take, not what they find. The realtime
tests keep the wall clock's pace and leave most of the machine idle while they wait
on it. So the first two run one after the other at nice 19, on the cycles the rigs
in real time leave, while the realtime tests run at the caller's priority, one at a
time, in the foreground. The realtime rigs are held to beside other work anyway (CI
shares its machine), and a nice-19 load is the gentlest such work.

The foreground part prints as it goes; each part beside it writes its log under
``--log-dir`` and the log is printed when the foreground part is done, so neither
output interleaves. Every part runs whatever the others find, and the exit status
is the first failed part's (0 when all pass). Ctrl-C stops every part: the ones
beside run in a session of their own, which a terminal's Ctrl-C does not reach, so
this script passes it on.

    python tools/run_tests.py                  # what make test runs
    python tools/run_tests.py --log-dir DIR    # where the logs of the parts beside go
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PYTEST = (sys.executable, "-m", "pytest")
SPREAD = ("-n", "auto", "--dist", "loadgroup")
#: The parts that keep no wall-clock pace, run in this order at ``BESIDE_NICE``.
BESIDE = (
    ("unit and tools", (*PYTEST, *SPREAD, "tests/unit", "tests/tools")),
    ("lockstep integration", (*PYTEST, *SPREAD, "-m", "not realtime", "--durations=10",
                              "tests/integration")),
)
#: The realtime tests, one at a time, in the foreground.
FOREGROUND = ("realtime integration", (*PYTEST, "-m", "realtime", "--durations=10",
                                       "tests/integration"))
BESIDE_NICE = 19
#: How long a part may take to stop after Ctrl-C before it is killed (s).
STOP_GRACE_S = 20.0


@dataclass
class Part:
    """One pytest run: its name, command, and once run, its exit code and time."""

    name: str
    argv: tuple[str, ...]
    log: Path | None = None
    own_session: bool = False
    returncode: int | None = None
    seconds: float = 0.0
    error: str = ""  # why it could not start
    process: subprocess.Popen | None = field(default=None, repr=False)


def run_beside(parts: list[Part], stopping: threading.Event) -> None:
    """Run ``parts`` one after the other at nice 19, each in a session of its own
    with its output in its log; none starts once ``stopping`` is set, and one that
    started as it was set is stopped here (``run`` stops those it finds running)."""
    for part in parts:
        if stopping.is_set():
            return
        start = time.monotonic()
        try:
            log = open(part.log, "wb")
        except OSError as e:
            part.error = f"its log {part.log}: {e.strerror}"
            continue
        with log:
            # nice(1), not a preexec_fn: this runs in a thread beside the foreground.
            part.process = subprocess.Popen(("nice", "-n", str(BESIDE_NICE), *part.argv),
                                            cwd=ROOT, stdout=log, stderr=subprocess.STDOUT,
                                            stdin=subprocess.DEVNULL, start_new_session=True)
            if stopping.is_set():
                stop(part)
            part.returncode = part.process.wait()
        part.seconds = time.monotonic() - start


def stop(part: Part, already_told: bool = False) -> None:
    """SIGINT to a running part's session (what Ctrl-C gives pytest), unless it was
    ``already_told`` (a second one would cut its teardown short and leave nodes
    running): then only if it is still running after ``STOP_GRACE_S``. SIGKILL if it
    has not stopped ``STOP_GRACE_S`` after that."""
    process = part.process
    for signum in ((None,) if already_told else ()) + (signal.SIGINT, signal.SIGKILL):
        if process is None or process.poll() is not None:
            return
        if signum is not None:
            try:
                if part.own_session:
                    os.killpg(process.pid, signum)
                else:
                    process.send_signal(signum)
            except ProcessLookupError:
                return
        try:
            process.wait(timeout=STOP_GRACE_S)
        except subprocess.TimeoutExpired:
            continue


def report(part: Part) -> str:
    if part.error:
        verdict = f"could not start ({part.error})"
    elif part.returncode is None:
        verdict = "not run"
    else:
        verdict = "passed" if part.returncode == 0 else f"failed (exit {part.returncode})"
    return f"run_tests: {part.name}: {verdict} in {part.seconds:.0f} s"


def run(beside: list[Part], foreground: Part) -> int:
    """Every part; the exit status is the first failed one's, 130 after Ctrl-C."""
    stopping = threading.Event()
    worker = threading.Thread(target=run_beside, args=(beside, stopping), daemon=True)
    worker.start()
    interrupted = False
    start = time.monotonic()
    try:
        # The foreground stays in this process group: a terminal's Ctrl-C reaches it.
        foreground.process = subprocess.Popen(foreground.argv, cwd=ROOT)
        foreground.returncode = foreground.process.wait()
        foreground.seconds = time.monotonic() - start
        worker.join()
    except KeyboardInterrupt:
        interrupted = True
        stopping.set()
        for part in beside:
            stop(part)
        stop(foreground, already_told=True)
        worker.join(timeout=STOP_GRACE_S)
        for part in (*beside, foreground):
            if part.process is not None:
                part.returncode = part.process.poll()
    for part in beside:
        if part.log is not None and part.log.exists():
            print(f"\nrun_tests: {part.name} (nice {BESIDE_NICE}, beside the "
                  f"{foreground.name} tests), its log {part.log}:", flush=True)
            sys.stdout.write(part.log.read_text(errors="replace"))
    for part in (*beside, foreground):
        print(report(part), flush=True)
    if interrupted:
        print("run_tests: stopped by Ctrl-C", file=sys.stderr)
        return 130
    # A part with no exit code did not run (its thread failed): that fails too.
    failed = [p.returncode for p in (*beside, foreground) if p.returncode != 0]
    return (failed[0] or 1) if failed else 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--log-dir", type=Path, default=ROOT / "build" / "test-logs",
                        help="where the logs of the parts beside the realtime tests go")
    args = parser.parse_args(argv)
    args.log_dir.mkdir(parents=True, exist_ok=True)
    beside = [Part(name, argv, args.log_dir / f"{name.replace(' ', '-')}.log", True)
              for name, argv in BESIDE]
    return run(beside, Part(*FOREGROUND))


if __name__ == "__main__":
    sys.exit(main())
