# Live mutants of ballplate_common.cdr that no test should kill, each with its reason
# (tools/mutation.py; docs/testing.md, "Mutation testing").
equivalent:
  ballplate_common.cdr.x__pad__mutmut_3: >-
    offset + 4 instead of offset − 4: they differ by 8, and every field aligns to 1, 2, 4 or 8
  "ballplate_common.cdr.xǁ_Layoutǁ__init____mutmut_3": >-
    start offset 4 − 8 instead of 4 + 8: 16 apart, the same padding for every alignment ≤ 8
  "ballplate_common.cdr.xǁ_Layoutǁstring__mutmut_17": >-
    string bytes aligned to 2: they follow their uint32 length, always on a 4-byte boundary
  "ballplate_common.cdr.xǁ_Layoutǁdoubles__mutmut_12": >-
    an empty run aligned to 2: it follows its uint32 count, always on a 4-byte boundary
  "ballplate_common.cdr.xǁ_Readerǁheader__mutmut_8": >-
    take's count dropped: its default is 1, the value passed
  "ballplate_common.cdr.xǁ_Readerǁheader__mutmut_16": >-
    as above, for nanosec
  ballplate_common.cdr.x_read_joint_state__mutmut_8: >-
    names bound at 6 bytes each instead of 5: each name but the last takes ≥ 8 (length,
    NUL, padding to 4), so a buffer that holds the names never meets either bound
