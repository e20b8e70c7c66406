# The simulated rig as a graph: one description read by both
# `python -m ballplate_bringup.demo` (make demo) and launch/sim.launch.py, so the two
# cannot drift apart.  Parameters here override config/ballplate.yaml.
params_file: ballplate.yaml     # relative to this file
nodes:
  - package: ballplate_sim
    executable: plant
    parameters:
      mode: lockstep
      use_sim_time: false        # the plant owns /clock
  - package: ballplate_control
    executable: reference
    parameters:
      use_sim_time: true
  - package: ballplate_control
    executable: controller
    parameters:
      use_sim_time: true
