"""Which servo commands came too late for their servo frame, from the device's echo.

The firmware takes a servo command as it arrives, drives it from its next servo
frame, and echoes, in every sample, the sequence number of the last command it took
(docs/protocol.md).  The command that answers sample k is late when sample k+1 does
not echo it yet: it missed the frame between the two samples and waited a whole one,
and the loop ran a period behind for that step.  The count is a lower bound: a
command that arrives after the frame but before sample k+1 is echoed, and missed
its frame all the same.  The driver feeds
:class:`LateCommands` every sample and every answer it sends; it reports the count
and the share in its diagnostics.  Pure Python, no ROS.
"""

from __future__ import annotations

from ballplate_common.protocol import SEQ_MODULO

# Samples whose answer or echo has not come yet are kept this long (in samples),
# then forgotten: a sample with no answer (no contact, no controller) is no command.
PENDING_SAMPLES = 256


class LateCommands:
    """Answers counted against the echo of the sample after the one they answer."""

    def __init__(self) -> None:
        self._answer_seq: dict[int, int] = {}  # sample stamp → seq of the command answering it
        self._echo_after: dict[int, int] = {}  # sample stamp → seq echoed by the next sample
        self._last_stamp: int | None = None
        self.answered = 0  # answers whose next sample came
        self.late = 0      # of those, the ones that sample did not echo yet

    def sample(self, stamp_ns: int, command_seq: int) -> None:
        """A sample of the device, stamped ``stamp_ns``, echoing ``command_seq``."""
        if self._last_stamp is not None:
            self._echo_after[self._last_stamp] = command_seq
            self._settle(self._last_stamp)
        self._last_stamp = stamp_ns
        self._forget(self._echo_after)
        self._forget(self._answer_seq)

    def answer(self, stamp_ns: int, seq: int) -> None:
        """The command sent with sequence number ``seq`` answers the sample ``stamp_ns``."""
        self._answer_seq[stamp_ns] = seq
        self._settle(stamp_ns)
        self._forget(self._answer_seq)

    @property
    def share(self) -> float:
        """The share of answered samples whose command came too late (0 before any)."""
        return self.late / self.answered if self.answered else 0.0

    def _settle(self, stamp_ns: int) -> None:
        if stamp_ns in self._answer_seq and stamp_ns in self._echo_after:
            seq = self._answer_seq.pop(stamp_ns)
            echo = self._echo_after.pop(stamp_ns)
            self.answered += 1
            # The echo is older than the answer (modulo the 16-bit wrap): not applied yet.
            if (echo - seq) % SEQ_MODULO >= SEQ_MODULO // 2:
                self.late += 1

    @staticmethod
    def _forget(pending: dict[int, int]) -> None:
        while len(pending) > PENDING_SAMPLES:
            del pending[next(iter(pending))]  # the oldest: dicts keep insertion order
