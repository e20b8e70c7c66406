"""ROS domain IDs leased on this machine, so that no two graphs share one by chance.

A graph that hears another graph's ``/clock``, measurements or commands is not the
graph it was started as. The demos and the test suite each take their domain from
:class:`DomainLease`: an exclusive lock file per domain in the temporary directory,
held for as long as the lease is (a process that dies drops its locks with it).
Pure Python, no ROS.
"""

from __future__ import annotations

import fcntl
import os
import tempfile
from pathlib import Path

# Above 101 the DDS ports of a domain reach into Linux's ephemeral range (the ROS 2
# documentation's limit), so leases come from 1..101.
FIRST_DOMAIN, LAST_DOMAIN = 1, 101
LOCK_DIR = Path(tempfile.gettempdir())


def lock_path(domain: int, lock_dir: Path = LOCK_DIR) -> Path:
    return lock_dir / f"ballplate-ros-domain-{domain}.lock"


class DomainLease:
    """Exclusive use of ROS domain IDs on this machine for as long as it is held.

    ``start`` only spreads the search (by default from this process's id, so that
    suites started side by side do not all try the same domains first).
    """

    def __init__(self, start: int | None = None, lock_dir: Path = LOCK_DIR) -> None:
        self._files: list = []
        self._next = (os.getpid() if start is None else start) % LAST_DOMAIN
        self._lock_dir = lock_dir

    def claim(self) -> int:
        """A free domain, held from now on; RuntimeError when all are in use."""
        for _ in range(LAST_DOMAIN - FIRST_DOMAIN + 1):
            domain = FIRST_DOMAIN + self._next % LAST_DOMAIN
            self._next += 1
            f = open(lock_path(domain, self._lock_dir), "w")
            try:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                f.close()
                continue
            self._files.append(f)
            return domain
        raise RuntimeError(f"every ROS domain {FIRST_DOMAIN}..{LAST_DOMAIN} is in use by "
                           "other ballplate graphs on this machine")

    def release(self) -> None:
        for f in self._files:
            f.close()  # closing drops the lock
        self._files = []


def run_domain(requested: int | None, lease: DomainLease) -> int:
    """The domain a graph runs in: ``requested`` (a command-line option), else
    ``$ROS_DOMAIN_ID`` when it is set, else one ``lease`` claims."""
    if requested is not None:
        return requested
    env_domain = os.environ.get("ROS_DOMAIN_ID", "").strip()
    if env_domain:
        if not env_domain.isdigit():
            raise ValueError(f"ROS_DOMAIN_ID={env_domain!r} is not a domain number")
        return int(env_domain)
    return lease.claim()
