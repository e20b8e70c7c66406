# Live mutants of ballplate_control.pairing that no test should kill, each with its
# reason (tools/mutation.py; docs/testing.md, "Mutation testing").
equivalent:
  ballplate_control.pairing.xǁMeasurementPairingǁ__init____mutmut_17: >-
    extrapolate=None for ÿ_m's track: the track only tests it for truth, and None is
    false like False
  ballplate_control.pairing.xǁMeasurementPairingǁ_try_answer__mutmut_30: >-
    fell_back=None: Decision.fell_back is only tested for truth (the node's log), and
    None is false like False
  ballplate_control.pairing.xǁMeasurementPairingǁon_accel__mutmut_22: >-
    force=None: _try_answer only reads `not force`, and None is false like False
  ballplate_control.pairing.xǁMeasurementPairingǁon_reference__mutmut_32: >-
    force=None: as above
  ballplate_control.pairing.xǁMeasurementPairingǁon_measurement__mutmut_30: >-
    force=None: as above
  ballplate_control.pairing.xǁMeasurementPairingǁon_measurement__mutmut_10: >-
    REPEAT without restarted_from_ns: after a restart the last answered stamp is -1
    ns, so a REPEAT in the same call needs a stamp below -1 ns, which neither clock
    (sim time from 0, the epoch) gives
  ballplate_control.pairing.xǁMeasurementPairingǁon_measurement__mutmut_12: >-
    as above (the keyword dropped: its default is None)
