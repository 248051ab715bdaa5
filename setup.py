"""ament_python package push_planner: planner, forward models and simulation of the push system."""
from glob import glob

from setuptools import find_packages, setup

package_name = "push_planner"

# Every node and command-line tool is a console script, installed to lib/push_planner where
# `ros2 run push_planner <name>` looks (see setup.cfg).
CONSOLE_SCRIPTS = [
    "model_server = push_models.model_server:main",
    "mppi_node = push_planner.mppi_node:main",
    "path_optimizer_node = push_planner.path_optimizer_node:main",
    "recorder_node = push_models.recorder_node:main",
    "bag_player = push_models.bag_player:main",
    "push_dataset = push_models.dataset_cli:main",
    "collector_node = push_sim.collector_node:main",
    "sim_node = push_sim.sim_node:main",
    "executor_node = push_sim.executor_node:main",
    "trainer_node = push_models.trainer_node:main",
    "push_train = push_models.train_cli:train_main",
    "push_eval = push_models.train_cli:eval_main",
    "push_heatmap = push_planner.runs.heatmap_cli:main",
]

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/msg_docs", glob("msg_docs/*.md")),
        ("share/" + package_name + "/scripts", glob("scripts/*.sh") + glob("scripts/*.py")),
        ("share/" + package_name + "/config", glob("config/*.yaml")),
        ("share/" + package_name + "/config/dds", glob("config/dds/*.xml")),
        ("share/" + package_name + "/launch", glob("launch/*.launch.py")),
        ("share/" + package_name + "/rviz", glob("rviz/*")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="Push planner maintainers",
    maintainer_email="maintainers@push-planner.org",
    description="Uncertainty-averse push planning with MPPI on learned forward models.",
    license="BSD-3-Clause",
    entry_points={"console_scripts": CONSOLE_SCRIPTS},
)
