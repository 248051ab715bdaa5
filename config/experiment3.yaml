# The paper's Experiment 3: uncertainty-averse pushing (Algorithm 1 with the sigma penalty).
# gamma = 115 for the first 150 pushes, then 0; no exploration decay (L = 0).
#   ros2 run push_planner mppi_node --ros-args --params-file config/experiment3.yaml
mppi_node:
  ros__parameters:
    q_diag: [0.5, 0.5, 0.5]
    r_diag: [0.0, 0.0, 0.0]
    gamma: 115.0
    gamma_pushes: 150
    horizon: 2
    num_samples: 10
    decay_steps: 0
    temperature: 2.0
    rho: 2.0
    dt: 0.05
    # "In simulation the box is pushed at its CoR, so it will not rotate" (the paper, Fig. 4):
    # every push's line through the box centre.
    contact_mode: centre
