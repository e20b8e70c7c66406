# Parameters of every ballplate node (ros__parameters).  The `/**/` prefix makes
# each section apply in any namespace, so `-r __ns:=/plate2` reuses this file.
# Units: SI (m, rad, s) in the `plate` frame unless a name says otherwise.

/**/reference:
  ros__parameters:
    trajectory: circle          # setpoint | circle | figure8 | square | min_jerk
    h: 0.02                     # sample period (s); the paper's experiment
    center: [0.0, 0.0]          # (m)
    setpoint: [0.0, 0.0]        # (m)
    radius: 0.06                # circle radius (m), the paper's eq. (31)
    omega: 1.0                  # circle / figure8 rate (rad/s), the paper's eq. (31)
    figure8_half_width: 0.06    # (m)
    square_half_side: 0.06      # (m)
    square_corner_radius: 0.015 # (m)
    speed: 0.06                 # square / min_jerk peak speed (m/s)
    waypoints: [-0.06, -0.06, 0.06, -0.06, 0.06, 0.06, -0.06, 0.06]
    model: none                 # none (y_m = r, as in the paper) | second_order
    model_omega: 4.0            # ω_m (rad/s)
    model_zeta: 0.9             # ζ_m
    plate_half_extent: [0.15, 0.115]
    transition_speed: 0.05      # (m/s)

/**/plant:
  ros__parameters:
    mode: lockstep              # lockstep (publishes /clock) | realtime
    h: 0.02                     # sample period (s)
    seed: 1                     # touch-screen noise seed
    initial_position: [0.0, 0.0]
    lockstep_command_timeout_s: 10.0  # wall; past it: ERROR, step with the last command
    lockstep_subscribers: 1      # ball/position subscribers to wait for before t_0
    lockstep_start_timeout_s: 30.0
    stop_at_s: 0.0              # lockstep: sim time of the last step; 0 = run on
    lockstep_pace: 0.0          # lockstep: sim s per wall s at most (live view); 0 = unpaced
    markers_rate_hz: 10.0
    fidelity: full              # full | linear
    ball: solid                 # solid | hollow
    # Every other physical parameter (ball, plate, linkage, servo, screen) has the
    # defaults of ballplate_sim.plant.PlantParams / touchscreen.TouchScreenParams;
    # `ros2 param describe /plant <name>` lists them with units.

/**/driver:
  ros__parameters:
    port: /dev/ttyACM0          # the bridge (an Uno: /dev/ttyACM*; see the README's udev rule)
    baud: 115200
    h: 0.02                     # sample period the device is configured to (s)
    oversampling: 4             # ADC reads per axis on the device (median kept)
    watchdog_timeout_s: 0.2     # the device levels the plate after this long without commands
    hello_timeout_s: 3.0        # opening the port resets an Uno; it boots in ≈ 1.5 s
    link_timeout_s: 0.5
    contact_threshold_counts: 60
    # calibration.matrix comes from `calibrate` (config/calibration.yaml); servo.* trims,
    # directions and limits default to 1500 µs ± 500 µs for ±π/4 (docs/interfaces.md).

/**/controller:
  ros__parameters:
    algorithm: consecutive      # consecutive | pid | lqr (switchable live)
    reference_sync: auto        # exact with use_sim_time, latest otherwise
    sync_timeout_s: 10.0        # wall; exact sync waits this long for y_m(t_k), then ERROR
    h: 0.02
    direction: [-1, -1]         # +θ tilts the plate so the ball accelerates to −x / −y
    u_limit_rad: 0.35
    lost_timeout_s: 0.2
    # The shipped set: one for the simulator and the rig, chosen for Ξ, the rigs a
    # build may turn out to be (docs/tuning.md, "The shipped default"). The modules'
    # own defaults are the paper's law as published (no feed-forward, no integral,
    # no shaping); config/profiles/ holds the others.
    feedforward: true           # u_ff = ÿ_m / b̂
    outlier_gate_m: 0.008       # drop screen readings 8 mm off the tracked ball
    approach_accel: 0.3         # pick the ball up along a path of ≤ 0.3 m/s²
    # The tuner's pick for ρ = 4 under the goals' constraints (config/tuned/
    # consecutive_rho4_integral.md): D(λ) = (1 + 0.589λ)(1 + 0.00662λ)², observer
    # (λ + 1)³ scaled by σ.
    consecutive.x.rho: 4
    consecutive.y.rho: 4
    consecutive.x.sigma: 24.51  # 1/s
    consecutive.y.sigma: 24.51
    consecutive.x.kappa: 7.301  # rad/m
    consecutive.y.kappa: 7.301
    consecutive.x.c: [1.0, 3.0, 3.0]
    consecutive.y.c: [1.0, 3.0, 3.0]
    consecutive.x.d: [1.0, 0.602637, 0.00785049, 2.58501e-05]
    consecutive.y.d: [1.0, 0.602637, 0.00785049, 2.58501e-05]
    consecutive.x.integral_rate: 1.40888  # 1/s: removes a plate level error
    consecutive.y.integral_rate: 1.40888
    # The baselines at the sets the tuner found for them under the same procedure
    # (config/tuned/), so a live switch compares like with like; the LQR has no
    # integral, so it was tuned without the tilt constraint.
    pid.x.kp: 5.73264           # rad/m
    pid.y.kp: 5.73264
    pid.x.ki: 5.45139           # rad/(m·s)
    pid.y.ki: 5.45139
    pid.x.kd: 3.14087           # rad·s/m
    pid.y.kd: 3.14087
    pid.x.tf_s: 0.168078        # s
    pid.y.tf_s: 0.168078
    lqr.x.q_pos: 2977.98        # 1/m²
    lqr.y.q_pos: 2977.98
    lqr.x.q_vel: 4.62752        # s²/m²
    lqr.y.q_vel: 4.62752
    lqr.x.accel_noise: 0.0468568  # m/s²
    lqr.y.accel_noise: 0.0468568
