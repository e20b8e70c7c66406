/**/controller:
  ros__parameters:
    algorithm: lqr
    feedforward: true
    outlier_gate_m: 0.008
    approach_accel: 0.3
    lqr.x.q_pos: 2977.98
    lqr.x.q_vel: 4.62752
    lqr.x.accel_noise: 0.0468568
    lqr.y.q_pos: 2977.98
    lqr.y.q_vel: 4.62752
    lqr.y.accel_noise: 0.0468568
