/**/controller:
  ros__parameters:
    algorithm: consecutive
    feedforward: true
    outlier_gate_m: 0.008
    approach_accel: 0.3
    consecutive.x.rho: 4
    consecutive.x.sigma: 26.56
    consecutive.x.kappa: 8.10977
    consecutive.x.c: [1.0, 3.0, 3.0]
    consecutive.x.d: [1.0, 0.517812, 0.0145258, 0.000104813]
    consecutive.x.integral_rate: 1.33965
    consecutive.y.rho: 4
    consecutive.y.sigma: 26.56
    consecutive.y.kappa: 8.10977
    consecutive.y.c: [1.0, 3.0, 3.0]
    consecutive.y.d: [1.0, 0.517812, 0.0145258, 0.000104813]
    consecutive.y.integral_rate: 1.33965
