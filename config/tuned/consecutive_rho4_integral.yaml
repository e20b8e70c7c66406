/**/controller:
  ros__parameters:
    algorithm: consecutive
    feedforward: true
    outlier_gate_m: 0.008
    approach_accel: 0.3
    consecutive.x.rho: 4
    consecutive.x.sigma: 24.51
    consecutive.x.kappa: 7.301
    consecutive.x.c: [1.0, 3.0, 3.0]
    consecutive.x.d: [1.0, 0.602637, 0.00785049, 2.58501e-05]
    consecutive.x.integral_rate: 1.40888
    consecutive.y.rho: 4
    consecutive.y.sigma: 24.51
    consecutive.y.kappa: 7.301
    consecutive.y.c: [1.0, 3.0, 3.0]
    consecutive.y.d: [1.0, 0.602637, 0.00785049, 2.58501e-05]
    consecutive.y.integral_rate: 1.40888
