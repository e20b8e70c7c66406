# Live mutants of ballplate_studies that no test should kill, each with its reason
# (tools/mutation.py; docs/testing.md, "Mutation testing").
equivalent:
  ballplate_studies.metrics.x_command_jitter_mrad__mutmut_10: >-
    dtype=None: commands are floats already, and integer commands give the same RMS
  ballplate_studies.metrics.x_command_jitter_mrad__mutmut_12: >-
    dtype dropped: as above
  ballplate_studies.metrics.x_compute__mutmut_33: >-
    > for >= against limit·(1 − 1e−9): differs only for a command exactly 0.35 nrad
    inside the limit; a clipped command sits on the limit, above the threshold either way
  ballplate_studies.metrics.x_lost_contact__mutmut_17: >-
    >= for > at half a period: differs only for a stamp exactly h/2 off the sample grid;
    the stamps are on it (one per h)
  ballplate_studies.metrics.x_lost_contact__mutmut_2: >-
    one measurement taken as none: for a stamp on the sample grid the general formula
    gives (duration/h + 1 − n)·h, which for n = 1 is the whole duration too
