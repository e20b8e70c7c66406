"""The emulated firmware against docs/protocol.md, on explicit times (no pty, no ROS)."""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import os
import select
import signal
import socket
import sys
import types

import pytest

from ballplate_common import protocol as p
from ballplate_sim.emulator import (
    CONTROL_HELP,
    DEFAULT_CONFIG,
    Control,
    Firmware,
    Pty,
    _parse,
    _ros_overrides,
    _write,
    main,
)
from ballplate_sim.plant import PlantParams
from ballplate_sim.rig import SimulatedRig
from ballplate_sim.touchscreen import TouchScreenParams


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
    fw.place_ball((0.05, 0.04), 1.0)  # without hold: the hand lets go
    run(fw, host, 3.0)  # the servos sag under the ball: left alone, it rolls
    assert tuple(fw.rig.plant.ball_position[0]) != pytest.approx((0.05, 0.04), abs=1e-4)


# ---------------------------------------------------------------- status and samples


def statuses(frames) -> list[p.Status]:
    return [f.message for f in frames if isinstance(f.message, p.Status)]


def samples_of(frames) -> list[p.Sample]:
    return [f.message for f in frames if isinstance(f.message, p.Sample)]


def status(flags: int, uptime_ms: int = 0, config_seq: int = 0, **counters) -> p.Status:
    """A status frame of this firmware (1.0, 20 ms) with the given flags and counters."""
    fields = dict(crc_errors=0, framing_errors=0, unknown_frames=0, rejected_frames=0,
                  watchdog_trips=0, commands=0, tx_dropped=0)
    return p.Status(1, 0, flags, 0, uptime_ms, 20_000, config_seq, **{**fields, **counters})


def test_hello_and_status_every_second_carry_the_documented_fields():
    rig = SimulatedRig(seed=1)
    fw = Firmware(rig, PlantParams().pulse_us_per_rad, now_s=0.0)
    host = p.Deframer()
    wire = fw.boot(0.0)
    assert wire[:1] == b"\x00"  # the lone delimiter before the first frame
    (hello,) = host.feed(wire)
    # No command yet: the plate is held level, so WATCHDOG is set from the start.
    assert hello.seq == 0 and hello.message == status(p.FLAG_BOOT | p.FLAG_WATCHDOG)
    frames = run(fw, host, 2.05)
    assert statuses(frames) == [status(p.FLAG_WATCHDOG, 1000), status(p.FLAG_WATCHDOG, 2000)]
    samples = samples_of(frames)
    # The device clock counts from boot, µs exact; before any command seq 0 is reported.
    assert [s.t_us for s in samples] == [20_000 * k for k in range(1, 103)]
    assert {(s.pulse_x_us, s.pulse_y_us, s.command_seq) for s in samples} == {(1500, 1500, 0)}
    fw.receive(p.encode(p.ServoCommand(1500, 1500), 1), 2.06)
    assert fw.watchdog is False  # the control socket reports it as JSON false
    (reply,) = host.feed(fw.receive(p.encode(DEFAULT_CONFIG, 2), 2.06))
    assert reply.message == status(p.FLAG_CONFIGURED, 2060, config_seq=2, commands=1)


def test_a_reboot_starts_the_device_clock_and_the_numbering_again():
    fw, _, host = firmware()
    run(fw, host, 1.5)
    (hello,) = host.feed(fw.boot(1.5))  # the host opened the port: DTR resets the board
    assert hello.seq == 0 and hello.message == status(p.FLAG_BOOT | p.FLAG_WATCHDOG)
    frames = run(fw, host, 2.55)
    assert [s.t_us for s in samples_of(frames)][:3] == [20_000, 40_000, 60_000]
    assert statuses(frames) == [status(p.FLAG_WATCHDOG, 1000)]
    assert frames[0].seq == 1


class StillRig:
    """A rig without physics (the ball never moves): the device clock's tests run
    hours of device time, which the plant would take minutes to integrate."""

    read_offset_s = 0.002

    def hold(self, servo_command_rad, duration_s: float) -> None:
        pass

    def read_x(self):
        return "x read"

    def read_y(self, x_read):
        return types.SimpleNamespace(counts=(600, 455, 429))


def test_the_sample_clock_wraps_at_two_to_the_32_microseconds_like_micros():
    fw = Firmware(StillRig(), PlantParams().pulse_us_per_rad, now_s=0.0)
    host = p.Deframer()
    host.feed(fw.boot(0.0))
    slow = dataclasses.replace(DEFAULT_CONFIG, sample_period_us=1_000_000)
    host.feed(fw.receive(p.encode(slow, 1), 0.0))
    fw.faults.stall_until_s = 4294.5  # silent until just before the wrap (71.6 min)
    frames = host.feed(fw.due(4297.0))
    assert [s.t_us for s in samples_of(frames)] == [4_295_000_000 - 2**32,
                                                    4_296_000_000 - 2**32,
                                                    4_297_000_000 - 2**32]


def test_pressure_is_reported_as_two_reads_and_no_touch_reads_zero_everywhere():
    fw, _, host = firmware(position=(0.3, 0.0))  # off the screen's active area
    samples = samples_of(run(fw, host, 0.1))
    assert samples and all((s.x_counts, s.y_counts) == (0, 0) for s in samples)
    assert {p.pressure_counts(s.z1_counts, s.z2_counts) for s in samples} == {0}


def test_x_is_read_two_milliseconds_before_y():
    # A ball rolling along x at 1 m/s on the level plate, read by a noise-free screen:
    # its x count is where it was 2 ms before the sample instant, 5.5 counts behind.
    screen = TouchScreenParams(noise_std_m=0.0)
    rig = SimulatedRig(screen_params=screen, seed=1)
    x0_m, v_m_s = -0.1, 1.0
    rig.reset((x0_m, 0.0), (v_m_s, 0.0))
    fw = Firmware(rig, PlantParams().pulse_us_per_rad, now_s=0.0)
    host = p.Deframer()
    host.feed(fw.boot(0.0))
    (gx, _), (ox, oy) = screen.counts_per_m, screen.counts_offset
    for s in samples_of(run(fw, host, 0.1)):
        x_at_x_read = x0_m + v_m_s * (s.t_us * 1e-6 - screen.x_to_y_read_offset_s)
        assert abs(s.x_counts - (ox + gx * x_at_x_read)) <= 1.0
        assert s.y_counts == oy


# ------------------------------------------------------------------- host input


def test_every_kind_of_bad_input_is_counted_in_its_own_status_field():
    fw, _, host = firmware()
    head = p.HEADER.pack(p.PROTOCOL_VERSION, 0x09, 5)  # a type nobody defined
    unknown_type = p.cobs_encode(head + p.CRC.pack(p.crc16_ccitt_false(head))) + b"\x00"
    head = p.HEADER.pack(p.PROTOCOL_VERSION, p.ServoCommand.TYPE, 6) + b"\xdc\x05"
    short_command = p.cobs_encode(head + p.CRC.pack(p.crc16_ccitt_false(head))) + b"\x00"
    bad_crc = bytearray(p.encode(p.ServoCommand(1500, 1500), 7))
    bad_crc[3] ^= 0x10
    rejected = dataclasses.replace(DEFAULT_CONFIG, oversampling=0)
    inputs = [
        p.encode(p.Sample(0, 0, 0, 0, 0, 1500, 1500, 0), 1),  # device → host frames
        p.encode(fw._status(), 2),
        p.encode(p.ServoCommand(1500, 1500), 3, version=2),
        unknown_type, short_command, bytes(bad_crc),
        bytes([0x05, 0x01]) + b"\x00",  # a COBS block that runs past the frame
        b"\x01" * 100 + b"\x00",        # no delimiter in time: an overrun
        p.encode(rejected, 8), p.encode(rejected, 9),
    ]
    for k, data in enumerate(inputs):
        assert not host.feed(fw.receive(data, 0.001 * (k + 1)))[1:]
    for k in range(3):
        fw.receive(p.encode(p.ServoCommand(1500, 1500), 10 + k), 0.02 + 0.001 * k)
    (reply,) = host.feed(fw.receive(p.encode(DEFAULT_CONFIG, 13), 0.022))
    assert reply.message == status(p.FLAG_CONFIGURED, 22, config_seq=13, crc_errors=1,
                                   framing_errors=2, unknown_frames=5, rejected_frames=2,
                                   commands=3)


def test_configs_in_one_read_are_answered_each_and_apply_from_the_next_sample():
    fw, _, host = firmware()
    fast = dataclasses.replace(DEFAULT_CONFIG, sample_period_us=5000)
    both = p.encode(DEFAULT_CONFIG, 1) + p.encode(fast, 2)
    replies = host.feed(fw.receive(both, 0.001))
    assert [r.message.config_seq for r in replies] == [1, 2]
    # From the last sample (boot), so the first sample at once follows the new period.
    assert [s.t_us for s in samples_of(run(fw, host, 0.02))] == [5000, 10_000, 15_000, 20_000]


def test_a_config_between_the_x_and_the_y_read_leaves_that_sample_on_time():
    fw, _, host = firmware()
    run(fw, host, 0.019)  # X of the first sample was read at 18 ms
    fast = dataclasses.replace(DEFAULT_CONFIG, sample_period_us=5000)
    host.feed(fw.receive(p.encode(fast, 1), 0.019))
    assert [s.t_us for s in samples_of(run(fw, host, 0.031))] == [20_000, 25_000, 30_000]


def test_the_watchdog_trips_at_its_deadline_each_time_and_counts_each_trip():
    fw, _, host = firmware()
    fw.receive(p.encode(p.ServoCommand(1600, 1400), 1), 0.010)
    deadline_s = 0.010 + DEFAULT_CONFIG.watchdog_timeout_ms * 1e-3
    # No sample event lies between the deadline (210 ms) and the next X read (218 ms):
    # the flag rises at the deadline itself, as the status a config gets in reply shows.
    run(fw, host, deadline_s + 0.0005)
    (reply,) = host.feed(fw.receive(p.encode(DEFAULT_CONFIG, 2), deadline_s + 0.0005))
    assert reply.message.flags & p.FLAG_WATCHDOG and reply.message.watchdog_trips == 1
    fw.receive(p.encode(p.ServoCommand(1600, 1400), 3), 0.3)
    run(fw, host, 0.6)
    (reply,) = host.feed(fw.receive(p.encode(DEFAULT_CONFIG, 4), 0.6))
    assert reply.message.watchdog_trips == 2 and reply.message.commands == 2


def test_one_late_call_returns_every_frame_that_fell_due_in_order():
    fw, _, host = firmware()
    stepped = run(firmware()[0], p.Deframer(), 1.11)
    at_once = host.feed(fw.due(1.11))
    assert at_once == stepped and len(samples_of(at_once)) == 55 and statuses(at_once)


# ----------------------------------------------------------------------- faults


def test_a_stall_drops_what_falls_in_it_and_the_status_counts_it():
    fw, _, host = firmware()
    fw.faults.stall_until_s = 0.09  # the samples at 20, 40, 60 and 80 ms
    frames = run(fw, host, 1.0)
    assert frames[0].seq == 5 and samples_of(frames)[0].t_us == 100_000
    assert statuses(frames) == [status(p.FLAG_WATCHDOG, 1000, tx_dropped=4)]


def test_a_corrupted_frame_always_fails_the_crc_whatever_its_crc_was():
    # The reply to config seq k at boot: find a k whose frame's last CRC byte is 0xA5,
    # the very value the corruption XORs in.
    def reply(k):
        return status(p.FLAG_WATCHDOG | p.FLAG_CONFIGURED, config_seq=k)
    k = next(k for k in range(1, 1 << 16) if p.frame_body(reply(k), 1)[-1] == 0xA5)
    fw, _, host = firmware()
    assert host.feed(fw.receive(p.encode(DEFAULT_CONFIG, k), 0.0))[0].message == reply(k)
    fw, _, host = firmware()
    fw.faults.corrupt_frames = 1
    assert host.feed(fw.receive(p.encode(DEFAULT_CONFIG, k), 0.0)) == []
    assert host.stats.crc_errors == 1


def test_a_firmware_speaking_another_version_is_dropped_and_named_by_the_host():
    rig = SimulatedRig(seed=1)
    fw = Firmware(rig, PlantParams().pulse_us_per_rad, now_s=0.0, version=2)
    host = p.Deframer()
    assert host.feed(fw.boot(0.0)) == [] and run(fw, host, 0.1) == []
    assert host.stats.version_mismatches == 6 and host.stats.last_foreign_version == 2


# ------------------------------------------------------------------ the plant


def test_a_level_plate_keeps_a_ball_at_its_centre_at_rest():
    fw, _, host = firmware(position=(0.0, 0.0))
    run(fw, host, 1.0)
    assert fw.angles_rad == (0.0, 0.0)
    assert tuple(fw.rig.plant.ball_position[0]) == pytest.approx((0.0, 0.0), abs=1e-9)


def tilted(fw: Firmware, host: p.Deframer, until_s: float, pulses=(2000, 1000)) -> list:
    """Answer every sample with ``pulses`` until ``until_s``; the samples heard."""
    out, t, seq = [], 0.0, 0
    while t < until_s:
        t = min(until_s, fw.next_event_s())
        for s in samples_of(host.feed(fw.due(t))):
            out.append(s)
            seq += 1
            fw.receive(p.encode(p.ServoCommand(*pulses), seq), t)
    return out


def test_a_held_ball_still_feels_the_plate_tilt_in_its_pressure():
    pressures = {}
    for pulses in ((1500, 1500), (2000, 1000)):
        fw, _, host = firmware()
        fw.place_ball((0.03, 0.02), 0.0, hold=True)
        pressures[pulses] = [p.pressure_counts(s.z1_counts, s.z2_counts)
                             for s in tilted(fw, host, 0.4, pulses)][-10:]
    alpha, beta = fw.rig.plant.plate_angle[0]
    assert tuple(fw.rig.plant.ball_position[0]) == pytest.approx((0.03, 0.02))
    # Same noise draws on both runs: the difference is the weight's cos α cos β share.
    drop = fw.rig.screen.params.z_counts_per_newton * PlantParams().ball_mass_kg \
        * PlantParams().gravity_m_s2 * (1 - math.cos(alpha) * math.cos(beta))
    diffs = [a - b for a, b in zip(pressures[(1500, 1500)], pressures[(2000, 1000)],
                                   strict=True)]
    assert drop > 5 and abs(sum(diffs) / len(diffs) - drop) < 1.5


def test_a_command_moves_the_plate_through_the_servos_not_at_the_instant_it_arrives():
    # The ball held still, so only the plate's tilt (in the pressure) can differ; a slew
    # limit that lets the whole step through at once.
    quick = dataclasses.replace(DEFAULT_CONFIG, slew_us_per_s=1_000_000)
    heard = {}
    for command in (None, (2000, 1000)):
        fw, _, host = firmware()
        fw.place_ball((0.03, 0.02), 0.0, hold=True)
        host.feed(fw.receive(p.encode(quick, 1), 0.0))
        run(fw, host, 0.099)  # the X read of the sample at 100 ms is done
        t = fw.next_event_s()
        if command:
            fw.receive(p.encode(p.ServoCommand(*command), 2), t)
        (s,) = samples_of(host.feed(fw.due(t)))
        heard[command] = (s.pulse_x_us, p.pressure_counts(s.z1_counts, s.z2_counts))
    # In force at once, but the plate has not moved yet when Y is read at that instant.
    assert heard[(2000, 1000)][0] == 2000 and heard[None][0] == 1500
    assert heard[(2000, 1000)][1] == heard[None][1]


def test_a_ball_placed_on_a_tilted_plate_starts_from_rest_on_that_tilt():
    fw, _, host = firmware()
    tilted(fw, host, 0.1)
    fw.place_ball((-0.02, 0.03), 0.1)  # let go at once
    reference = SimulatedRig(seed=1)
    reference.reset((-0.02, 0.03), (0.0, 0.0), fw.angles_rad)
    reference.hold(fw.angles_rad, 0.05)
    tilted(fw, host, 0.15)
    fw.receive(p.encode(p.ServoCommand(2000, 1000), 99), 0.15)  # the rig up to 150 ms
    assert fw.angles_rad == pytest.approx((math.pi / 4, -math.pi / 4))
    assert tuple(fw.rig.plant.ball_position[0]) == pytest.approx(
        tuple(reference.plant.ball_position[0]), abs=1e-6)
    assert tuple(fw.rig.plant.ball_position[0]) != pytest.approx((-0.02, 0.03), abs=1e-3)


# ------------------------------------------------------------- the command line


def test_options_and_their_defaults():
    args = _parse([])
    assert (args.link, args.control, args.seed, args.counts_per_m, args.counts_offset,
            args.noise_std_m) == (None, None, 1, None, None, None)
    assert tuple(args.initial_position) == (0.0, 0.0)
    assert tuple(args.level_error_deg) == (0.0, 0.0)
    assert args.protocol_version == p.PROTOCOL_VERSION
    args = _parse(["--link", "/tmp/tty", "--control", "/tmp/ctl", "--seed", "7",
                   "--initial-position", "0.01", "-0.02", "--counts-per-m", "2800", "3500",
                   "--counts-offset", "500", "520", "--noise-std-m", "0.001",
                   "--level-error-deg", "0.5", "-0.25", "--protocol-version", "2"])
    assert (args.link, args.control, args.seed, args.noise_std_m, args.protocol_version) \
        == ("/tmp/tty", "/tmp/ctl", 7, 0.001, 2)
    assert [args.initial_position, args.counts_per_m, args.counts_offset,
            args.level_error_deg] == [[0.01, -0.02], [2800.0, 3500.0], [500.0, 520.0],
                                      [0.5, -0.25]]


def test_without_argv_the_process_arguments_are_parsed(monkeypatch):
    monkeypatch.setattr(sys, "argv", ["emulator", "--seed", "5"])
    assert _parse(None).seed == 5


def test_ros_style_parameters_set_the_options_of_the_same_name():
    assert _ros_overrides(["-p", "initial_position:=[0.01, -0.02]", "-p", "seed:=3",
                           "-p", "link:=/tmp/a:=b"]) \
        == ["--initial-position", "0.01", "-0.02", "--seed", "3", "--link", "/tmp/a:=b"]
    # Remaps, parameter files and the rest of what a launch file adds are not options.
    assert _ros_overrides(["-r", "__node:=emulator", "--params-file", "x.yaml"]) == []
    args = _parse(["--ros-args", "-r", "__node:=emulator", "-p", "seed:=3",
                   "-p", "protocol_version:=2"])
    assert (args.seed, args.protocol_version) == (3, 2)
    args = _parse(["--control", "/tmp/ctl", "--ros-args", "-p", "link:=/tmp/tty"])
    assert (args.control, args.link) == ("/tmp/ctl", "/tmp/tty")


def test_help_documents_every_option_and_the_control_socket(capsys):
    with pytest.raises(SystemExit) as stop:
        _parse(["--help"])
    assert stop.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: emulator ")
    assert "a virtual Arduino bridge on a pseudo-terminal, backed by the simulated rig." in out
    assert CONTROL_HELP in out  # as written: one op a line
    for usage in ("--initial-position X_M Y_M", "--counts-per-m GX GY",
                  "--counts-offset OX OY", "--level-error-deg X_DEG Y_DEG"):
        assert usage in out
    options = " ".join(out.split("options:")[1].split())
    for option, words in (("--link LINK", "symlink to the current pty"),
                          ("--control CONTROL", "control socket"),
                          ("--seed SEED", "noise seed"),
                          ("--counts-per-m GX GY", "screen gain"),
                          ("--counts-offset OX OY", "at the plate centre"),
                          ("--noise-std-m NOISE_STD_M", "position noise"),
                          ("--level-error-deg X_DEG Y_DEG", "at their level pulse"),
                          ("--protocol-version PROTOCOL_VERSION", "protocol version to speak")):
        assert words in options.split(option, 1)[1].split(" --")[0], option


@pytest.fixture
def signals_kept():
    """``main`` installs its SIGINT/SIGTERM handlers: give pytest its own back."""
    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    yield
    for s, handler in saved.items():
        signal.signal(s, handler)


def nowhere(tmp_path) -> list[str]:
    # A link and a socket in a folder that does not exist: a run that got past the rig's
    # checks fails there at once instead of serving forever.
    return ["--link", str(tmp_path / "none" / "tty"), "--control", str(tmp_path / "none" / "c")]


@pytest.mark.parametrize(("options", "words"), [
    (["--counts-per-m", "5000", "3600"], "outside the ADC"),
    (["--counts-offset", "900", "512"], "outside the ADC"),
    (["--noise-std-m", "-0.001"], "noise_std_m must be a finite number >= 0 (got -0.001)"),
    (["--level-error-deg", "12", "0"], "level_error_rad must be within"),
    (["--initial-position", "nan", "0"], "ball_position"),
])
def test_a_rig_that_cannot_be_built_exits_2_with_one_line(options, words, tmp_path, capsys,
                                                           signals_kept):
    assert main([*options, *nowhere(tmp_path)]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.startswith("emulator: ") and words in err
    assert len(err.splitlines()) == 1


def test_a_rig_that_can_be_built_gets_as_far_as_opening_the_port(tmp_path, signals_kept):
    options = ["--seed", "3", "--counts-per-m", "2700", "3500", "--counts-offset", "510", "515",
               "--noise-std-m", "0.001", "--level-error-deg", "1", "-1",
               "--initial-position", "0.01", "0.02", "--protocol-version", "2"]
    with pytest.raises(FileNotFoundError):
        main([*options, *nowhere(tmp_path)])


# -------------------------------------------------------- the pty and the socket


def wait_readable(fd, timeout_s: float = 2.0) -> None:
    ready, _, _ = select.select([fd], [], [], timeout_s)
    assert ready, "nothing to read"


def test_the_pty_passes_bytes_untouched_both_ways_and_knows_when_the_host_has_it():
    pty = Pty(None)
    fw = Firmware(SimulatedRig(seed=1), PlantParams().pulse_us_per_rad, now_s=0.0)
    try:
        assert not pty.host_has_it_open()  # nobody opened the slave yet
        host = os.open(pty.path, os.O_RDWR | os.O_NOCTTY)
        try:
            _write(pty, b"\x00\n\r\x03\x11frame\x00", fw)
            wait_readable(host)
            assert os.read(host, 100) == b"\x00\n\r\x03\x11frame\x00"  # raw: no translation
            os.write(host, b"\r\n\x00cmd")
            wait_readable(pty.master)
            assert pty.host_has_it_open()  # with the host's bytes waiting too
            assert os.read(pty.master, 100) == b"\r\n\x00cmd"  # and no echo of ours
            _write(pty, b"", fw)
            assert pty.host_has_it_open() and fw.tx_dropped == 0
        finally:
            os.close(host)
        assert not pty.host_has_it_open()
    finally:
        pty.close()
    with pytest.raises(OSError):
        os.fstat(pty.master)


def test_a_full_pty_buffer_drops_and_counts_instead_of_blocking():
    pty = Pty(None)
    fw = Firmware(SimulatedRig(seed=1), PlantParams().pulse_us_per_rad, now_s=0.0)
    host = os.open(pty.path, os.O_RDWR | os.O_NOCTTY)  # open, but never read
    try:
        assert not os.get_blocking(pty.master)  # a full buffer must not stall the loop
        for _ in range(1000):
            _write(pty, b"\x55" * 1024, fw)
            if fw.tx_dropped:
                break
        assert fw.tx_dropped == 1
        # The kernel moves what the master holds on into the line discipline behind
        # the writer's back, so a few more writes may go through until both are full
        # (its 4 KiB at most); every other one is dropped and counted, none blocks.
        for _ in range(20):
            _write(pty, b"\x55" * 1024, fw)
        assert 1 + 20 - 4 <= fw.tx_dropped <= 1 + 20
    finally:
        os.close(host)
        pty.close()


def test_a_frame_the_pty_takes_only_part_of_is_counted_dropped(monkeypatch):
    from ballplate_sim import emulator

    fw = Firmware(SimulatedRig(seed=1), PlantParams().pulse_us_per_rad, now_s=0.0)
    pty = Pty(None)
    try:
        monkeypatch.setattr(emulator.os, "write", lambda fd, data: len(data) - 1)
        _write(pty, b"\x55" * 26, fw)  # the host would get a frame cut short
        assert fw.tx_dropped == 1
        monkeypatch.setattr(emulator.os, "write", lambda fd, data: len(data))
        _write(pty, b"\x55" * 26, fw)
        assert fw.tx_dropped == 1
    finally:
        monkeypatch.undo()
        pty.close()


def test_the_link_follows_each_new_pty_and_the_host_opens_it_there(tmp_path):
    link = tmp_path / "tty"
    first = Pty(str(link))
    try:
        assert os.readlink(link) == first.path
        second = Pty(str(link))  # plugged in again: a new device node
        try:
            assert os.readlink(link) == second.path != first.path
            assert sorted(os.listdir(tmp_path)) == ["tty"]  # no temporary link left
            host = os.open(link, os.O_RDWR | os.O_NOCTTY)
            assert second.host_has_it_open() and not first.host_has_it_open()
            os.close(host)
        finally:
            second.close()
    finally:
        first.close()


def echo(request: dict) -> dict:
    return {"ok": True, "op": request["op"]}


def serve(control: Control, on_request=echo) -> None:
    ready, _, _ = select.select(control.sockets(), [], [], 2.0)
    assert ready, "the control socket saw nothing"
    control.handle(ready, on_request)


def reply(client: socket.socket) -> dict:
    line = b""
    while not line.endswith(b"\n"):  # a byte at a time: one reply, not the next one too
        byte = client.recv(1)
        assert byte, "the control socket hung up"
        line += byte
    return json.loads(line)


def connect(path) -> socket.socket:
    client = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    client.settimeout(2.0)
    client.connect(str(path))
    return client


def test_the_control_socket_answers_each_line_and_reports_bad_requests(tmp_path):
    path = tmp_path / "ctl"
    path.write_text("a socket a crashed emulator left behind")
    control = Control(str(path))
    try:
        with connect(path) as client:
            serve(control)  # accepts
            client.sendall(b'{"op": "status"}\n{"op": "pla')
            serve(control)
            assert reply(client) == {"ok": True, "op": "status"}
            client.sendall(b'ce"}\nnot json\n{"no": "op"}\n')
            serve(control)
            assert reply(client) == {"ok": True, "op": "place"}
            bad = [reply(client), reply(client)]
            assert [r["ok"] for r in bad] == [False, False]
            assert "Expecting value" in bad[0]["error"] and bad[1]["error"] == "'op'"
    finally:
        control.close()
    assert not path.exists()
    control.close()  # a second close finds the socket file gone, and says nothing


def test_one_pass_serves_every_ready_client_whatever_comes_before_it(tmp_path):
    path = tmp_path / "ctl"
    control = Control(str(path))
    first, second = connect(path), connect(path)
    outsider, other_end = socket.socketpair()
    try:
        while len(control.clients) < 2:
            serve(control)
        first.close()  # a hang-up ahead of a request (clients in the order they came)
        second.sendall(b'{"op": "status"}\n')
        late = connect(path)  # and a new connection ahead of both
        mine = [control.server, *control.clients]
        other_end.sendall(b"x")
        ready, _, _ = select.select([outsider, *mine], [], [], 2.0)
        assert len(ready) == 4
        control.handle(ready, echo)  # the outsider is not one of its sockets: ignored
        second.settimeout(0.0)  # answered in this very pass
        assert reply(second) == {"ok": True, "op": "status"} and len(control.clients) == 2
        late.close()
    finally:
        for s in (second, outsider, other_end):
            s.close()
        control.close()


# ------------------------------------------------------------ a hidden rig of Ξ

def test_a_delayed_command_takes_effect_whole_sample_periods_after_it_came():
    rig = SimulatedRig(seed=1)
    fw = Firmware(rig, PlantParams().pulse_us_per_rad, now_s=0.0, command_delay_samples=2)
    host = p.Deframer()
    host.feed(fw.boot(0.0))
    run(fw, host, 0.019)
    fw.receive(p.encode(p.ServoCommand(1600, 1400), 3), 0.019)
    run(fw, host, 0.0589)
    assert fw.pulses == (1500, 1500)  # not yet: 2 × 20 ms after 19 ms is 59 ms
    run(fw, host, 0.0591)
    assert fw.pulses == (1600, 1400)


def test_a_dropout_makes_the_sample_read_no_contact():
    draws = iter([False, True, True, False])
    rig = SimulatedRig(seed=1)
    fw = Firmware(rig, PlantParams().pulse_us_per_rad, now_s=0.0,
                  dropout=lambda: next(draws))
    host = p.Deframer()
    host.feed(fw.boot(0.0))
    samples = [f.message for f in run(fw, host, 0.08) if isinstance(f.message, p.Sample)]
    touched = [p.pressure_counts(s.z1_counts, s.z2_counts) > 60 for s in samples]
    assert touched == [True, False, False, True]


def test_the_hidden_rig_is_the_plant_of_xi_its_seed_draws_and_refuses_a_screen_option():
    from ballplate_sim import emulator
    from ballplate_sim.uncertainty import sample_xi

    fw = emulator._firmware(_parse(["--hidden-rig-seed", "77"]))
    truth = sample_xi(77, 1)[0]
    assert fw.rig.plant.params == truth.plant
    assert fw.rig.screen.params == truth.screen
    assert fw.command_delay_samples == truth.extra_delay_samples
    assert fw.dropout is not None
    other = emulator._firmware(_parse(["--hidden-rig-seed", "78"]))
    assert other.rig.plant.params != fw.rig.plant.params
    with pytest.raises(ValueError, match="--hidden-rig-seed describe the whole rig"):
        emulator._firmware(_parse(["--hidden-rig-seed", "77", "--level-error-deg", "1", "0"]))
    assert _parse(["--ros-args", "-p", "hidden_rig_seed:=5"]).hidden_rig_seed == 5


def test_a_rig_file_puts_the_plant_nodes_rig_behind_the_protocol(tmp_path):
    """config/rig.yaml of `identify`, as the plant node reads it, plus its fitted dead
    time and dropouts."""
    import yaml

    from ballplate_sim import emulator

    path = tmp_path / "rig.yaml"
    path.write_text(yaml.safe_dump({
        "/**/plant": {"ros__parameters": {
            "servo_arm_m": 0.024, "level_error_rad": [0.03, -0.02],
            "rolling_resistance": 0.002, "screen.noise_std_m": 0.001}},
        "/**/identification": {"ros__parameters": {"dead_time_samples": 1,
                                                   "dropout_rate": 0.02}}}))
    fw = emulator._firmware(_parse(["--rig-params", str(path)]))
    assert fw.rig.plant.params.servo_arm_m == 0.024
    assert fw.rig.screen.params.noise_std_m == 0.001
    assert fw.command_delay_samples == 1 and fw.dropout is not None
    # The tilt and the friction are the file's: the ball rolls as on that rig.
    want = SimulatedRig(PlantParams(servo_arm_m=0.024), TouchScreenParams(noise_std_m=0.001),
                        seed=1, level_error_rad=(0.03, -0.02), rolling_resistance=0.002)
    want.reset((0.0, 0.0))
    for rig in (fw.rig, want):
        rig.hold((0.0, 0.0), 0.3)
    assert tuple(fw.rig.plant.ball_position[0]) == tuple(want.plant.ball_position[0])
    assert abs(want.plant.ball_position[0][0]) > 1e-3
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({"/**/plant": {"ros__parameters": {"servo_arm_m": -1.0}}}))
    with pytest.raises(ValueError, match=f"--rig-params {bad}: .*servo_arm_m"):
        emulator._firmware(_parse(["--rig-params", str(bad)]))
    with pytest.raises(ValueError, match="--rig-params and --hidden-rig-seed describe"):
        emulator._firmware(_parse(["--rig-params", str(path), "--hidden-rig-seed", "3"]))


def test_a_turn_that_finds_its_events_overdue_counts_the_emulator_behind_its_clock():
    fw, _, host = firmware()
    run(fw, host, 0.1)  # every event handled at its own instant
    assert fw.behind() == {"n": 0, "total_s": 0.0, "max_ms": 0.0, "samples": 5}
    host.feed(fw.due(0.122))  # the X read of 0.118 s taken 4 ms late: not behind
    assert fw.behind()["n"] == 0
    host.feed(fw.due(0.18, count_behind=False))  # nobody has the port open: no stall
    assert fw.behind()["n"] == 0
    burst = host.feed(fw.due(0.258))  # 60 ms late: three samples go out at once
    assert sum(isinstance(f.message, p.Sample) for f in burst) == 3
    b = fw.behind()
    assert (b["n"], b["samples"]) == (1, 12)
    assert b["total_s"] == pytest.approx(0.06) and b["max_ms"] == pytest.approx(60.0)
    assert fw.behind_summary() == ("emulator: fell behind the wall clock 1 times, 0.06 s in "
                                   "all (longest 60 ms), in 12 samples")


def test_a_command_read_late_comes_after_the_samples_due_before_it():
    """The emulator woke late: a sample was due at 20 ms and the host's command is read
    at 25 ms. The sample reports the pulses before the command, and the rig where it
    was at 20 ms; the command is in force from 25 ms on."""
    fw, _, host = firmware()
    fw.place_ball((0.02, -0.01), 0.0)  # at rest, a free ball: it rolls from here
    frames = host.feed(fw.arrive(p.encode(p.ServoCommand(1600, 1400), 1), 0.025))
    (sample,) = [f.message for f in frames if isinstance(f.message, p.Sample)]
    assert sample.t_us == 20_000
    assert (sample.pulse_x_us, sample.pulse_y_us, sample.command_seq) == (1500, 1500, 0)
    again, _, other = firmware()  # the same rig, its sample taken on time
    again.place_ball((0.02, -0.01), 0.0)
    (on_time,) = [f.message for f in run(again, other, 0.02) if isinstance(f.message, p.Sample)]
    assert (sample.x_counts, sample.y_counts) == (on_time.x_counts, on_time.y_counts)
    assert fw.pulses == (1600, 1400)
    later = [f.message for f in run(fw, host, 0.04) if isinstance(f.message, p.Sample)]
    assert (later[-1].pulse_x_us, later[-1].pulse_y_us, later[-1].command_seq) == (1600, 1400, 1)
