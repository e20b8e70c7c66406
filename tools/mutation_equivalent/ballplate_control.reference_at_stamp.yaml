# Live mutants of ballplate_control.reference_at_stamp that no test should kill, each
# with its reason (tools/mutation.py; docs/testing.md, "Mutation testing").
equivalent:
  ballplate_control.reference_at_stamp.x__parabola__mutmut_3: >-
    times divided by 1e-9 instead of multiplied: Lagrange's weights are ratios of
    products of equal degree in time, so any one scale of all times gives them alike
  ballplate_control.reference_at_stamp.x__parabola__mutmut_5: >-
    times scaled by 1.000000001 instead of 1e-9: as above
