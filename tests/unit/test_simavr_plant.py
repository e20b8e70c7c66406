"""The plant side of the simavr rig, fed the C harness's messages (no harness, no pty).

The messages are built here byte for byte as firmware/sim/simavr_rig.c writes them
(``msg_head``: a type byte and the AVR time in ns as a little-endian u64, then the
message's fields, packed), so these tests hold the Python side to the C side's
contract. AVR times stay within a few seconds: the plant integrates every
nanosecond of them.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest

from ballplate_common import protocol as p
from ballplate_sim.plant import PlantParams
from ballplate_sim.rig import SimulatedRig
from ballplate_sim.simavr_rig import LATE_COMMAND_S, FirmwarePlant, _parse, _s
from ballplate_sim.touchscreen import TouchScreenParams

PULSE_US_PER_RAD = PlantParams().pulse_us_per_rad
BYTE_TIME_S = 10 / 115200  # start, 8 data, stop bits at the firmware's baud rate
BYTE_GAP_NS = 100_000      # between two UART bytes in these tests
MS_NS = 1_000_000


# ------------------------------------------------- the harness's messages (simavr_rig.c)


def head(kind: bytes, t_ns: int) -> bytes:
    return struct.pack("<cQ", kind, t_ns)


def pulse(t_ns: int, axis: int, width_us: float) -> bytes:
    """'P' t:u64 axis:u8 width_ns:u32."""
    return head(b"P", t_ns) + struct.pack("<BI", axis, round(width_us * 1000))


def screen_request(t_ns: int) -> bytes:
    return head(b"S", t_ns)


def boot(t_ns: int) -> bytes:
    return head(b"B", t_ns)


def host_wait(t_ns: int, wait_us: int, gone: bool) -> bytes:
    """'W' t:u64 wait_us:u32 gone:u8."""
    return head(b"W", t_ns) + struct.pack("<IB", wait_us, int(gone))


def uart_bytes(kind: bytes, first_ns: int, data: bytes) -> bytes:
    """'T' (AVR sent) or 'R' (AVR received) t:u64 byte:u8, one per byte of ``data``."""
    return b"".join(head(kind, first_ns + k * BYTE_GAP_NS) + bytes((b,))
                    for k, b in enumerate(data))


def last_byte_ns(first_ns: int, data: bytes) -> int:
    return first_ns + (len(data) - 1) * BYTE_GAP_NS


def counts_replies(reply: bytes) -> list[tuple[int, int, int]]:
    """The 'V' x:u16 y:u16 z:u16 replies, as parse_plant in simavr_rig.c reads them."""
    assert len(reply) % 7 == 0, reply
    out = []
    for k in range(0, len(reply), 7):
        kind, *counts = struct.unpack_from("<cHHH", reply, k)
        assert kind == b"V"
        out.append(tuple(counts))
    return out


# ------------------------------------------------------------------ protocol frames


def sample_frame(t_us: int, seq: int = 1, pulses_us: tuple[int, int] = (1500, 1500)) -> bytes:
    return p.encode(p.Sample(t_us=t_us, x_counts=512, y_counts=480, z1_counts=100,
                             z2_counts=200, pulse_x_us=pulses_us[0],
                             pulse_y_us=pulses_us[1], command_seq=0), seq)


def command_frame(seq: int = 1, pulses_us: tuple[int, int] = (1550, 1450)) -> bytes:
    return p.encode(p.ServoCommand(*pulses_us), seq)


def config_frame(level_pulses_us: tuple[int, int]) -> bytes:
    return p.encode(p.Config(sample_period_us=20_000, oversampling=4, reserved=0,
                             watchdog_timeout_ms=200, pulse_min_x_us=1000,
                             pulse_min_y_us=1000, pulse_max_x_us=2000, pulse_max_y_us=2000,
                             level_pulse_x_us=level_pulses_us[0],
                             level_pulse_y_us=level_pulses_us[1], slew_us_per_s=2000), 1)


def rig(position=(0.0, 0.0), seed: int = 1) -> SimulatedRig:
    r = SimulatedRig(PlantParams(), TouchScreenParams(), seed=seed)
    r.reset(position)
    return r


def firmware_plant(position=(0.0, 0.0), seed: int = 1) -> FirmwarePlant:
    return FirmwarePlant(rig(position, seed), PULSE_US_PER_RAD)


def send_sample(plant: FirmwarePlant, boot_ns: int, t_us: int, seq: int = 1,
                pulses_us: tuple[int, int] = (1500, 1500)) -> int:
    """The firmware sends the sample read at device time ``t_us``; returns its end (ns)."""
    frame = sample_frame(t_us, seq, pulses_us)
    first_ns = boot_ns + t_us * 1000 + 100_000
    assert plant.feed(uart_bytes(b"T", first_ns, frame)) == b""
    return last_byte_ns(first_ns, frame)


def receive(plant: FirmwarePlant, frame: bytes, last_ns: int) -> None:
    """The host's ``frame`` reaches the UART, its delimiter at ``last_ns``."""
    first_ns = last_ns - (len(frame) - 1) * BYTE_GAP_NS
    assert plant.feed(uart_bytes(b"R", first_ns, frame)) == b""


# ------------------------------------------------------------------ screen requests


def test_a_screen_request_answers_the_screen_model_for_the_ball_where_it_is():
    plant = firmware_plant((0.03, -0.02), seed=7)
    reference = rig((0.03, -0.02), seed=7)
    [counts] = counts_replies(plant.feed(screen_request(0)))
    assert counts == reference.measure_now().counts
    centre = rig((0.0, 0.0), seed=7).measure_now().counts
    assert abs(counts[0] - centre[0]) > 50 and abs(counts[1] - centre[1]) > 50

    # Tilted for 0.3 s of AVR time: the reading follows the ball.
    angles = (100 / PULSE_US_PER_RAD, -50 / PULSE_US_PER_RAD)
    plant.feed(pulse(0, 0, 1600) + pulse(0, 1, 1450))
    [moved] = counts_replies(plant.feed(screen_request(300 * MS_NS)))
    reference.hold(angles, 0.3)
    assert moved == reference.measure_now().counts
    assert moved != counts


def test_the_pressure_reading_follows_the_lighter_load_of_a_tilted_plate():
    plant = firmware_plant()
    reference = rig()
    level = rig().measure_now().counts
    full_tilt_rad = 500 / PULSE_US_PER_RAD
    plant.feed(pulse(0, 0, 2000) + pulse(0, 1, 2000))
    [counts] = counts_replies(plant.feed(screen_request(150 * MS_NS)))
    reference.hold((full_tilt_rad, full_tilt_rad), 0.15)
    assert counts == reference.measure_now().counts
    assert counts[2] < level[2] - 3


def test_a_ball_off_the_plate_reads_no_touch():
    plant = firmware_plant((0.2, 0.0))  # past the 0.152 m half width
    reference = rig((0.2, 0.0))
    [counts] = counts_replies(plant.feed(screen_request(0)))
    assert counts == reference.measure_now().counts
    assert not plant.rig.screen.in_contact(counts[2])
    [on_plate] = counts_replies(firmware_plant().feed(screen_request(0)))
    assert plant.rig.screen.in_contact(on_plate[2])


def test_several_requests_in_one_chunk_get_one_reply_each_in_order():
    plant = firmware_plant((0.02, 0.01), seed=3)
    reference = rig((0.02, 0.01), seed=3)
    replies = counts_replies(plant.feed(screen_request(0) * 3))
    assert replies == [reference.measure_now().counts for _ in range(3)]


def test_a_message_split_across_two_feeds_is_handled_once_complete():
    plant = firmware_plant((0.02, 0.01), seed=3)
    reference = rig((0.02, 0.01), seed=3)
    request = screen_request(5 * MS_NS)
    assert plant.feed(request[:4]) == b""
    assert plant.feed(request[4:]) != b""

    width = pulse(5 * MS_NS, 0, 1700)
    assert plant.feed(width[:-1]) == b""  # all but its last byte
    assert plant.pulses_us[0] == pytest.approx(1500)
    replies = counts_replies(plant.feed(width[-1:] + screen_request(6 * MS_NS)))
    assert plant.pulses_us[0] == pytest.approx(1700)
    assert len(replies) == 1
    reference.hold((0.0, 0.0), 0.005)
    reference.measure_now()
    reference.hold((200 / PULSE_US_PER_RAD, 0.0), 0.001)
    assert replies[0] == reference.measure_now().counts


def test_an_unknown_message_kind_raises_naming_it():
    plant = firmware_plant()
    with pytest.raises(RuntimeError, match=r"unknown message b'X'"):
        plant.feed(screen_request(0) + b"X" + bytes(8))
    # The plant's own reply kind is no message to the plant either.
    with pytest.raises(RuntimeError, match=r"b'V'"):
        firmware_plant().feed(struct.pack("<cHHH", b"V", 1, 2, 3))


# ------------------------------------------------------------------ servo pulses


def test_pulse_widths_set_each_servo_angle():
    plant = firmware_plant()
    plant.feed(pulse(0, 0, 1700))
    assert plant.angles_rad() == pytest.approx((200 / PULSE_US_PER_RAD, 0.0))
    plant.feed(pulse(0, 1, 1400))
    assert plant.pulses_us == pytest.approx([1700, 1400])
    assert plant.angles_rad() == pytest.approx((200 / PULSE_US_PER_RAD, -100 / PULSE_US_PER_RAD))


def test_a_tilted_plate_moves_the_ball_with_the_width_each_servo_had():
    plant = firmware_plant()
    reference = rig()
    first = (100 / PULSE_US_PER_RAD, -50 / PULSE_US_PER_RAD)
    second = (-100 / PULSE_US_PER_RAD, 0.0)
    plant.feed(pulse(0, 0, 1600) + pulse(0, 1, 1450))
    plant.feed(pulse(200 * MS_NS, 0, 1400) + pulse(200 * MS_NS, 1, 1500))
    plant.feed(screen_request(400 * MS_NS))
    reference.hold(first, 0.2)
    x_mid, y_mid = reference.plant.ball_position[0]
    reference.hold(second, 0.2)
    assert plant.rig.time_s == pytest.approx(0.4)
    np.testing.assert_allclose(plant.rig.plant.ball_position, reference.plant.ball_position,
                               rtol=0, atol=1e-12)
    # A positive servo angle tilts the ball towards −x / −y (plant.py).
    assert x_mid < -1e-3 and y_mid > 5e-4


def test_a_level_plate_leaves_a_centred_ball_where_it_is():
    plant = firmware_plant()
    plant.feed(pulse(0, 0, 1500) + pulse(0, 1, 1500) + screen_request(500 * MS_NS))
    assert plant.rig.time_s == pytest.approx(0.5)
    np.testing.assert_allclose(plant.rig.plant.ball_position[0], (0.0, 0.0), atol=1e-9)


def test_a_ball_held_until_driven_stays_through_level_pulses_and_goes_at_the_first_move():
    start = (0.05, 0.03)
    plant = firmware_plant(start)
    plant.held, plant.hold_until_driven = start, True
    t_ns = 0
    for width_us in (1500, 1501, 1499):  # within 1 µs of level: the servos do not move
        t_ns += 100 * MS_NS
        plant.feed(pulse(t_ns, 0, width_us) + pulse(t_ns, 1, width_us))
    plant.feed(screen_request(t_ns + 100 * MS_NS))
    assert plant.rig.plant.ball_position[0].tolist() == list(start)

    t_ns += 200 * MS_NS
    plant.feed(pulse(t_ns, 1, 1501.5) + screen_request(t_ns + 300 * MS_NS))
    assert plant.held is None
    x, y = plant.rig.plant.ball_position[0]
    assert abs(x - start[0]) > 1e-4 and abs(y - start[1]) > 1e-4


def test_a_ball_placed_and_held_is_not_let_go_by_pulses():
    start = (0.04, -0.02)
    plant = firmware_plant(start)
    plant.held = start  # `place` with hold: kept there, whatever the servos do
    plant.feed(pulse(0, 0, 1700) + pulse(0, 1, 1300) + screen_request(300 * MS_NS))
    assert plant.rig.plant.ball_position[0].tolist() == list(start)
    assert plant.rig.plant.servo_angle[0] == pytest.approx(plant.angles_rad(), abs=0.01)


# ------------------------------------------------------------------ the AVR's UART output


def test_a_sample_frame_sent_is_counted_with_its_device_time_and_uart_time():
    plant = firmware_plant()
    plant.feed(uart_bytes(b"T", 0, b"\x00"))  # a lone delimiter: no frame
    frame = sample_frame(20_000)
    plant.feed(uart_bytes(b"T", MS_NS, frame))
    assert plant.samples == 1
    assert plant.sample_t_us == [20_000]
    uart_s = (len(frame) - 1) * BYTE_GAP_NS * 1e-9 + BYTE_TIME_S
    assert plant.frame_s == {"Sample": [pytest.approx(uart_s)]}

    # The next frame's time starts at its own first byte.
    plant.feed(uart_bytes(b"T", 21 * MS_NS, sample_frame(40_000, seq=2)))
    assert plant.samples == 2 and plant.sample_t_us == [20_000, 40_000]
    assert plant.frame_s["Sample"] == [pytest.approx(uart_s)] * 2
    assert plant.timing()["frame_ms"] == {
        "Sample": {"n": 2, "mean": pytest.approx(1e3 * uart_s), "max": pytest.approx(1e3 * uart_s)}}


def test_a_status_frame_sent_becomes_the_status():
    plant = firmware_plant()
    status = p.Status(firmware_major=1, firmware_minor=2,
                      flags=p.FLAG_BOOT | p.FLAG_WATCHDOG, reserved=0, uptime_ms=12,
                      sample_period_us=20_000, config_seq=0, crc_errors=1, framing_errors=2,
                      unknown_frames=3, rejected_frames=4, watchdog_trips=5, commands=6,
                      tx_dropped=7)
    frame = p.encode(status, 0)
    plant.feed(uart_bytes(b"T", 0, frame))
    assert plant.status == status
    assert plant.samples == 0 and list(plant.frame_s) == ["Status"]
    assert plant.frame_s["Status"][0] == pytest.approx(
        (len(frame) - 1) * BYTE_GAP_NS * 1e-9 + BYTE_TIME_S)


# ------------------------------------------------------------------ the AVR's UART input


def test_a_servo_command_received_records_its_lag_after_the_sample_y_read():
    plant = firmware_plant()
    boot_ns = 2 * MS_NS
    plant.feed(boot(boot_ns))
    receive(plant, command_frame(), 10 * MS_NS)  # no sample yet: no lag to measure
    assert plant.last_command_ns == 10 * MS_NS and plant.command_lag_s == []

    send_sample(plant, boot_ns, 20_000)
    y_read_ns = boot_ns + 20_000 * 1000
    receive(plant, command_frame(seq=2), y_read_ns + 6 * MS_NS)
    assert plant.command_lag_s == [pytest.approx(0.006)]
    assert plant.last_command_ns == y_read_ns + 6 * MS_NS


def test_a_reset_forgets_a_host_frame_cut_short_as_the_harness_does():
    """The harness empties its UART input on reset: half a command before the boot
    and a whole one after it is one command received, the whole one."""
    plant = firmware_plant()
    half = command_frame()[:4]
    plant.feed(uart_bytes(b"R", 1 * MS_NS, half))
    plant.feed(boot(2 * MS_NS))
    receive(plant, command_frame(seq=2), 10 * MS_NS)
    assert plant.last_command_ns == 10 * MS_NS
    assert plant.rx_deframer.stats.framing == 0


def test_a_config_sets_the_level_pulses_the_watchdog_is_seen_reaching():
    plant = firmware_plant()
    send_sample(plant, 0, 10_000, pulses_us=(1500, 1500))  # before any command
    receive(plant, config_frame((1520, 1480)), 15 * MS_NS)
    assert plant.level_pulses_us == (1520, 1480)
    send_sample(plant, 0, 16_000, pulses_us=(1520, 1480))  # still before any command
    assert plant.levelled_ns is None
    receive(plant, command_frame(), 18 * MS_NS)
    send_sample(plant, 0, 20_000, seq=2, pulses_us=(1500, 1500))
    assert plant.levelled_ns is None
    levelled_ns = send_sample(plant, 0, 40_000, seq=3, pulses_us=(1520, 1480))
    assert plant.levelled_ns == levelled_ns
    send_sample(plant, 0, 60_000, seq=4, pulses_us=(1520, 1480))
    assert plant.levelled_ns == levelled_ns  # the first such sample
    receive(plant, command_frame(seq=2), 65 * MS_NS)
    assert plant.levelled_ns is None  # a new command: the host drives again


def test_a_boot_counts_and_forgets_the_lag_device_times_and_half_frame():
    plant = firmware_plant()
    send_sample(plant, 0, 20_000)
    receive(plant, command_frame(), 25 * MS_NS)
    assert plant.command_lag_s == [pytest.approx(0.005)]
    half = sample_frame(40_000, seq=2)[:10]
    plant.feed(uart_bytes(b"T", 41 * MS_NS, half))

    boot_ns = 50 * MS_NS
    plant.feed(boot(boot_ns))
    assert plant.boots == 1
    assert plant.command_lag_s == [] and plant.sample_t_us == []
    frame = sample_frame(20_000, seq=0)
    plant.feed(uart_bytes(b"T", boot_ns + 20 * MS_NS, frame))
    assert plant.samples == 2 and plant.sample_t_us == [20_000]
    assert plant.frame_s["Sample"][-1] == pytest.approx(
        (len(frame) - 1) * BYTE_GAP_NS * 1e-9 + BYTE_TIME_S)
    # The lag is measured from the new boot's clock.
    receive(plant, command_frame(seq=2), boot_ns + 20 * MS_NS + 7 * MS_NS)
    assert plant.command_lag_s == [pytest.approx(0.007)]
    plant.feed(boot(80 * MS_NS))
    assert plant.boots == 2
    # The summary counts every sample; timing() those since the last boot.
    assert plant.timing()["samples"] == 0
    assert "in 2 samples" in plant.waits_summary()


def test_waits_for_a_stalled_host_and_its_silences_are_counted():
    plant = firmware_plant()
    plant.feed(host_wait(0, 150_000, gone=False) + host_wait(MS_NS, 250_000, gone=False)
               + host_wait(2 * MS_NS, 2_000_000, gone=True))
    assert plant.host_waits_s == pytest.approx([0.15, 0.25])
    assert plant.host_silences == 1
    assert plant.timing()["host_waits"] == {
        "n": 2, "total_s": pytest.approx(0.4), "max_ms": pytest.approx(250), "silences": 1}


# ------------------------------------------------------------------ timing


def test_timing_of_a_fresh_plant_reports_nothing_measured():
    plant = firmware_plant()
    assert plant.timing() == {
        "samples": 0, "frame_ms": {}, "late_commands": {"n": 0, "of": 0},
        "host_waits": {"n": 0, "total_s": 0.0, "max_ms": 0.0, "silences": 0}}
    assert "0 times, 0.00 s in all (longest 0 ms), in 0 samples" in plant.waits_summary()


def test_sample_period_statistics_from_the_device_timestamps():
    plant = firmware_plant()
    for seq, t_us in enumerate((20_000, 40_000, 60_010, 79_990), start=1):
        send_sample(plant, 0, t_us, seq)
    timing = plant.timing()
    periods = [20_000, 20_010, 19_980]
    assert timing["samples"] == 4
    assert timing["period_us"] == {
        "mean": pytest.approx(np.mean(periods)), "std": pytest.approx(np.std(periods)),
        "min": 19_980, "max": 20_010}


def test_sample_periods_run_on_across_the_wrap_of_the_device_clock():
    plant = firmware_plant()
    wrap_us = 2**32
    # The device's µs clock wraps after ~71.6 min; the frames carry its timestamps
    # while the AVR times stay short (the plant would integrate all of them).
    for seq, t_us in enumerate((wrap_us - 30_000, wrap_us - 10_000, 10_000, 30_000)):
        frame = sample_frame(t_us, seq)
        plant.feed(uart_bytes(b"T", (seq + 1) * 20 * MS_NS, frame))
    timing = plant.timing()
    assert timing["samples"] == 4
    assert timing["period_us"] == {"mean": pytest.approx(20_000), "std": pytest.approx(0),
                                   "min": pytest.approx(20_000), "max": pytest.approx(20_000)}


def test_command_lag_percentiles_late_commands_and_the_summary():
    plant = firmware_plant()
    lags_ms = (4.0, 5.0, 6.0, 16.7, 16.9)  # 16.9 ms is past LATE_COMMAND_S
    assert 16.7e-3 < LATE_COMMAND_S < 16.9e-3
    for seq, lag_ms in enumerate(lags_ms, start=1):
        t_us = 20_000 * seq
        send_sample(plant, 0, t_us, seq)
        receive(plant, command_frame(seq), t_us * 1000 + round(lag_ms * MS_NS))
    plant.feed(host_wait(200 * MS_NS, 120_000, gone=False)
               + host_wait(201 * MS_NS, 380_000, gone=False)
               + host_wait(202 * MS_NS, 2_000_000, gone=True))
    timing = plant.timing()
    assert timing["command_lag_ms"] == {
        "p50": pytest.approx(6.0), "p90": pytest.approx(16.82), "max": pytest.approx(16.9)}
    assert timing["late_commands"] == {"n": 1, "of": 5}
    summary = plant.waits_summary()
    for part in ("waited for a stalled host 2 times", "0.50 s in all", "(longest 380 ms)",
                 "in 5 samples", "fell silent 1 times",
                 "1 of 5 commands came too late for their servo frame"):
        assert part in summary, summary


# ------------------------------------------------------------------ command line


def test_seconds_of_an_optional_avr_time():
    assert _s(None) is None
    assert _s(1_500_000_000) == pytest.approx(1.5)
    assert _s(0) == 0.0


def test_command_line_defaults_and_options():
    args = _parse(["--link", "/tmp/tty"])
    assert (args.link, args.control, args.seed) == ("/tmp/tty", None, 1)
    assert tuple(args.initial_position) == (0.0, 0.0) and args.hold_until_driven is True
    assert args.firmware.name == "firmware.elf" and args.harness.name == "simavr_rig"
    args = _parse(["--link", "l", "--control", "c", "--seed", "5", "--initial-position",
                   "0.01", "-0.02", "--no-hold-until-driven", "--harness", "h"])
    assert (args.control, args.seed, args.hold_until_driven) == ("c", 5, False)
    assert args.initial_position == [0.01, -0.02] and args.harness == Path("h")
    with pytest.raises(SystemExit):
        _parse([])
