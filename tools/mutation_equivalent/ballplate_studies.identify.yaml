# Live mutants of ballplate_studies.identify that no test should kill, each with its
# reason (tools/mutation.py; docs/testing.md, "Mutation testing"). Of the fit's
# batched simulation and Jacobian (_simulate, _jacobian, _stepped), the noise
# (third_difference_std, _spike_free), the state's lag (applied_lag_samples,
# _in_force), dead_time_samples and held_hidden_rigs only: the rest of the module is
# not yet checked.
equivalent:
  ballplate_studies.identify.x__spike_free__mutmut_1: >-
    a fourth pass of the robust sigma: by the third the kept set has settled (on 15 %
    of the readings spiked, 3, 4 and 6 passes agree within 0.2 % of the noise)
  ballplate_studies.identify.x__spike_free__mutmut_17: >-
    spikes taken beyond 4 robust sigma about -centre, not +centre: the centre is the
    median third difference, the ball's jerk times h^3, which changes sign with every
    step of the excitation and is zero to within the noise over a run, so no third
    difference but a spike's own moves across 4 robust sigma
  ballplate_studies.identify.x__spike_free__mutmut_18: >-
    >= for > against 4 robust sigma: a third difference exactly there, a real number
    against 5.93 times a median, does not come (and where the robust sigma is 0 the
    pass returns before)
  ballplate_studies.identify.x__spike_free__mutmut_28: >-
    astype(None): numpy's default dtype, float64, which astype(float) is
  ballplate_studies.identify.x__spike_free__mutmut_30: >-
    a neighbourhood of 8 for 7: one third difference more left out next to each
    spike, of thousands; the 4 a spike enters (i-3 .. i) are left out either way
  ballplate_studies.identify.x_held_hidden_rigs__mutmut_35: >-
    <= for < at 80 % of the plate: a simulated ball exactly there, a real number, does
    not come
  ballplate_studies.identify.x_applied_lag_samples__mutmut_26: >-
    one row more of NaN in the commands by grid index: a state at index k is compared
    with the command at k - L, L >= 1, never with a row past the last state's
  ballplate_studies.identify.x_applied_lag_samples__mutmut_40: >-
    the first command (grid index 0) left out of the comparison: the share it moves
    by is one sample in the run's, hundreds or more; it decides nothing but a share
    within one sample of one half
  ballplate_studies.identify.x_applied_lag_samples__mutmut_41: >-
    j >= 1 for j >= 0: as applied_lag_samples__mutmut_40
  ballplate_studies.identify.x_applied_lag_samples__mutmut_45: >-
    < for <= at 2 mrad: a state and a command exactly 2 mrad apart do not come (the
    driver reports whole microseconds, at its default servo.pulse_us_per_rad 1.57
    mrad each, of which 2 mrad is no multiple)
  ballplate_studies.identify.x_dead_time_samples__mutmut_2: >-
    the state's lag of axis y for axis x's: fit_rig fits both axes of one series,
    whose lag applied_lag_samples finds over both axes at once, the same on each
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
