# Live mutants of ballplate_common.realtime that no test should kill, each with its reason
# (tools/mutation.py; docs/testing.md, "Mutation testing").
out_of_reach:
  ballplate_common.realtime.x_use_fifo__mutmut_6: >-
    "and" for "or" in the guard for a system without SCHED_FIFO or /proc: on Linux,
    where the tests run, both exist and neither form takes the branch
  ballplate_common.realtime.x_use_fifo__mutmut_14: >-
    the thread count that branch returns: it runs only where SCHED_FIFO does not exist
