/**/controller:
  ros__parameters:
    algorithm: consecutive
    feedforward: true
    outlier_gate_m: 0.008
    approach_accel: 0.3
    consecutive.x.rho: 4
    consecutive.x.sigma: 24.9033
    consecutive.x.kappa: 7.0066
    consecutive.x.c: [1.0, 3.0, 3.0]
    consecutive.x.d: [1.0, 0.622012, 0.0167281, 0.000115028]
    consecutive.x.integral_rate: 1.26867
    consecutive.x.adaptation: kappa
    consecutive.x.adapt_rate: 1238.09
    consecutive.x.adapt_leakage: 0.02
    consecutive.x.adapt_dead_zone_m: 0.0313027
    consecutive.x.adapt_kappa_range: [0.5, 1.4136]
    consecutive.y.rho: 4
    consecutive.y.sigma: 24.9033
    consecutive.y.kappa: 7.0066
    consecutive.y.c: [1.0, 3.0, 3.0]
    consecutive.y.d: [1.0, 0.622012, 0.0167281, 0.000115028]
    consecutive.y.integral_rate: 1.26867
    consecutive.y.adaptation: kappa
    consecutive.y.adapt_rate: 1238.09
    consecutive.y.adapt_leakage: 0.02
    consecutive.y.adapt_dead_zone_m: 0.0313027
    consecutive.y.adapt_kappa_range: [0.5, 1.4136]
