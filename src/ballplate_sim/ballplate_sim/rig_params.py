"""The rig's physical parameters as ROS parameters (pure: no ROS import).

The plant node declares them (``plant_node.SPECS``), the device emulator reads them
from a rig file (``emulator --rig-params``), and `identify` writes them
(config/rig.yaml): one set of names, ranges and descriptions, and one way from values
to a :class:`ballplate_sim.rig.SimulatedRig`.
"""

from __future__ import annotations

from ballplate_common.params import ParamSpec, dataclass_from_values, dataclass_specs
from ballplate_sim.plant import PlantParams
from ballplate_sim.rig import SimulatedRig
from ballplate_sim.touchscreen import TouchScreenParams

PLANT_DESCRIPTIONS = {
    "fidelity": "full (nonlinear (30a–d), linkage, loaded servos) | linear (design model)",
    "ball": "solid (I = 2/5 m r²) | hollow (I = 2/3 m r²)",
    "ball_mass_kg": "ball mass (kg)",
    "ball_radius_m": "ball radius (m)",
    "plate_half_size_m": "plate half sizes (x, y) (m); beyond them the ball falls off",
    "plate_inertia_kg_m2": "plate inertia about the α and β tilt axes (kg·m²)",
    "servo_arm_m": "servo horn radius r_arm (m); sin α = (r_arm/L) sin θ",
    "link_lever_m": "linkage lever L from the plate pivot (m)",
    "servo_speed_s_per_60deg": "servo no-load speed (s per 60°), Table I: 0.07–0.08",
    "servo_torque_kg_cm": "servo stall torque (kg·cm), Table I: 10–13",
    "servo_inertia_kg_m2": "servo output-referred rotor inertia (kg·m²)",
    "servo_bandwidth_rad_s": "servo position-loop natural frequency, unloaded (rad/s)",
    "servo_damping_ratio": "servo position-loop damping ratio, unloaded",
    "servo_angle_limit_rad": "servo arm angle limit (rad)",
    "servo_deadband_us": "servo pulse deadband (µs)",
    "pulse_us_per_rad": "servo pulse width per arm angle (µs/rad)",
    "pulse_step_us": "servo pulse quantisation step (µs)",
    "substep_s": "RK4 substep (s) under each sample period",
    "gravity_m_s2": "gravitational acceleration (m/s²)",
}
SCREEN_DESCRIPTIONS = {
    "adc_bits": "touch-screen ADC resolution (bits)",
    "counts_per_m": "screen gain (counts/m) for x and y",
    "counts_offset": "screen counts at the plate centre (x, y)",
    "active_half_size_m": "active area half sizes (x, y) (m)",
    "noise_std_m": "Gaussian position noise, standard deviation (m)",
    "x_to_y_read_offset_s": "X is read this long before Y (s)",
    "z_counts_per_newton": "pressure reading per newton of ball weight (counts/N)",
    "z_noise_std_counts": "pressure reading noise (counts)",
    "nominal_load_n": "nominal ball weight on the screen (N)",
    "contact_threshold_counts": "pressure below this: no contact (counts)",
    "low_pressure_threshold_counts": "pressure below this: spiky readings (counts)",
    "spike_probability": "probability of a spike per reading at low pressure",
    "spike_magnitude_m": "spike size, standard deviation (m)",
}

PHYSICAL_SPECS = (
    *dataclass_specs(PlantParams, PLANT_DESCRIPTIONS, read_only=True),
    # The built rig's imperfections (ballplate_sim.plant, "Imperfections"): what
    # `identify` fits and writes to config/rig.yaml.
    ParamSpec("level_error_rad", [0.0, 0.0],
              "plate angles (α₀, β₀) with the servos centred: a mounting error "
              "(rad, each within ±10°)", read_only=True),
    ParamSpec("rolling_resistance", 0.0,
              "rolling-resistance coefficient c_rr of (30a)–(30b)", 0.0, 0.1,
              read_only=True),
    *dataclass_specs(TouchScreenParams, SCREEN_DESCRIPTIONS, prefix="screen.", read_only=True),
)


def rig_from_values(values: dict, seed) -> tuple[PlantParams, SimulatedRig]:
    """The plant parameters and the rig that parameter values (``PHYSICAL_SPECS``'
    names) describe; ValueError for values the models refuse."""
    plant_params = dataclass_from_values(PlantParams, values)
    screen_params = dataclass_from_values(TouchScreenParams, values, "screen.")
    rig = SimulatedRig(plant_params, screen_params, seed=seed,
                       level_error_rad=tuple(values["level_error_rad"]),
                       rolling_resistance=values["rolling_resistance"])
    return plant_params, rig
