"""The emulated firmware against docs/protocol.md, on explicit times (no pty, no ROS)."""

from __future__ import annotations

import dataclasses
import itertools

import pytest

from ballplate_driver import protocol as p
from ballplate_sim.emulator import DEFAULT_CONFIG, Firmware
from ballplate_sim.plant import PlantParams
from ballplate_sim.rig import SimulatedRig


def firmware(position=(0.02, -0.01)) -> tuple[Firmware, list[p.Frame], p.Deframer]:
    rig = SimulatedRig(seed=1)
    rig.reset(position)
    fw = Firmware(rig, PlantParams().pulse_us_per_rad, now_s=0.0)
    host = p.Deframer()
    frames = host.feed(fw.boot(0.0))
    return fw, frames, host


def run(fw: Firmware, host: p.Deframer, until_s: float):
    out, t = [], 0.0
    while t < until_s:
        t = min(until_s, fw.next_event_s())
        out += host.feed(fw.due(t))
    return out


def test_boot_sends_a_hello_and_then_samples_at_the_configured_period():
    fw, hello, host = firmware()
    assert len(hello) == 1 and isinstance(hello[0].message, p.Status)
    assert hello[0].message.boot and hello[0].seq == 0
    frames = run(fw, host, 0.1)
    samples = [f.message for f in frames if isinstance(f.message, p.Sample)]
    assert [s.t_us for s in samples] == [20_000, 40_000, 60_000, 80_000, 100_000]
    assert all(p.pressure_counts(s.z1_counts, s.z2_counts) > 60 for s in samples)
    assert [f.seq for f in frames] == list(range(1, len(frames) + 1))  # no gaps


def test_commands_are_clipped_and_slew_limited_and_reported():
    fw, _, host = firmware()
    c = DEFAULT_CONFIG
    step = c.slew_us_per_s * c.sample_period_us * 1e-6  # 160 µs
    fw.receive(p.encode(p.ServoCommand(2400, 1450), 7), 0.005)
    assert fw.pulses == (1500 + step, 1450)
    for k in range(10):
        fw.receive(p.encode(p.ServoCommand(2400, 1450), 8 + k), 0.01 + 0.001 * k)
    assert fw.pulses == (c.pulse_max_x_us, 1450)  # the limit, reached at the slew rate
    s = [f.message for f in run(fw, host, 0.03) if isinstance(f.message, p.Sample)][-1]
    assert (s.pulse_x_us, s.pulse_y_us, s.command_seq) == (c.pulse_max_x_us, 1450, 17)


def test_each_servo_is_clipped_to_its_own_pulse_range():
    fw, _, host = firmware()
    # Two servos trimmed differently, and a slew rate that lets a command land at once.
    own = dataclasses.replace(DEFAULT_CONFIG, pulse_min_x_us=1100, pulse_max_x_us=1800,
                              pulse_min_y_us=1300, pulse_max_y_us=1950,
                              slew_us_per_s=1_000_000)
    assert not own.problems()
    reply = host.feed(fw.receive(p.encode(own, 1), 0.001))
    assert reply[0].message.config_seq == 1
    fw.receive(p.encode(p.ServoCommand(900, 900), 2), 0.002)
    assert fw.pulses == (1100, 1300)  # each at its own lower limit
    fw.receive(p.encode(p.ServoCommand(2400, 2400), 3), 0.003)
    assert fw.pulses == (1800, 1950)  # each at its own upper limit
    fw.receive(p.encode(p.ServoCommand(1250, 1850), 4), 0.004)
    assert fw.pulses == (1250, 1850)  # inside one range, outside the other's
    s = [f.message for f in run(fw, host, 0.03) if isinstance(f.message, p.Sample)][-1]
    assert (s.pulse_x_us, s.pulse_y_us) == (1250, 1850)


def test_watchdog_levels_the_plate_within_its_timeout():
    fw, _, host = firmware()
    fw.receive(p.encode(p.ServoCommand(1600, 1400), 1), 0.010)
    assert not fw.watchdog
    timeout_s = DEFAULT_CONFIG.watchdog_timeout_ms * 1e-3
    before = run(fw, host, 0.010 + timeout_s - 0.001)
    assert not fw.watchdog and fw.pulses == (1600, 1400)
    after = [f.message for f in run(fw, host, 0.010 + timeout_s + 0.021)]
    samples = [m for m in after if isinstance(m, p.Sample)]
    assert fw.watchdog and fw.trips == 1
    # 100 µs off level and 160 µs of slew per period: level in the first sample after.
    assert (samples[-1].pulse_x_us, samples[-1].pulse_y_us) == (1500, 1500)
    assert before  # samples went on all along
    fw.receive(p.encode(p.ServoCommand(1510, 1500), 2), 0.3)
    assert not fw.watchdog


def test_config_is_applied_or_refused_as_a_whole():
    fw, _, host = firmware()
    good = dataclasses.replace(DEFAULT_CONFIG, sample_period_us=5000)
    reply = host.feed(fw.receive(p.encode(good, 4), 0.001))
    assert reply[0].message.config_seq == 4 and reply[0].message.flags & p.FLAG_CONFIGURED
    bad = dataclasses.replace(DEFAULT_CONFIG, pulse_min_x_us=1600)
    reply = host.feed(fw.receive(p.encode(bad, 5), 0.002))
    assert reply[0].message.config_seq == 4 and reply[0].message.rejected_frames == 1
    samples = [f.message for f in run(fw, host, 0.05) if isinstance(f.message, p.Sample)]
    gaps = {b.t_us - a.t_us for a, b in itertools.pairwise(samples)}
    assert gaps == {5000}


def test_faults_drop_and_corrupt_frames_and_bad_input_is_counted():
    fw, _, host = firmware()
    fw.faults.drop_frames, fw.faults.corrupt_frames = 2, 3
    frames = run(fw, host, 0.2)
    assert host.stats.crc_errors == 3
    tracker = p.SequenceTracker()
    tracker.update(0)
    for f in frames:
        tracker.update(f.seq)
    assert tracker.gaps == 5  # 2 dropped + 3 corrupt never arrived
    garbage = bytes([0x02, 0xFF, 0x13, 0x00]) + p.encode(p.ServoCommand(1500, 1500), 9)[:-3]
    fw.receive(garbage + b"\x00", 0.21)
    status = fw._status()
    assert status.framing_errors + status.crc_errors == 2 and status.commands == 0


def test_place_and_hold_keeps_the_ball_where_the_hand_put_it():
    fw, _, host = firmware()
    fw.place_ball((0.05, 0.04), 0.0, hold=True)
    run(fw, host, 1.0)
    assert tuple(fw.rig.plant.ball_position[0]) == pytest.approx((0.05, 0.04))
    fw.place_ball((0.05, 0.04), 1.0, hold=False)
    run(fw, host, 3.0)  # the servos sag under the ball: left alone, it rolls
    assert tuple(fw.rig.plant.ball_position[0]) != pytest.approx((0.05, 0.04), abs=1e-4)
