"""Late commands from the device's echo: the answer to sample k is on time when sample
k+1 already echoes it (ballplate_driver.late_commands)."""

from __future__ import annotations

from ballplate_common.protocol import SEQ_MODULO
from ballplate_driver.late_commands import PENDING_SAMPLES, LateCommands

H_NS = 20_000_000


def test_an_answer_the_next_sample_echoes_is_on_time_and_one_it_does_not_is_late():
    late = LateCommands()
    late.sample(0, command_seq=6)        # sample 0
    late.answer(0, seq=7)                # its answer, sent as seq 7
    late.sample(H_NS, command_seq=7)     # sample 1 echoes 7: on time
    late.answer(H_NS, seq=8)
    late.sample(2 * H_NS, command_seq=7)  # sample 2 still echoes 7: 8 missed its frame
    assert (late.answered, late.late) == (2, 1) and late.share == 0.5


def test_an_answer_sent_after_the_next_sample_came_is_late():
    late = LateCommands()
    late.sample(0, command_seq=1)
    late.sample(H_NS, command_seq=1)     # before the answer to sample 0 was even sent
    late.answer(0, seq=2)
    assert (late.answered, late.late) == (1, 1)


def test_a_later_echo_counts_as_on_time_and_the_sequence_wraps():
    late = LateCommands()
    late.sample(0, command_seq=SEQ_MODULO - 2)
    late.answer(0, seq=SEQ_MODULO - 1)
    late.sample(H_NS, command_seq=0)     # a newer command (wrapped) applied already
    late.answer(H_NS, seq=1)
    late.sample(2 * H_NS, command_seq=SEQ_MODULO - 1)  # older than 1 across the wrap
    assert (late.answered, late.late) == (2, 1)


def test_samples_without_an_answer_are_no_commands_and_are_forgotten():
    late = LateCommands()
    for k in range(3 * PENDING_SAMPLES):  # no contact, no controller: nothing answered
        late.sample(k * H_NS, command_seq=5)
    assert (late.answered, late.late, late.share) == (0, 0, 0.0)
    assert len(late._echo_after) <= PENDING_SAMPLES
    for k in range(3 * PENDING_SAMPLES):  # answers to samples never seen
        late.answer(-k - 1, seq=k)
    assert len(late._answer_seq) <= PENDING_SAMPLES and late.answered == 0
