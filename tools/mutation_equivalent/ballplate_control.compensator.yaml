# Live mutants of ballplate_control.compensator that no test should kill, each with its reason.
equivalent:
  ballplate_control.compensator.xǁAxisCompensatorǁlaw__mutmut_8: >-
    zip(co.k, self._xi) without strict: ξ always has co.n entries (initialize, reset and _apply_pending size it from the set in force), like K
  ballplate_control.compensator.xǁAxisCompensatorǁlaw__mutmut_11: >-
    zip(co.k, self._xi) without strict: ξ always has co.n entries (initialize, reset and _apply_pending size it from the set in force), like K
  ballplate_control.compensator.xǁAxisCompensatorǁlaw__mutmut_12: >-
    zip(co.k, self._xi) with strict=False: ξ always has co.n entries, like K, so the lengths never differ
  ballplate_control.compensator.xǁAxisCompensatorǁestimates__mutmut_15: >-
    zip(c, xi) without strict: c has ρ−1 entries (validated) and ξ has co.n = ρ−1 of the same set
  ballplate_control.compensator.xǁAxisCompensatorǁestimates__mutmut_18: >-
    zip(c, xi) without strict: c has ρ−1 entries (validated) and ξ has co.n = ρ−1 of the same set
  ballplate_control.compensator.xǁAxisCompensatorǁestimates__mutmut_19: >-
    zip(c, xi) with strict=False: c has ρ−1 entries (validated) and ξ has co.n = ρ−1 of the same set
  ballplate_control.compensator.xǁAxisCompensatorǁbumpless_from__mutmut_54: >-
    zip(self._xi, co.k) without strict: initialize(e) just sized ξ to co.n, the length of K
  ballplate_control.compensator.xǁAxisCompensatorǁbumpless_from__mutmut_57: >-
    zip(self._xi, co.k) without strict: initialize(e) just sized ξ to co.n, the length of K
  ballplate_control.compensator.xǁAxisCompensatorǁbumpless_from__mutmut_58: >-
    zip(self._xi, co.k) with strict=False: initialize(e) just sized ξ to co.n, the length of K
  ballplate_control.compensator.xǁAxisCompensatorǁ_apply_pending__mutmut_38: >-
    bumpless_from gets t = None for _t_last, but its only caller, step(), has e not None on this path and sets _t_last = t right after
  ballplate_control.compensator.x__format_poly__mutmut_23: >-
    the "0" fallback is dead: coef is a formatted number, emptied only when mono is non-empty, so (coef or mono) is always true
  ballplate_control.compensator.x__format_root__mutmut_2: >-
    < instead of <= only differs when |Im r| equals 1e-12·max(1, |r|) to the last bit; either rendering is then a correct one of the same root (wording of a rejection reason)
