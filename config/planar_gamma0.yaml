# The study's baseline in the planar world (push_planner.runs.aversion): Experiment 2's planner with
# no uncertainty penalty and a horizon of 8 pushes (as planar_averse.yaml).
# General pushes (face, contact, angle and length planned; the hybrid model of general pushes).
#   ros2 run push_planner mppi_node --ros-args --params-file config/planar_gamma0.yaml
mppi_node:
  ros__parameters:
    q_diag: [1.5, 1.5, 0.01]
    r_diag: [0.0, 0.0, 0.0]
    gamma: 0.0
    gamma_pushes: -1
    horizon: 8
    num_samples: 150
    decay_steps: 20
    temperature: 1.0
    rho: 1.0
    dt: 0.05
    contact_mode: free
    workspace: [-0.55, 0.55, -0.45, 0.45]
    wait_for_waypoints: 0.0
