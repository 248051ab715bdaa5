"""Data collection, one worker: sim_node, executor_node, recorder_node (a rosbag2 bag of every
push) and collector_node (random pushes until `pushes` have succeeded). The launch ends when the
collector does; the recorder closes its bag on the way out. scripts/collect.sh is the PyPI route,
with several workers in their own domains.

  ros2 launch push_planner collect.launch.py pushes:=200 output:=data/run1/worker_0
  ros2 launch push_planner collect.launch.py pushes:=300 world:=planar protocol:=even
"""
ARGUMENTS = {
    "pushes": ("100", "successful pushes to collect"),
    "output": ("data/launch_collection", "bag folder to write (must not exist)"),
    "storage": ("mcap", "bag storage: mcap or sqlite3"),
    "compression": ("none", "bag compression: none or zstd"),
    "world": ("baxter", "baxter or planar"),
    "seed": ("0", "seed of the collector's pushes and of the simulation"),
    "protocol": ("start_region", "where pushes start: start_region, even or paper"),
}
NODES = [
    {"executable": "recorder_node",
     "parameters": {"output": "$output", "storage": "$storage",
                    "compression": "$compression"}},
    {"executable": "sim_node", "parameters": {"world": "$world", "seed": "$seed"}},
    {"executable": "executor_node", "parameters": {"world": "$world"}},
    {"executable": "collector_node", "ends_launch": True,
     "parameters": {"pushes": "$pushes", "seed": "$seed", "world": "$world",
                    "protocol": "$protocol", "wait_for_recorder": "recorder"}},
]


def generate_launch_description():
    from push_planner.runs.launch_support import describe
    return describe(ARGUMENTS, NODES)
