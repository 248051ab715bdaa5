"""The whole graph at once: sim_node, executor_node, model_server, mppi_node, path_optimizer_node
(with optimise:=true), trainer_node (call /trainer/train and the new model reaches the planner
before its next push) and recorder_node (every push into a bag). Send goals to the /push_box
action (or /goal_pose from RViz); scripts/demo.sh runs the main job (collect, train, plan,
report) on the PyPI route.

  ros2 launch push_planner demo.launch.py
  ros2 launch push_planner demo.launch.py world:=planar model:=box2d config:=planar_averse
"""
ARGUMENTS = {
    "world": ("baxter", "baxter or planar"),
    "seed": ("0", "seed of the simulation"),
    "model": ("box2d", "model file to serve first, or box2d / physics"),
    "config": ("experiment2", "parameter file config/<config>.yaml for the planners"),
    "optimise": ("false", "also run path_optimizer_node (Algorithm 2)"),
    "device": ("cpu", "where model_server and mppi_node compute: cpu or cuda (without a GPU: "
                      "the CPU, with a warning)"),
    "trained_model": ("results/launch/emdn.pt", "where trainer_node writes the model it trains"),
    "bag": ("results/launch/bag", "bag folder the recorder writes (must not exist)"),
}
NODES = [
    {"executable": "sim_node", "parameters": {"world": "$world", "seed": "$seed"}},
    {"executable": "executor_node", "parameters": {"world": "$world"}},
    {"executable": "recorder_node", "parameters": {"output": "$bag"}},
    {"executable": "model_server", "parameters": {"model_path": "$model",
                                                  "model_required": True, "device": "$device"}},
    {"executable": "trainer_node", "parameters": {"output": "$trained_model"}},
    {"executable": "mppi_node", "params_file": "config/$config.yaml",
     "parameters": {"device": "$device"}},
    {"executable": "path_optimizer_node", "params_file": "config/$config.yaml",
     "condition": "$optimise"},
]


def generate_launch_description():
    from push_planner.runs.launch_support import describe
    return describe(ARGUMENTS, NODES)
