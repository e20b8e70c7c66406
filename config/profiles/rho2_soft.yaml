# Named profile: the compensator at ρ = 2 (the paper's structure), with the shipped
# integral, feed-forward and shaping, picked by hand under the same goals as the
# shipped ρ = 4 set (docs/tuning.md §13). Load it over config/ballplate.yaml:
#   ros2 param load /controller config/profiles/rho2_soft.yaml
/**/controller:
  ros__parameters:
    algorithm: consecutive
    feedforward: true
    outlier_gate_m: 0.008
    approach_accel: 0.3
    consecutive.x.rho: 2        # first: a live load sets one parameter at a time
    consecutive.y.rho: 2
    consecutive.x.c: [1.0]
    consecutive.y.c: [1.0]
    consecutive.x.sigma: 7.0
    consecutive.y.sigma: 7.0
    consecutive.x.kappa: 8.0
    consecutive.y.kappa: 8.0
    consecutive.x.d: [1.0, 0.5]
    consecutive.y.d: [1.0, 0.5]
    consecutive.x.integral_rate: 1.0
    consecutive.y.integral_rate: 1.0
