# config/planar_alg2_averse.yaml with the box's footprint on Algorithm 2's heat map:
# Algorithm 2, then the averse Algorithm 1
# (gamma 5 for the first 22 pushes).
# path_optimizer_node's `footprint` (not in the paper, which plans the box as a point)
# dilates the map by a disk of 10 cm, each cell the largest sigma-hat within it: the
# planar box's foot pads reach 6.9 cm from its centre and MPPI follows the path to
# within 1.5-4.5 cm (the unseen study's Algorithm 2 runs, median distance of the box
# from the path while its pads touched the region), so the path keeps the pads off
# what the model doubts, not only the centre.
#   ros2 run push_planner path_optimizer_node --ros-args \
#       --params-file config/planar_alg2_footprint_averse.yaml
#   ros2 run push_planner mppi_node --ros-args --params-file config/planar_alg2_footprint_averse.yaml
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
    wait_for_waypoints: 120.0
    waypoint_tolerance: 0.04
    # 0.07, not the 0.28 of the other Algorithm 2 files (chosen in the hazard world): in the
    # unseen world a box aiming 28 cm ahead cuts the path's bends into the region the footprint
    # keeps the path from (docs/results/unseen/footprint_lookahead_028/); the recorded sweep
    # there (bench/sweep_alg2.py --params planar_alg2_footprint --study-world unseen, 20 pairs of
    # seed 100, docs/results/sweep/alg2_follower/sweep_alg2_footprint_unseen.md) chose 0.07 of
    # 0, 0.07, 0.14, 0.21, 0.28 m (3.1 pushes a run into the region, 0.14 m: 3.7, 0.28 m: 10.9)
    waypoint_lookahead: 0.07
path_optimizer_node:
  ros__parameters:
    num_waypoints: 20
    num_samples: 30
    alpha: 1.0
    smoothness_weight: 0.0
    workspace: [-0.45, 0.45, -0.35, 0.35]
    resolution: 0.02
    through_centre: false
    footprint: 0.10
    # the search stops after 10 calm iterations, not 1: with 1 it stopped after 1-9 iterations
    # at the straight line's cost in 4 of the hazard study's 10 pairs (README, hazard section)
    patience: 10
