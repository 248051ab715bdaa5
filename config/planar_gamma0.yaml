# The study's baseline in the planar world (push_planner.runs.aversion): Experiment 2's planner with
# no uncertainty penalty and a horizon of 8 pushes (as planar_averse.yaml).
# General pushes (face, contact, angle and length planned; the hybrid model of general pushes).
#   ros2 run push_planner mppi_node --ros-args --params-file config/planar_gamma0.yaml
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
    wait_for_waypoints: 0.0
