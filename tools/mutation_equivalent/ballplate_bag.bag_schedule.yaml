# Live mutants of ballplate_bag.bag_schedule that no test should kill, each with its reason
# (tools/mutation.py; docs/testing.md, "Mutation testing").
equivalent:
  "ballplate_bag.bag_schedule.xǁPassClockǁ__init____mutmut_13": >-
    t0_wall_ns before the first pass is never read: start() sets it, and play calls
    due_ns and bag_time_ns only within a pass
  "ballplate_bag.bag_schedule.xǁPassClockǁ__init____mutmut_14": >-
    as above (1 instead of 0)
