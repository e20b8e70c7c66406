# Live mutants of ballplate_sim.lockstep that no test should kill, each with its reason
# (tools/mutation.py; docs/testing.md, "Mutation testing").
equivalent:
  ballplate_sim.lockstep.xǁPacerǁwait_s__mutmut_14: >-
    >= for > at exactly the lag: the two differ only when a float wall clock lands on
    the due time plus max_lag_s to the bit, and then either answer (wait 0) is right
  ballplate_sim.lockstep.xǁPlantStepperǁ__init____mutmut_21: >-
    awaiting None for False: it is only ever tested for truth, and None is false
  ballplate_sim.lockstep.xǁPlantStepperǁcommand__mutmut_10: >-
    as above, after a command answers its step
  ballplate_sim.lockstep.xǁPlantStepperǁ__init____mutmut_27: >-
    _step_began_s None at creation: it is read only while a command is awaited, and
    _begin_step sets it before awaiting becomes true
out_of_reach:
  ballplate_sim.lockstep.xǁPlantStepperǁ__init____mutmut_3: >-
    delay_window's default (10 000 → 10 001): the node always passes nc.LATENCY_WINDOW;
    the default only shows after 10 000 realtime answers of a caller that omits it
