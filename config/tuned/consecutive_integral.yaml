/**/controller:
  ros__parameters:
    algorithm: consecutive
    feedforward: true
    outlier_gate_m: 0.008
    approach_accel: 0.3
    consecutive.x.sigma: 8.39768
    consecutive.x.kappa: 4.21646
    consecutive.x.d: [1.0, 0.655623]
    consecutive.x.integral_rate: 0.47059
    consecutive.y.sigma: 8.39768
    consecutive.y.kappa: 4.21646
    consecutive.y.d: [1.0, 0.655623]
    consecutive.y.integral_rate: 0.47059
