# Live mutants of ballplate_common.hops that cannot change behaviour, each with its reason
# (tools/mutation.py; docs/testing.md, "Mutation testing").
equivalent:
  ballplate_common.hops.x_percentiles_ms__mutmut_3: >-
    np.fromiter with dtype=None instead of float: the delays are Python ints, and
    np.percentile of an integer array gives the same floats
  ballplate_common.hops.xǁAnswerMarksǁentered__mutmut_3: >-
    popitem(last=None) instead of last=False: None is false, so the oldest entry goes
    either way
