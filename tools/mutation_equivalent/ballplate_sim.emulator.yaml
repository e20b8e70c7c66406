# Live mutants of ballplate_sim.emulator that no test should kill, each with its reason
# (tools/mutation.py; docs/testing.md, "Mutation testing").
equivalent:
  ballplate_sim.emulator.x_main__mutmut_12: >-
    SimulatedRig(None, …) builds the default PlantParams(), the very value main passes and keeps for pulse_us_per_rad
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
  ballplate_sim.emulator.x_main__mutmut_14: &seed >-
    the touch-screen noise seed of the running emulator (0 or none for 1): only its noise stream changes, which no test pins; main's loop runs only as a process (tests/integration/test_serial_path.py::test_make_demo_rig_emulated_tracks_the_circle_like_the_simulated_demo)
  ballplate_sim.emulator.x_main__mutmut_18: *seed
  ballplate_sim.emulator.x_main__mutmut_29: &signals >-
    SIGINT/SIGTERM ending main's loop, which runs only as a process: tests/integration/test_serial_path.py::test_make_demo_rig_emulated_tracks_the_circle_like_the_simulated_demo stops the emulator and wants exit code 0
  ballplate_sim.emulator.x_main__mutmut_30: *signals
  ballplate_sim.emulator.x_main__mutmut_31: *signals
  ballplate_sim.emulator.x_main__mutmut_32: *signals
  ballplate_sim.emulator.x_main__mutmut_37: &setup >-
    main after the rig is built (the firmware on time.monotonic(), the pty, the control socket, the fault rng, the banner) feeds only the loop, which runs as a process: tests/integration/test_serial_path.py::test_injected_faults_are_counted_and_the_loop_recovers, ::test_missing_port_wrong_version_and_bad_parameters_are_clear_errors (--protocol-version 2)
  ballplate_sim.emulator.x_main__mutmut_39: *setup
  ballplate_sim.emulator.x_main__mutmut_44: *setup
  ballplate_sim.emulator.x_main__mutmut_45: *setup
  ballplate_sim.emulator.x_main__mutmut_46: *setup
  ballplate_sim.emulator.x_main__mutmut_47: *setup
  ballplate_sim.emulator.x_main__mutmut_48: *setup
  ballplate_sim.emulator.x_main__mutmut_49: *setup
  ballplate_sim.emulator.x_main__mutmut_50: *setup
  ballplate_sim.emulator.x_main__mutmut_51: *setup
  ballplate_sim.emulator.x_main__mutmut_52: *setup
  ballplate_sim.emulator.x_main__mutmut_53: *setup
  ballplate_sim.emulator.x_main__mutmut_54: *setup
  ballplate_sim.emulator.x_main__mutmut_55: *setup
  ballplate_sim.emulator.x_main__mutmut_56: *setup
  ballplate_sim.emulator.x_main__mutmut_57: *setup
  ballplate_sim.emulator.x_main__mutmut_58: *setup
  ballplate_sim.emulator.x_main__mutmut_59: *setup
  ballplate_sim.emulator.x_main__mutmut_60: *setup
  ballplate_sim.emulator.x_main__mutmut_61: *setup
  ballplate_sim.emulator.x_main__mutmut_62: *setup
  ballplate_sim.emulator.x_main__mutmut_63: *setup
  ballplate_sim.emulator.x_main__mutmut_64: *setup
  ballplate_sim.emulator.x_main__mutmut_65: *setup
  ballplate_sim.emulator.x_main__mutmut_66: *setup
  ballplate_sim.emulator.x_main__mutmut_67: *setup
  ballplate_sim.emulator.x_main__mutmut_68: &requests >-
    main's on_request closure (place, garbage, drop, corrupt, stall, disconnect, status) exists only inside the running loop: tests/integration/test_serial_path.py::test_injected_faults_are_counted_and_the_loop_recovers, ::test_pty_disconnect_and_reconnect_is_recovered_without_a_restart
  ballplate_sim.emulator.x_main__mutmut_69: *requests
  ballplate_sim.emulator.x_main__mutmut_70: *requests
  ballplate_sim.emulator.x_main__mutmut_71: *requests
  ballplate_sim.emulator.x_main__mutmut_72: *requests
  ballplate_sim.emulator.x_main__mutmut_73: *requests
  ballplate_sim.emulator.x_main__mutmut_74: *requests
  ballplate_sim.emulator.x_main__mutmut_75: *requests
  ballplate_sim.emulator.x_main__mutmut_76: *requests
  ballplate_sim.emulator.x_main__mutmut_77: *requests
  ballplate_sim.emulator.x_main__mutmut_78: *requests
  ballplate_sim.emulator.x_main__mutmut_79: *requests
  ballplate_sim.emulator.x_main__mutmut_80: *requests
  ballplate_sim.emulator.x_main__mutmut_81: *requests
  ballplate_sim.emulator.x_main__mutmut_82: *requests
  ballplate_sim.emulator.x_main__mutmut_83: *requests
  ballplate_sim.emulator.x_main__mutmut_84: *requests
  ballplate_sim.emulator.x_main__mutmut_85: *requests
  ballplate_sim.emulator.x_main__mutmut_86: *requests
  ballplate_sim.emulator.x_main__mutmut_87: *requests
  ballplate_sim.emulator.x_main__mutmut_88: *requests
  ballplate_sim.emulator.x_main__mutmut_89: *requests
  ballplate_sim.emulator.x_main__mutmut_90: *requests
  ballplate_sim.emulator.x_main__mutmut_91: *requests
  ballplate_sim.emulator.x_main__mutmut_92: *requests
  ballplate_sim.emulator.x_main__mutmut_93: *requests
  ballplate_sim.emulator.x_main__mutmut_94: *requests
  ballplate_sim.emulator.x_main__mutmut_95: *requests
  ballplate_sim.emulator.x_main__mutmut_96: *requests
  ballplate_sim.emulator.x_main__mutmut_97: *requests
  ballplate_sim.emulator.x_main__mutmut_98: *requests
  ballplate_sim.emulator.x_main__mutmut_99: *requests
  ballplate_sim.emulator.x_main__mutmut_100: *requests
  ballplate_sim.emulator.x_main__mutmut_101: *requests
  ballplate_sim.emulator.x_main__mutmut_102: *requests
  ballplate_sim.emulator.x_main__mutmut_103: *requests
  ballplate_sim.emulator.x_main__mutmut_104: *requests
  ballplate_sim.emulator.x_main__mutmut_105: *requests
  ballplate_sim.emulator.x_main__mutmut_106: *requests
  ballplate_sim.emulator.x_main__mutmut_107: *requests
  ballplate_sim.emulator.x_main__mutmut_108: *requests
  ballplate_sim.emulator.x_main__mutmut_109: *requests
  ballplate_sim.emulator.x_main__mutmut_110: *requests
  ballplate_sim.emulator.x_main__mutmut_111: *requests
  ballplate_sim.emulator.x_main__mutmut_112: *requests
  ballplate_sim.emulator.x_main__mutmut_113: *requests
  ballplate_sim.emulator.x_main__mutmut_114: *requests
  ballplate_sim.emulator.x_main__mutmut_115: *requests
  ballplate_sim.emulator.x_main__mutmut_116: *requests
  ballplate_sim.emulator.x_main__mutmut_117: *requests
  ballplate_sim.emulator.x_main__mutmut_118: *requests
  ballplate_sim.emulator.x_main__mutmut_119: *requests
  ballplate_sim.emulator.x_main__mutmut_120: *requests
  ballplate_sim.emulator.x_main__mutmut_121: *requests
  ballplate_sim.emulator.x_main__mutmut_122: *requests
  ballplate_sim.emulator.x_main__mutmut_123: *requests
  ballplate_sim.emulator.x_main__mutmut_124: *requests
  ballplate_sim.emulator.x_main__mutmut_125: *requests
  ballplate_sim.emulator.x_main__mutmut_126: *requests
  ballplate_sim.emulator.x_main__mutmut_127: *requests
  ballplate_sim.emulator.x_main__mutmut_128: *requests
  ballplate_sim.emulator.x_main__mutmut_129: *requests
  ballplate_sim.emulator.x_main__mutmut_130: *requests
  ballplate_sim.emulator.x_main__mutmut_131: *requests
  ballplate_sim.emulator.x_main__mutmut_132: *requests
  ballplate_sim.emulator.x_main__mutmut_133: *requests
  ballplate_sim.emulator.x_main__mutmut_134: &loop >-
    main's real-time loop (host open → boot, due/write, select on pty and socket, read, reconnect) runs only as a process against a driver: tests/integration/test_serial_path.py::test_pty_disconnect_and_reconnect_is_recovered_without_a_restart, ::test_make_demo_rig_emulated_tracks_the_circle_like_the_simulated_demo
  ballplate_sim.emulator.x_main__mutmut_135: *loop
  ballplate_sim.emulator.x_main__mutmut_136: *loop
  ballplate_sim.emulator.x_main__mutmut_137: *loop
  ballplate_sim.emulator.x_main__mutmut_138: *loop
  ballplate_sim.emulator.x_main__mutmut_139: *loop
  ballplate_sim.emulator.x_main__mutmut_140: *loop
  ballplate_sim.emulator.x_main__mutmut_141: *loop
  ballplate_sim.emulator.x_main__mutmut_142: *loop
  ballplate_sim.emulator.x_main__mutmut_143: *loop
  ballplate_sim.emulator.x_main__mutmut_144: *loop
  ballplate_sim.emulator.x_main__mutmut_145: *loop
  ballplate_sim.emulator.x_main__mutmut_146: *loop
  ballplate_sim.emulator.x_main__mutmut_147: *loop
  ballplate_sim.emulator.x_main__mutmut_148: *loop
  ballplate_sim.emulator.x_main__mutmut_149: *loop
  ballplate_sim.emulator.x_main__mutmut_150: *loop
  ballplate_sim.emulator.x_main__mutmut_151: *loop
  ballplate_sim.emulator.x_main__mutmut_152: *loop
  ballplate_sim.emulator.x_main__mutmut_153: *loop
  ballplate_sim.emulator.x_main__mutmut_154: *loop
  ballplate_sim.emulator.x_main__mutmut_155: *loop
  ballplate_sim.emulator.x_main__mutmut_156: *loop
  ballplate_sim.emulator.x_main__mutmut_157: *loop
  ballplate_sim.emulator.x_main__mutmut_158: *loop
  ballplate_sim.emulator.x_main__mutmut_159: *loop
  ballplate_sim.emulator.x_main__mutmut_160: *loop
  ballplate_sim.emulator.x_main__mutmut_161: *loop
  ballplate_sim.emulator.x_main__mutmut_162: *loop
  ballplate_sim.emulator.x_main__mutmut_163: *loop
  ballplate_sim.emulator.x_main__mutmut_164: *loop
  ballplate_sim.emulator.x_main__mutmut_165: *loop
  ballplate_sim.emulator.x_main__mutmut_166: *loop
  ballplate_sim.emulator.x_main__mutmut_167: *loop
  ballplate_sim.emulator.x_main__mutmut_168: *loop
  ballplate_sim.emulator.x_main__mutmut_169: *loop
  ballplate_sim.emulator.x_main__mutmut_170: *loop
  ballplate_sim.emulator.x_main__mutmut_171: *loop
  ballplate_sim.emulator.x_main__mutmut_172: *loop
  ballplate_sim.emulator.x_main__mutmut_173: *loop
  ballplate_sim.emulator.x_main__mutmut_174: *loop
  ballplate_sim.emulator.x_main__mutmut_175: *loop
  ballplate_sim.emulator.x_main__mutmut_176: *loop
  ballplate_sim.emulator.x_main__mutmut_177: *loop
  ballplate_sim.emulator.x_main__mutmut_178: *loop
  ballplate_sim.emulator.x_main__mutmut_179: *loop
  ballplate_sim.emulator.x_main__mutmut_180: *loop
  ballplate_sim.emulator.x_main__mutmut_181: *loop
  ballplate_sim.emulator.x_main__mutmut_182: *loop
  ballplate_sim.emulator.x_main__mutmut_183: *loop
  ballplate_sim.emulator.x_main__mutmut_184: *loop
  ballplate_sim.emulator.x_main__mutmut_185: *loop
  ballplate_sim.emulator.x_main__mutmut_186: *loop
  ballplate_sim.emulator.x_main__mutmut_187: *loop
  ballplate_sim.emulator.x_main__mutmut_188: *loop
  ballplate_sim.emulator.x_main__mutmut_189: *loop
  ballplate_sim.emulator.x_main__mutmut_190: *loop
  ballplate_sim.emulator.x_main__mutmut_191: *loop
  ballplate_sim.emulator.x_main__mutmut_192: *loop
  ballplate_sim.emulator.x_main__mutmut_193: *loop
  ballplate_sim.emulator.x_main__mutmut_194: *loop
  ballplate_sim.emulator.x_main__mutmut_195: *loop
  ballplate_sim.emulator.x_main__mutmut_196: *loop
  ballplate_sim.emulator.x_main__mutmut_197: *loop
  ballplate_sim.emulator.x_main__mutmut_198: *loop
  ballplate_sim.emulator.x_main__mutmut_199: *loop
  ballplate_sim.emulator.x_main__mutmut_200: *loop
  ballplate_sim.emulator.x_main__mutmut_201: *loop
  ballplate_sim.emulator.x_main__mutmut_202: *loop
  ballplate_sim.emulator.x_main__mutmut_203: *loop
  ballplate_sim.emulator.x_main__mutmut_204: *loop
  ballplate_sim.emulator.x_main__mutmut_205: *loop
  ballplate_sim.emulator.x_main__mutmut_206: *loop
  ballplate_sim.emulator.x_main__mutmut_207: *loop
  ballplate_sim.emulator.x_main__mutmut_208: *loop
  ballplate_sim.emulator.x_main__mutmut_209: *loop
  ballplate_sim.emulator.x_main__mutmut_210: *loop
  ballplate_sim.emulator.x_main__mutmut_211: *loop
  ballplate_sim.emulator.x_main__mutmut_212: *loop
  ballplate_sim.emulator.x_main__mutmut_213: *loop
  ballplate_sim.emulator.x_main__mutmut_214: *loop
  ballplate_sim.emulator.x_main__mutmut_215: *loop
  ballplate_sim.emulator.x_main__mutmut_216: *loop
  ballplate_sim.emulator.x_main__mutmut_217: *loop
  ballplate_sim.emulator.x_main__mutmut_218: *loop
  ballplate_sim.emulator.x_main__mutmut_219: *loop
  ballplate_sim.emulator.x_main__mutmut_220: *loop
  ballplate_sim.emulator.x_main__mutmut_221: *loop
  ballplate_sim.emulator.x_main__mutmut_222: *loop
  ballplate_sim.emulator.x_main__mutmut_223: *loop
  ballplate_sim.emulator.x_main__mutmut_224: *loop
  ballplate_sim.emulator.x_main__mutmut_225: *loop
  ballplate_sim.emulator.x_main__mutmut_226: *loop
  ballplate_sim.emulator.x_main__mutmut_227: *loop
  ballplate_sim.emulator.x_main__mutmut_228: *loop
  ballplate_sim.emulator.x_main__mutmut_229: &cleanup >-
    main's finally (closing the socket and pty, removing the link) after its loop, which runs only as a process: tests/integration/test_serial_path.py::test_make_demo_rig_emulated_tracks_the_circle_like_the_simulated_demo
  ballplate_sim.emulator.x_main__mutmut_230: *cleanup
  ballplate_sim.emulator.x_main__mutmut_231: *cleanup
  ballplate_sim.emulator.x_main__mutmut_232: *cleanup
