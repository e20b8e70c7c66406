# Live mutants of ballplate_driver.clock_map that no test should kill, each with its reason
# (tools/mutation.py; docs/testing.md, "Mutation testing").
equivalent:
  ballplate_driver.clock_map.xǁDeviceClockǁdevice_ns__mutmut_5: >-
    WRAP_US / 2 for // 2: 2**31 is exact as a float, and an int (a u32 reading minus it)
    compares with it exactly, so the wrap test decides the same for every reading
  ballplate_driver.clock_map.xǁDeviceClockǁrestart__mutmut_8: >-
    "" for None as the last device time: it is read only when slewing, which needs an
    offset in use, so every sample after a restart has set it before it is read
  ballplate_driver.clock_map.xǁDeviceClockǁto_host_ns__mutmut_10: >-
    > for >= when pruning the sliding minimum: an equal older offset is kept behind the
    newer one instead of dropped, so the deque's front, the window's minimum, is the same
