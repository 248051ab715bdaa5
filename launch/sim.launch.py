"""The simulated robot: sim_node (table, box and Baxter, or the planar world, in pybullet) and
executor_node (/push_command -> arm trajectory -> /push_result). The PyPI route is
scripts/launch_sim.sh; both start the same executables with the same parameters.

  ros2 launch push_planner sim.launch.py
  ros2 launch push_planner sim.launch.py world:=planar seed:=3 real_time_factor:=0.0
"""
ARGUMENTS = {
    "world": ("baxter", "the world: baxter (the robot at its table) or planar (a free pusher)"),
    "seed": ("0", "seed of the simulation's noise"),
    "noise": ("true", "push noise on (the world's varying predictability) or off"),
    "real_time_factor": ("1.0", "simulated over wall time while a push runs; 0: as fast as it "
                                "goes"),
}
NODES = [
    {"executable": "sim_node",
     "parameters": {"world": "$world", "seed": "$seed", "noise": "$noise",
                    "real_time_factor": "$real_time_factor"}},
    {"executable": "executor_node", "parameters": {"world": "$world", "use_sim_time": True}},
]


def generate_launch_description():
    from push_planner.runs.launch_support import describe
    return describe(ARGUMENTS, NODES)
