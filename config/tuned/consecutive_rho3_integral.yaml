/**/controller:
  ros__parameters:
    algorithm: consecutive
    feedforward: true
    outlier_gate_m: 0.008
    approach_accel: 0.3
    consecutive.x.rho: 3
    consecutive.x.sigma: 10.8927
    consecutive.x.kappa: 6.80501
    consecutive.x.c: [1.0, 2.0]
    consecutive.x.d: [1.0, 0.742104, 0.0280927]
    consecutive.x.integral_rate: 2.08104
    consecutive.y.rho: 3
    consecutive.y.sigma: 10.8927
    consecutive.y.kappa: 6.80501
    consecutive.y.c: [1.0, 2.0]
    consecutive.y.d: [1.0, 0.742104, 0.0280927]
    consecutive.y.integral_rate: 2.08104
