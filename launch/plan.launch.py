"""Planning: model_server (the forward model) and mppi_node (Algorithm 1) with an experiment's
parameter file, optionally path_optimizer_node (Algorithm 2). Run it beside sim.launch.py and send
a goal to the /push_box action, or on /goal_pose (scripts/plan.sh --goal X Y THETA does both on
the PyPI route).

  ros2 launch push_planner plan.launch.py model:=results/models/emdn.pt config:=experiment3
  ros2 launch push_planner plan.launch.py model:=box2d optimise:=true config:=experiment4
  ros2 launch push_planner plan.launch.py model:=results/models/emdn.pt device:=cuda
"""
ARGUMENTS = {
    "model": ("box2d", "model file to serve (push_train's), or box2d / physics"),
    "config": ("experiment2", "parameter file config/<config>.yaml for mppi_node (and the "
                              "optimiser)"),
    "model_source": ("mirror", "mppi_node's predictions: mirror (the served file, in-process) "
                               "or service"),
    "optimise": ("false", "also run path_optimizer_node (Algorithm 2)"),
    "device": ("cpu", "where model_server and mppi_node compute: cpu or cuda (without a GPU: "
                      "the CPU, with a warning)"),
}
NODES = [
    {"executable": "model_server", "parameters": {"model_path": "$model",
                                                  "model_required": True, "device": "$device"}},
    {"executable": "mppi_node", "params_file": "config/$config.yaml",
     "parameters": {"model_source": "$model_source", "device": "$device"}},
    {"executable": "path_optimizer_node", "params_file": "config/$config.yaml",
     "condition": "$optimise"},
]


def generate_launch_description():
    from push_planner.runs.launch_support import describe
    return describe(ARGUMENTS, NODES)
