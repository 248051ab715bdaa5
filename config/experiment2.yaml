# The paper's Experiment 2 (the mppi_node defaults): general pushing on the robot.
#   ros2 run push_planner mppi_node --ros-args --params-file config/experiment2.yaml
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
