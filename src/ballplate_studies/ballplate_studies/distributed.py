"""Studies on more than one machine: a batch of plants split into chunks that run as
tasks on a Dask distributed cluster (pure, no ROS).

``run_sets_on(csets, variants, duration_s, scheduler="tcp://host:8786")`` is
``robustness.run_sets`` with the plants split into chunks, each chunk one task on the
cluster's workers; with ``scheduler=None`` it is ``run_sets`` itself, in this process,
with no cluster to start. A row depends on its own plant, screen, streams and
controller only, never on the other rows of its batch, so the figures are the same,
bit for bit, wherever the chunks ran and however the plants were split (a test runs a
sweep on a real scheduler with two workers and compares).

The workers must be able to import ``ballplate_studies`` (and the packages under it):
start them from the same install, e.g. ``source env.sh && dask worker tcp://host:8786``.
"""

from __future__ import annotations

import contextlib
import math
import os
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np

from ballplate_control.trajectories import ReferenceConfig
from ballplate_sim.uncertainty import RigVariant
from ballplate_studies.robustness import BatchResult, ControllerSet, run_sets

__all__ = ["CONNECT_TIMEOUT_S", "DEFAULT_CHUNK", "close_clients", "local_cluster", "merge",
           "run_sets_on", "workers"]

#: Plants per task: enough rows that a task is not dominated by its fixed cost per
#: step, few enough that a sweep splits over several workers.
DEFAULT_CHUNK = 100


#: Seconds to reach a scheduler before giving up (an OSError).
CONNECT_TIMEOUT_S = 10


_clients: dict = {}  # scheduler address → its Client, for the life of the process


def _client(scheduler: str):
    """One client per scheduler address, until ``close_clients``."""
    if scheduler not in _clients:
        from dask.distributed import Client

        _clients[scheduler] = Client(scheduler, timeout=CONNECT_TIMEOUT_S)
    return _clients[scheduler]


def workers(scheduler: str) -> list[str]:
    """The addresses of the workers the cluster at ``scheduler`` has now."""
    return sorted(_client(scheduler).scheduler_info()["workers"])


def close_clients() -> None:
    """Disconnect from every scheduler this process has used (before they go away)."""
    while _clients:
        _clients.popitem()[1].close()


def _run_chunk(job: tuple) -> list[BatchResult]:
    csets, variants, duration_s, reference, h, trace = job
    return run_sets(csets, variants, duration_s, reference, h, trace)


def run_sets_on(csets: Sequence[ControllerSet], variants: Sequence[RigVariant],
                duration_s: float, scheduler: str | None = None,
                reference: ReferenceConfig | None = None, h: float = 0.02,
                trace: bool = False, chunk: int = DEFAULT_CHUNK,
                progress: Callable[[float], None] | None = None) -> list[BatchResult]:
    """``run_sets`` of every set on every plant: here (``scheduler`` None) or as tasks of
    ``chunk`` plants each on the Dask cluster at ``scheduler``; ``progress`` gets the
    share of tasks done."""
    variants = tuple(variants)
    if scheduler is None:
        return run_sets(csets, variants, duration_s, reference, h, trace, progress)
    if chunk < 1:
        raise ValueError(f"chunk must be ≥ 1 plant, got {chunk}")
    from dask.distributed import as_completed

    t0 = time.perf_counter()
    client = _client(scheduler)
    parts = [variants[i:i + chunk] for i in range(0, len(variants), chunk)]
    futures = client.map(_run_chunk, [(list(csets), p, duration_s, reference, h, trace)
                                      for p in parts], pure=False)
    for done, _ in enumerate(as_completed(futures), start=1):
        if progress is not None:
            progress(done / len(futures))
    chunks = client.gather(futures)
    wall = time.perf_counter() - t0
    return [merge([c[j] for c in chunks], wall) for j in range(len(csets))]


def merge(parts: Sequence[BatchResult], wall_s: float) -> BatchResult:
    """One set's results on consecutive chunks of plants, as one result: arrays joined
    in plant order, plant-seconds summed, ``wall_s`` the whole run's."""
    first = parts[0]
    joined = {name: np.concatenate([getattr(p, name) for p in parts])
              for name in ("stable", "rms_mm", "max_mm", "jitter_mrad", "saturation_share",
                           "on_plate")}
    trace = (None if first.error_trace is None
             else np.concatenate([p.error_trace for p in parts]))
    gains = (None if first.kappa_ratio_range is None
             else np.concatenate([p.kappa_ratio_range for p in parts]))
    variants = tuple(v for p in parts for v in p.variants)
    return replace(first, variants=variants, error_trace=trace, kappa_ratio_range=gains,
                   wall_s=wall_s,
                   plant_seconds=math.fsum(p.plant_seconds for p in parts), **joined)


@contextlib.contextmanager
def local_cluster(workers: int, log_dir: Path) -> Iterator[str]:
    """A real cluster on this machine for as long as the block runs: a ``dask
    scheduler`` and ``workers`` single-threaded ``dask worker`` processes, started from
    this install (logs in ``log_dir``); yields the scheduler's address."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    address = f"tcp://127.0.0.1:{port}"
    dask = str(Path(sys.executable).with_name("dask"))
    log_dir.mkdir(parents=True, exist_ok=True)

    def start(name: str, *argv: str) -> subprocess.Popen:
        with open(log_dir / f"{name}.log", "w") as log:
            return subprocess.Popen([dask, *argv, "--no-dashboard"], stdout=log, stderr=log,
                                    env={**os.environ, "PYTHONUNBUFFERED": "1"})

    procs = [start("scheduler", "scheduler", "--host", "127.0.0.1", "--port", str(port))]
    try:
        procs += [start(f"worker{i}", "worker", address, "--nworkers", "1", "--nthreads",
                        "1", "--name", f"w{i}") for i in range(workers)]
        _client(address).wait_for_workers(workers, timeout=120)
        yield address
    finally:
        close_clients()  # this process's clients, before their scheduler goes
        for p in procs:
            if p.poll() is None:
                p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
