# The paper's Experiment 4: follow Algorithm 2's waypoints (path_optimizer_node) with MPPI and no
# uncertainty penalty in its running cost.
mppi_node:
  ros__parameters:
    q_diag: [0.5, 0.5, 0.5]
    gamma: 0.0
    horizon: 2
    num_samples: 10
    decay_steps: 0
    temperature: 2.0
    rho: 2.0
    dt: 0.05
    # "In simulation the box is pushed at its CoR, so it will not rotate" (the paper, Fig. 4):
    # every push's line through the box centre.
    contact_mode: centre
    wait_for_waypoints: 120.0
    waypoint_tolerance: 0.04
path_optimizer_node:
  ros__parameters:
    num_waypoints: 20
    num_samples: 30
    alpha: 1.0
    smoothness_weight: 0.0
