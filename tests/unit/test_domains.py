"""ROS domain leases: no two graphs on one machine share a domain by chance."""

from __future__ import annotations

import subprocess
import sys

import pytest

from ballplate_common import domains


def test_two_leases_never_hold_the_same_domain_and_a_released_one_is_free_again(tmp_path):
    a, b = domains.DomainLease(5, tmp_path), domains.DomainLease(5, tmp_path)
    first = a.claim()
    assert b.claim() != first
    a.release()
    assert domains.DomainLease(5, tmp_path).claim() == first


def test_a_domain_another_process_holds_is_skipped(tmp_path):
    """The lock is the machine's, not the process's: another suite or demo holds it."""
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys; from pathlib import Path; "
         "from ballplate_common.domains import DomainLease; "
         f"lease = DomainLease(0, Path({str(tmp_path)!r})); print(lease.claim(), flush=True); "
         "sys.stdin.read()"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        held = int(holder.stdout.readline())
        assert held == 1
        assert domains.DomainLease(0, tmp_path).claim() == 2
    finally:
        holder.communicate("")
    assert domains.DomainLease(0, tmp_path).claim() == 1  # its exit dropped the lock


def test_a_lease_scans_every_domain_for_the_last_free_one(tmp_path):
    holder = domains.DomainLease(0, tmp_path)
    held = [holder.claim() for _ in range(100)]  # 1..100
    assert domains.DomainLease(0, tmp_path).claim() == 101 not in held


def test_by_default_a_lease_starts_from_the_process_id_and_can_claim_after_release(
        tmp_path):
    lease = domains.DomainLease(lock_dir=tmp_path)
    first = lease.claim()
    assert 1 <= first <= 101
    lease.release()
    lease.release()  # twice is harmless
    assert 1 <= lease.claim() <= 101


def test_every_domain_in_use_is_a_clear_error(tmp_path):
    lease = domains.DomainLease(0, tmp_path)
    claimed = [lease.claim() for _ in range(101)]
    assert sorted(claimed) == list(range(1, 102))
    with pytest.raises(RuntimeError, match=r"every ROS domain 1\.\.101 is in use"):
        domains.DomainLease(0, tmp_path).claim()


def test_the_run_domain_is_the_option_else_ros_domain_id_else_a_lease(tmp_path, monkeypatch):
    lease = domains.DomainLease(40, tmp_path)
    monkeypatch.setenv("ROS_DOMAIN_ID", "44")
    assert domains.run_domain(7, lease) == 7
    assert domains.run_domain(None, lease) == 44
    monkeypatch.setenv("ROS_DOMAIN_ID", "forty")
    with pytest.raises(ValueError, match="ROS_DOMAIN_ID='forty' is not a domain number"):
        domains.run_domain(None, lease)
    monkeypatch.delenv("ROS_DOMAIN_ID")
    leased = domains.run_domain(None, lease)
    assert leased == 41
    assert domains.DomainLease(40, tmp_path).claim() != leased  # held
