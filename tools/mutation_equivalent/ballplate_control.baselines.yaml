# Live mutants of ballplate_control.baselines that no test should kill, each with its reason.
equivalent:
  ballplate_control.baselines.xǁLQRAxisǁ_apply_pending__mutmut_12: >-
    bumpless_from gets t = None for _t_last, but its only caller, step(), has e not None on this path and sets _t_last = t right after
  ballplate_control.baselines.xǁLQRAxisǁbumpless_from__mutmut_45: >-
    mm = |K(I − LC)|² is 0 only for feedback on e alone with L_0 = 1; that cannot stabilise the double integrator and lqr_design rejects any K with spectral radius of A − BK ≥ 1
  ballplate_control.baselines.xǁLQRAxisǁbumpless_from__mutmut_55: >-
    zip(x0, m) without strict: x0 = _natural(...) and m both have self._n entries
  ballplate_control.baselines.xǁLQRAxisǁbumpless_from__mutmut_58: >-
    zip(x0, m) without strict: x0 = _natural(...) and m both have self._n entries
  ballplate_control.baselines.xǁLQRAxisǁbumpless_from__mutmut_59: >-
    zip(x0, m) with strict=False: x0 = _natural(...) and m both have self._n entries
