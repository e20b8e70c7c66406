/**/controller:
  ros__parameters:
    algorithm: pid
    feedforward: true
    outlier_gate_m: 0.008
    approach_accel: 0.3
    pid.x.kp: 7.95192
    pid.x.ki: 9.66977
    pid.x.kd: 2.91855
    pid.x.tf_s: 0.137351
    pid.y.kp: 7.95192
    pid.y.ki: 9.66977
    pid.y.kd: 2.91855
    pid.y.tf_s: 0.137351
