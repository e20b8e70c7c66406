# Live mutants of ballplate_common.params that no test can select, each with its reason
# (tools/mutation.py; docs/testing.md, "Mutation testing").
out_of_reach:
  ballplate_common.params.x_ranged__mutmut_*: >-
    ranged runs while PlantParams and TouchScreenParams are defined, at import, before
    mutmut switches a mutant on; applied by hand, each of the 4 (default dropped or
    None, metadata dropped or None) fails test_validation_and_params.py
