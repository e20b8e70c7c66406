# Live mutants of ballplate_studies.identify that no test should kill, each with its
# reason (tools/mutation.py; docs/testing.md, "Mutation testing"). Of the fit's
# batched simulation and Jacobian (_simulate, _jacobian, _stepped) only: the rest of
# the module is not yet checked.
equivalent:
  ballplate_studies.identify.x__jacobian__mutmut_50: >-
    zip(strict=None) over the globals and their simulations: both lists are built
    from the same index list, so they never differ in length and strict never acts
  ballplate_studies.identify.x__jacobian__mutmut_53: >-
    strict left out: as above
  ballplate_studies.identify.x__jacobian__mutmut_56: >-
    strict=False: as above
  ballplate_studies.identify.x__jacobian__mutmut_77: >-
    zip(strict=None) over the two groups and their two simulations: equal lengths by
    construction, as above
  ballplate_studies.identify.x__jacobian__mutmut_80: >-
    strict left out: as above
  ballplate_studies.identify.x__jacobian__mutmut_83: >-
    strict=False: as above
  ballplate_studies.identify.x__simulate__mutmut_55: >-
    np.clip(k, None, …): the lowest index read is a segment's start less
    WARMUP_SAMPLES + MAX_WHOLE_DELAY + 1 = 11, and _axis_data starts every segment
    at least WARMUP_SAMPLES + 8 = 13 samples after the first command, so k >= 2 and
    the lower bound never acts
  ballplate_studies.identify.x__simulate__mutmut_56: >-
    np.clip(k, 0, None): the highest index read is a segment's start + length − 2,
    and _axis_data keeps every segment inside the grid (start <= size − length), so
    k <= size − 2 and the upper bound never acts
  ballplate_studies.identify.x__simulate__mutmut_60: >-
    lower bound 1 instead of 0: k >= 2, as above
  ballplate_studies.identify.x__simulate__mutmut_61: >-
    upper bound u.size + 1: k <= size − 2, as above
  ballplate_studies.identify.x__simulate__mutmut_62: >-
    upper bound u.size − 2: k <= size − 2, so clipping there changes no index
