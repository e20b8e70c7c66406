"""Studies on a real Dask cluster: a `dask scheduler` and two `dask worker` processes on
localhost run a sweep and a tuning run, and give the local figures bit for bit."""

from __future__ import annotations

import socket
import subprocess
import sys
import time

import pytest
import yaml

from ballplate_control.baselines import PIDParams
from ballplate_control.compensator import default_params
from ballplate_sim.uncertainty import sample_xi
from ballplate_studies.distributed import local_cluster, run_sets_on
from ballplate_studies.robustness import ControllerSet

FIELDS = ("stable", "rms_mm", "max_mm", "jitter_mrad", "saturation_share", "on_plate")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """tcp://127.0.0.1:<port> of a real scheduler with two single-threaded workers."""
    with local_cluster(2, tmp_path_factory.mktemp("dask")) as address:
        yield address


def _sets() -> list[ControllerSet]:
    comp = default_params(2, feedforward=True, integral_rate=1.0, outlier_gate_m=0.008,
                          approach_accel=0.3)
    pid = PIDParams(feedforward=True)
    return [ControllerSet("compensator", "consecutive", comp, comp),
            ControllerSet("pid", "pid", pid, pid)]


def test_a_sweep_on_two_workers_gives_the_local_figures_bit_for_bit(cluster):
    from dask.distributed import Client

    plants = sample_xi(7, 12)
    local = run_sets_on(_sets(), plants, 6.0)
    shares = []
    remote = run_sets_on(_sets(), plants, 6.0, scheduler=cluster, chunk=3,
                         progress=shares.append)
    assert shares[-1] == 1.0 and len(shares) == 4  # 12 plants in chunks of 3
    for a, b in zip(local, remote, strict=True):
        assert a.name == b.name and a.variants == b.variants
        for field in FIELDS:
            assert getattr(a, field).tobytes() == getattr(b, field).tobytes(), field
    with Client(cluster) as client:  # both workers took tasks
        counts = client.run(lambda dask_worker: len(dask_worker.state.log))
    assert len(counts) == 2 and all(n > 0 for n in counts.values()), counts


def test_the_tuner_on_the_cluster_writes_what_it_writes_locally(cluster, tmp_path):
    argv = ["--controller", "pid", "--budget", "4", "--train-plants", "4",
            "--test-plants", "4", "--duration", "6"]
    here, there = tmp_path / "here", tmp_path / "there"
    before = _tasks_done(cluster)
    for out, extra in ((here, []), (there, ["--scheduler", cluster])):
        proc = subprocess.run([sys.executable, "-m", "ballplate_studies.tune", *argv,
                               "--out", str(out), *extra], capture_output=True, text=True,
                              timeout=600)
        assert proc.returncode == 0, proc.stderr[-2000:]
    assert yaml.safe_load((here / "pid.yaml").read_text()) == yaml.safe_load(
        (there / "pid.yaml").read_text())
    figures = [[line for line in (d / "pid.md").read_text().splitlines()
                if line.startswith(("- training CVaR", "- test,"))] for d in (here, there)]
    assert figures[0] == figures[1] and len(figures[0]) == 3
    assert _tasks_done(cluster) > before  # the second run's evaluations ran there


def _tasks_done(address: str) -> int:
    """Tasks the cluster's workers have run so far."""
    from dask.distributed import Client

    with Client(address) as client:
        return sum(client.run(lambda dask_worker: len(dask_worker.state.log)).values())


def test_no_scheduler_at_the_address_is_one_line_and_exit_2(tmp_path):
    start = time.monotonic()
    proc = subprocess.run([sys.executable, "-m", "ballplate_studies.tune", "--controller",
                           "pid", "--budget", "2", "--train-plants", "1", "--test-plants", "1",
                           "--duration", "6", "--scheduler", f"tcp://127.0.0.1:{_free_port()}",
                           "--out", str(tmp_path)], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines()[-1].startswith("tune: the Dask scheduler tcp://")
    assert time.monotonic() - start < 120
