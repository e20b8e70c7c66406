# Live mutants of ballplate_driver.leveling that no test should kill, each with its reason
# (tools/mutation.py; docs/testing.md, "Mutation testing").
equivalent:
  ballplate_driver.leveling.xǁLevelFinderǁfeed__mutmut_6: >-
    > vs >= 1e-9 m: the tolerance only absorbs float noise of a constant reference; a
    move of exactly 1e-9 m is no setpoint change either way
