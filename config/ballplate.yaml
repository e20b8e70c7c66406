# Parameters of every ballplate node (ros__parameters).  The `/**/` prefix makes
# each section apply in any namespace, so `-r __ns:=/plate2` reuses this file.
# Units: SI (m, rad, s) in the `plate` frame unless a name says otherwise.

/**/reference:
  ros__parameters:
    trajectory: circle          # setpoint | circle | figure8 | square | min_jerk
    h: 0.02                     # sample period (s); the paper's experiment
    center: [0.0, 0.0]          # (m)
    setpoint: [0.0, 0.0]        # (m)
    radius: 0.06                # circle radius (m), seed eq. (31)
    omega: 1.0                  # circle / figure8 rate (rad/s), seed eq. (31)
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
