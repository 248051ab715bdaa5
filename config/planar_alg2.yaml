# The study's third planner in the planar world: Algorithm 2 (path_optimizer_node, the paper's
# Experiment 4 settings) plans waypoints over the uncertainty heat map, and mppi_node follows
# them with Experiment 2's planner, a horizon of 8 pushes (as planar_averse.yaml) and no
# uncertainty penalty (the paper's Experiment 4).
#   ros2 run push_planner path_optimizer_node --ros-args --params-file config/planar_alg2.yaml
#   ros2 run push_planner mppi_node --ros-args --params-file config/planar_alg2.yaml
# General pushes (face, contact, angle and length planned; the hybrid model of general pushes);
# the path is resampled at equal arc length (PathOptimizerConfig.ordered). mppi_node aims at the
# first waypoint not passed that is at least 28 cm away (waypoint_lookahead: four of the longest
# pushes; the recorded sweep below): aiming at the next one, 3-7 cm ahead, it planned short
# pushes and crawled (29.6-31.6 pushes to success in the sweep against 16.0).
# MPPI's temperature h is 10, not the paper's 1: the recorded sweep (bench/sweep_aversion.py
# --temperatures, docs/results/sweep/temperature/temperature.md: 30 pairs of seed 100, the
# demo's hybrid, T = 8) took 23.7 / 19.3 / 13.1 / 11.9 pushes to success at h = 1 / 3 / 10 / 30
# with gamma 0 and 25.3 / 19.7 / 15.8 / 15.8 with gamma 5, every pair reached. The weights are
# exp(-h (S - S_min) / (S_max - S_min)): at h = 1 the worst sample weighs e^-1 of the best, the
# update is close to the samples' plain mean, and the box dithers round the goal.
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
