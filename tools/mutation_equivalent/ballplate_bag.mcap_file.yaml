# Live mutants of ballplate_bag.mcap_file that no test should kill, each with its reason
# (tools/mutation.py; docs/testing.md, "Mutation testing").
equivalent:
  ballplate_bag.mcap_file.xǁMcapFileǁadd_message__mutmut_1: >-
    the default sequence is never used: every caller (BagWriter.write, bag_io._rewrite)
    passes the sequence
  ballplate_bag.mcap_file.xǁ_Columnsǁ_seal__mutmut_[3579]: >-
    channels and sequences as int64: the record head casts them to uint16 / uint32, and
    concatenating int64 with the batches' uint16 / uint32 stays int64, values unchanged
  ballplate_bag.mcap_file.xǁ_Columnsǁ_seal__mutmut_23: >-
    fromiter without its count builds the same array (the count only preallocates)
