/**/controller:
  ros__parameters:
    algorithm: pid
    feedforward: true
    outlier_gate_m: 0.008
    approach_accel: 0.3
    pid.x.kp: 5.73264
    pid.x.ki: 5.45139
    pid.x.kd: 3.14087
    pid.x.tf_s: 0.168078
    pid.y.kp: 5.73264
    pid.y.ki: 5.45139
    pid.y.kd: 3.14087
    pid.y.tf_s: 0.168078
