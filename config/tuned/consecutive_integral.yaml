/**/controller:
  ros__parameters:
    algorithm: consecutive
    feedforward: true
    outlier_gate_m: 0.008
    approach_accel: 0.3
    consecutive.x.rho: 2
    consecutive.x.sigma: 25.0
    consecutive.x.kappa: 12.0
    consecutive.x.c: [1.0]
    consecutive.x.d: [1.0, 0.35]
    consecutive.x.integral_rate: 1.0
    consecutive.y.rho: 2
    consecutive.y.sigma: 25.0
    consecutive.y.kappa: 12.0
    consecutive.y.c: [1.0]
    consecutive.y.d: [1.0, 0.35]
    consecutive.y.integral_rate: 1.0
