# The study's uncertainty-averse planner in the planar world (push_planner.runs.aversion): Algorithm 1
# with Experiment 2's planner plus gamma * sigma-hat in the running cost for the first
# gamma_pushes (22) pushes of a goal, then gamma = 0 (the paper's schedule, scaled to a push
# budget of 40; step 5 and the study now give 60). The horizon is 8 pushes (up to 56 cm), not
# the paper's 2: a zone edge further ahead than the horizon cannot raise any sample's cost
# (README, "What aversion buys").
# General pushes (face, contact, angle and length planned; the hybrid model of general pushes).
#   ros2 run push_planner mppi_node --ros-args --params-file config/planar_averse.yaml
# gamma 5: the recorded sweep (bench/sweep_aversion.py, docs/results/sweep/aversion_sweep.md,
# 10 pairs of seed 100, disjoint from the study's, the demo's hybrid of general pushes) kept
# 9-10 of 10 successes at every gamma from 0 to 100 and no gamma lowered the pushes in the
# zone (T = 8: 15.3 at gamma 0, 17.5-20.6 above it); 5, the smallest gamma > 0 tried, costs
# the fewest extra pushes to success (T = 8: 30.0 against 28.2). No gamma buys anything here.
# At h = 10 (below) the unmapped hazard world's sweep (docs/results/sweep/hazard_unmapped/
# total_T8_h10.md) finds no gamma > 0 better than 0 either (0 / 2 / 7 / 2 of 30 boxes lost at
# gamma 0 / 5 / 20 / 50); 5 stays, the smallest gamma > 0 tried, so that this planner is averse.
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
    gamma: 5.0
    gamma_pushes: 22
    horizon: 8
    num_samples: 150
    decay_steps: 20
    temperature: 10.0
    rho: 1.0
    dt: 0.05
    contact_mode: free
    workspace: [-0.55, 0.55, -0.45, 0.45]
    wait_for_waypoints: 0.0
