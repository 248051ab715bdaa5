# The demo's Table I and Experiment 2's runs: the paper's Experiment 2 planner (the mppi_node
# defaults) with its goal rule, a run ends within 2 cm and 0.2 rad of the goal. The demo adds
# the push budget, the seed and its world's workspace.
#   ros2 run push_planner mppi_node --ros-args --params-file config/table1.yaml
mppi_node:
  ros__parameters:
    q_diag: [1.5, 1.5, 0.01]
    r_diag: [0.0, 0.0, 0.0]
    gamma: 0.0
    gamma_pushes: -1
    horizon: 2
    num_samples: 150
    decay_steps: 20
    temperature: 1.0
    rho: 1.0
    dt: 0.05
    position_tolerance: 0.02
    angle_tolerance: 0.2
