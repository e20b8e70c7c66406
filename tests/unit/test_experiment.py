"""The identification experiment's state machine (ballplate_studies.experiment) and the
controller's excitation input (ballplate_control.excitation)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ballplate_control.excitation import MAX_EXCITATION_RAD, Excitation
from ballplate_studies import identify
from ballplate_studies.experiment import Experiment, Phase

H = 0.02


def held(experiment: Experiment, t0: float, seconds: float, offset_m: float = 0.002) -> float:
    """Readings every sample ``offset_m`` from the reference for ``seconds``; the end."""
    t = t0
    while t < t0 + seconds:
        experiment.reading((offset_m, 0.0), t)
        experiment.tick(t)
        t += H
    return t


def ready(duration_s: float = 2.0, **kw) -> tuple[Experiment, float]:
    e = Experiment(duration_s, H, **kw)
    e.reference((0.0, 0.0))
    return e, held(e, 0.0, 1.2)


def test_a_held_ball_makes_it_ready_and_then_it_plays_the_studies_signal_to_the_end():
    e, t = ready()
    assert e.phase is Phase.READY and e.tick(t) == (0.0, 0.0)
    e.start(t)
    want = identify.prbs(3, 2.0, H, identify.EXPERIMENT_AMPLITUDE_RAD)
    got = []
    for k in range(len(want)):
        e.reading((0.001, 0.0), t + k * H)
        got.append(e.tick(t + k * H))
    assert np.array_equal(np.array(got), want)  # the bench fits exactly this signal
    assert e.tick(t + len(want) * H) == (0.0, 0.0) and e.phase is Phase.DONE


def test_a_ball_not_held_is_refused_and_nothing_is_excited():
    e = Experiment(10.0, H, hold_band_m=0.01, hold_s=1.0, wait_timeout_s=3.0)
    e.reference((0.0, 0.0))
    t = 0.0
    while t < 3.5:  # 2 cm off, or held for only half a second at a time
        e.reading((0.02 if int(t * 2) % 2 else 0.0, 0.0), t)
        assert e.tick(t) == (0.0, 0.0)
        t += H
    assert e.phase is Phase.REFUSED and "not held within 10 mm" in e.why
    with pytest.raises(RuntimeError):
        e.start(t)
    silent = Experiment(10.0, H, wait_timeout_s=1.0)
    silent.tick(0.0)
    silent.tick(1.5)
    assert silent.phase is Phase.REFUSED and "no ball reading" in silent.why


@pytest.mark.parametrize("trouble", ["strays", "vanishes", "ctrl_c"])
def test_the_excitation_stops_at_once_when_the_ball_strays_or_vanishes_or_on_ctrl_c(trouble):
    e, t = ready(10.0, abort_band_m=0.05)
    e.start(t)
    assert e.tick(t) != (0.0, 0.0)
    if trouble == "strays":
        e.reading((0.051, 0.0), t + H)
    elif trouble == "ctrl_c":
        e.stop()
    else:
        e.reading((0.0, 0.0), t)
        t += 1.01  # no reading for over a second
    assert e.tick(t + H) == (0.0, 0.0) and e.phase is Phase.ABORTED
    assert e.why


def test_bad_numbers_are_refused_by_name():
    with pytest.raises(ValueError, match="hold_band_m"):
        Experiment(10.0, H, hold_band_m=0.0)
    with pytest.raises(ValueError, match="duration_s"):
        Experiment(math.nan, H)


def test_the_controller_adds_a_fresh_excitation_clipped_and_drops_a_stale_one():
    ex = Excitation(timeout_s=0.1)
    assert ex.added((0.1, -0.1), 0.35, 0.0) == (0.1, -0.1)  # none yet
    assert ex.receive((0.1, -0.2), now_s=1.0)
    assert ex.added((0.3, -0.1), 0.35, 1.05) == (0.35, pytest.approx(-0.3))  # clipped
    assert ex.added((0.3, -0.1), 0.35, 1.11) == (0.3, -0.1)  # stale: the tool stopped
    assert ex.receive((0.05, 0.05), now_s=2.0) and ex.fresh(2.0)
    for bad in ((math.nan, 0.0), (MAX_EXCITATION_RAD * 1.01, 0.0), (0.1,)):
        assert not ex.receive(bad, now_s=2.01)
        assert ex.added((0.0, 0.0), 0.35, 2.02) == (0.0, 0.0)  # and the last is gone
    assert ex.refused == 3
