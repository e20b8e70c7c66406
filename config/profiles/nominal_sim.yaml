# Named profile: the paper's law (feed-forward off, no integral, no shaping) tuned on
# the nominal simulated plant only, which `make demo` ran before the shipped default
# (docs/tuning.md, "The nominal-plant profile"). Fast on the nominal simulator, poor
# on a rig that differs from it. Load it over config/ballplate.yaml, live or at start:
#   ros2 param load /controller config/profiles/nominal_sim.yaml
#   ros2 run ballplate_control controller --ros-args --params-file config/ballplate.yaml \
#       --params-file config/profiles/nominal_sim.yaml
/**/controller:
  ros__parameters:
    algorithm: consecutive
    feedforward: false
    outlier_gate_m: 0.0
    approach_accel: 0.0
    consecutive.x.rho: 2        # first: a live load sets one parameter at a time
    consecutive.y.rho: 2
    consecutive.x.c: [1.0]
    consecutive.y.c: [1.0]
    consecutive.x.sigma: 14.0
    consecutive.y.sigma: 14.0
    consecutive.x.kappa: 38.0
    consecutive.y.kappa: 38.0
    consecutive.x.d: [1.0, 0.28]
    consecutive.y.d: [1.0, 0.28]
    consecutive.x.integral_rate: 0.0
    consecutive.y.integral_rate: 0.0
