# config/planar_alg2.yaml with the path's length in Algorithm 2's cost: Algorithm 2, then
# Algorithm 1 with gamma = 0.
# path_optimizer_node's `cost_scaling: length` (not in the paper) charges the integral of
# sigma-hat along the path, each checked point weighed by the length it stands for. With the
# paper's scale a path's cost is the mean sigma-hat of its T points whatever its length, so
# the path goes round the whole zone (in the unmapped hazard study at h = 10 the box's way
# was 1.39x gamma = 0's and the pushes to success 1.60x); with the length a detour pays off
# only where it avoids more sigma-hat than its extra way meets. No value is tuned: the scale
# has no parameter.
#   ros2 run push_planner path_optimizer_node --ros-args \
#       --params-file config/planar_alg2_length.yaml
#   ros2 run push_planner mppi_node --ros-args --params-file config/planar_alg2_length.yaml
# MPPI's temperature h is 10, not the paper's 1 (config/planar_alg2.yaml says why).
mppi_node:
  ros__parameters:
    q_diag: [1.5, 1.5, 0.01]
    r_diag: [0.0, 0.0, 0.0]
    gamma: 0.0
    gamma_pushes: -1
    horizon: 8
    num_samples: 150
    decay_steps: 20
    temperature: 10.0
    rho: 1.0
    dt: 0.05
    contact_mode: free
    workspace: [-0.55, 0.55, -0.45, 0.45]
    wait_for_waypoints: 120.0
    waypoint_tolerance: 0.04
    # the recorded sweep (bench/sweep_alg2.py, docs/results/sweep/alg2_follower/: 20 pairs of
    # seed 100, the unmapped hazard world) chose 0.28 of 0, 0.07, 0.14, 0.21, 0.28, 0.35
    waypoint_lookahead: 0.28
path_optimizer_node:
  ros__parameters:
    num_waypoints: 20
    num_samples: 30
    alpha: 1.0
    smoothness_weight: 0.0
    workspace: [-0.45, 0.45, -0.35, 0.35]
    resolution: 0.02
    through_centre: false
    # the search stops after 10 calm iterations, not 1: with 1 it stopped after 1-9 iterations
    # at the straight line's cost in 4 of the hazard study's 10 pairs (README, hazard section)
    patience: 10
    cost_scaling: length
