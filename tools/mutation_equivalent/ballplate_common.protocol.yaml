# Live mutants of ballplate_common.protocol that no test should kill, each with its reason.
equivalent:
  ballplate_common.protocol.x__crc_table__mutmut_3: >-
    range(257) only appends a 257th entry that is never read: every caller passes the
    default init 0xFFFF, the loop keeps crc within 16 bits, so the index (crc >> 8) ^ b is at most 255
  ballplate_common.protocol.xǁDeframerǁdiscard_partial__mutmut_1: >-
    _overrun = None instead of False: the flag is only ever read for its truth value
    (_append's `if self._overrun or not data`, feed's `if overrun or not chunk`), and None is falsy
  ballplate_common.protocol.xǁDeframerǁ__init____mutmut_3: >-
    _overrun = None instead of False at construction: the flag is only read for its truth value
    (see discard_partial__mutmut_1), and None is falsy
  ballplate_common.protocol.xǁDeframerǁfeed__mutmut_16: >-
    _overrun = None instead of False after a delimiter: same flag, read only for its truth value
  ballplate_common.protocol.xǁDeframerǁfeed__mutmut_2: >-
    start = None: data.find(b"\x00", None) and data[None:end] mean start 0 for bytes and
    bytearray alike, and start is set to end + 1 before any other use
  ballplate_common.protocol.xǁSequenceTrackerǁupdate__mutmut_11: >-
    SEQ_MODULO / 2 is 32768.0; delta is an int, and int >= 32768.0 is exactly int >= 32768
out_of_reach:
  ballplate_common.protocol.x__crc_table__mutmut_*: >-
    _crc_table runs once at import (_CRC_TABLE = _crc_table()), before mutmut switches a mutant
    on, so no test can select it; applied by hand each (but _3, above) breaks import or fails
    tests/unit/test_protocol.py::test_crc_vectors (and test_frame_vectors), checked in a private copy
