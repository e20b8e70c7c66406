# Live mutants of ballplate_studies.closed_loop that no test should kill, each with
# its reason (tools/mutation.py; docs/testing.md, "Mutation testing").
equivalent:
  ballplate_studies.closed_loop.x_simulate__mutmut_9: >-
    the reference's time_origin None instead of 0.0: without one, the generator takes
    its first sample's time for the origin, and the loop's first sample is at t = 0
  ballplate_studies.closed_loop.x_simulate__mutmut_11: >-
    time_origin left out: its default is None, as above
  ballplate_studies.closed_loop.x_simulate__mutmut_30: >-
    steps = round(duration · 1.000000001e9 / h_ns): the extra 1e-9 of the duration
    moves duration / h by less than a millionth of a step for any run shorter than
    ten thousand hours, so the rounding gives the same count
  ballplate_studies.closed_loop.x_simulate__mutmut_60: >-
    k <= steps: one more advance of the rig after the last sample, whose state
    nothing reads (the series were all taken before it)
  ballplate_studies.closed_loop.x_simulate__mutmut_74: >-
    dtype None: the rows are Python floats (and an empty list gives float64 too), so
    numpy infers float64 either way
  ballplate_studies.closed_loop.x_simulate__mutmut_76: >-
    dtype left out: as above
  ballplate_studies.closed_loop.x_simulate__mutmut_78: >-
    reshape(-2, width): numpy takes any negative size for the one unknown
    dimension, so -2 reshapes as -1 does
