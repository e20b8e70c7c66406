# Live mutants of ballplate_sim.emulator that no test should kill, each with its reason
# (tools/mutation.py; docs/testing.md, "Mutation testing").
equivalent:
  ballplate_sim.emulator.xǁFirmwareǁ__init____mutmut_2: >-
    now_s's default: every caller passes now_s (main: time.monotonic(); the tests: 0.0)
  ballplate_sim.emulator.xǁFirmwareǁ__init____mutmut_10: >-
    pulses None before boot(): boot runs at once at the same now_s, so _advance_to integrates nothing (the only reader of the pulses there) and boot sets them level
  ballplate_sim.emulator.xǁFirmwareǁ_advance_to__mutmut_15: >-
    a held ball reset with velocity (1, 0): every later advance puts it back at rest where the hand holds it before any reading, and letting go resets the velocity to 0; only position, contact and the tilt reach the screen or the control socket
  ballplate_sim.emulator.xǁFirmwareǁ_advance_to__mutmut_16: >-
    velocity (0, 1) for a held ball: as _advance_to__mutmut_15
  ballplate_sim.emulator.xǁFirmwareǁ_frame__mutmut_27: >-
    a corrupted frame numbered with the version's value: decode checks the CRC first and drops it, so no receiver reads its seq
  ballplate_sim.emulator.xǁFirmwareǁ_frame__mutmut_28: >-
    a corrupted frame in the default version: decode checks the CRC before the version and drops it
  ballplate_sim.emulator.xǁFirmwareǁ_frame__mutmut_31: >-
    the corruption XORed into the type byte instead of the CRC's: the CRC no longer matches either, and CRC-16 catches every single-byte change, so the receiver counts the same CRC error
  ballplate_sim.emulator.xǁFirmwareǁ_frame__mutmut_32: >-
    the corruption XORed into the CRC's other byte: still a wrong CRC, counted and dropped the same
  ballplate_sim.emulator.xǁFirmwareǁ_frame__mutmut_33: >-
    0xA6 for 0xA5 as the XOR: any non-zero XOR of a CRC byte makes it wrong; same CRC error
  ballplate_sim.emulator.xǁFirmwareǁ_sample__mutmut_11: >-
    z1 = z // 3 for z // 2: z2 is derived from z1 so that 1023 − (z2 − z1) = z either way, and every reader (driver_node, calibrate) uses only that pressure_counts difference; both pairs stay in 0..1023
  ballplate_sim.emulator.xǁFirmwareǁboot__mutmut_6: >-
    configured None for False at boot: it is only tested for truth (the CONFIGURED flag) and set True by an accepted config
  ballplate_sim.emulator.xǁFirmwareǁboot__mutmut_15: >-
    last_command_s "" for None at boot: it is read only while the watchdog is off, which only a servo command does, after setting it to that command's time
  ballplate_sim.emulator.xǁPtyǁ__init____mutmut_1: >-
    Pty.link is never read: main keeps and removes the link through args.link
  ballplate_sim.emulator.xǁPtyǁhost_has_it_open__mutmut_5: >-
    register() with the default mask (POLLIN|POLLPRI|POLLOUT) for POLLIN: POLLHUP is reported whatever the mask, and only POLLHUP is looked at
  ballplate_sim.emulator.xǁPtyǁhost_has_it_open__mutmut_10: >-
    poll(1) for poll(0): the same answer, at most 1 ms later when nothing is pending (timing only; frames keep their device stamps)
  ballplate_sim.emulator.xǁControlǁ__init____mutmut_7: >-
    socket.socket(SOCK_STREAM): the family argument is then SOCK_STREAM, which is 1 = AF_UNIX on Linux, and the type defaults to SOCK_STREAM: the same socket
  ballplate_sim.emulator.xǁControlǁ__init____mutmut_8: >-
    socket.socket(AF_UNIX) without a type: the type defaults to SOCK_STREAM
  ballplate_sim.emulator.xǁControlǁ__init____mutmut_11: >-
    listen(5) for listen(4): the clients (tests, the calibration tool) connect with blocking sockets one or two at a time; a longer backlog only admits a sixth pending connect sooner
  ballplate_sim.emulator.xǁControlǁhandle__mutmut_9: >-
    recv(4097) for recv(4096): lines are reassembled across reads, so the chunk size changes nothing but how many reads a long request takes
  ballplate_sim.emulator.xǁControlǁhandle__mutmut_10: >-
    None for b"" after a failed recv: only tested with `not data`, where both mean the client is gone
out_of_reach:
  ballplate_sim.emulator.xǁFirmwareǁ_status__mutmut_49: >-
    uptime_ms wrapped at 2^33 for 2^32: differs (a frame that does not fit u32) only after 49.7 days of device time, which neither the unit tests (the plant integrates at ~20 simulated s per s, the status is once a second) nor the integration tests reach
  ballplate_sim.emulator.xǁFirmwareǁ_status__mutmut_50: >-
    uptime_ms wrapped at 2^33: as _status__mutmut_49
