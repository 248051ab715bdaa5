"""What RViz and Foxglove are given (real sim_node): the robot's URDF on /robot_description,
latched; the scene on /sim/markers in frame world with the box's true size, coloured by the
planner's last sigma-hat, and the goal; the RViz and Foxglove files name only documented
topics."""
import json
import re
import xml.etree.ElementTree as ET

import pytest
import yaml
from std_msgs.msg import String
from visualization_msgs.msg import MarkerArray

from push_common.qos import LATCHED
from push_common.world_config import world_config
from push_interfaces.msg import PlannerStatus
from push_sim.baxter_model import ARMS, arm_joint_names
from push_sim.visuals import tf_available

from ros_helpers import ROOT


def by_ns(msg: MarkerArray) -> dict:
    out: dict = {}
    for m in msg.markers:
        out.setdefault(m.ns, []).append(m)
    return out


@pytest.mark.parametrize("world", ["baxter", "planar"])
def test_robot_description_and_scene_markers(launch, graph, world):
    description = graph.collect(String, "/robot_description", LATCHED)
    markers = graph.collect(MarkerArray, "/sim/markers", LATCHED)
    sim = launch.start("sim_node", params={"world": world, "noise": False})
    assert description.wait_count(1, 60.0), sim.log()[-2000:]
    robot = ET.fromstring(description.last.data)
    assert robot.tag == "robot"
    joints = {j.get("name") for j in robot.iter("joint")}
    if world == "baxter":
        assert {n for arm in ARMS for n in arm_joint_names(arm)} <= joints
    else:
        assert {"pusher_x", "pusher_y", "pusher_z"} <= joints
    assert markers.wait_count(1, 30.0), sim.log()[-2000:]
    cfg = world_config(world)
    scene = by_ns(markers.last)
    assert {"table", "box"} <= set(scene)
    assert all(m.header.frame_id == "world" for m in markers.last.markers)
    box = scene["box"][0]
    assert [box.scale.x, box.scale.y, box.scale.z] == pytest.approx(list(cfg.box_size))
    table = scene["table"][0]
    assert [table.scale.x, table.scale.y] == pytest.approx(list(cfg.table_size))
    assert len(scene.get("zones", [])) == len(cfg.surface.zones)
    assert (box.color.r, box.color.g, box.color.b) == pytest.approx((0.6, 0.6, 0.6))  # no push yet

    # A planner's push with sigma-hat 50 mm: the box turns red; its goal is drawn.
    status = graph.publisher(PlannerStatus, "/planner/status", LATCHED)
    msg = PlannerStatus(phase=PlannerStatus.PHASE_PUSHING, goal=[0.1, 0.05, 0.3],
                        target=[0.1, 0.05, 0.3], waypoint_index=-1, last_uncertainty=0.05)
    status.publish(msg)

    def red_with_goal(msgs):
        s = by_ns(msgs[-1])
        return s["box"][0].color.r == pytest.approx(1.0) and "goal" in s
    assert markers.wait_for(red_with_goal, 30.0), sim.log()[-2000:]
    goal = by_ns(markers.last)["goal"][0]
    xs = [p.x for p in goal.points]
    assert min(xs) < 0.1 < max(xs) and len(goal.points) == 5
    if not tf_available():  # one line says so; on a ROS install /tf is published
        assert sim.log().count("no /tf") == 1, sim.log()[-2000:]
    assert sim.stop() == 0


def documented_topics() -> set:
    return set(re.findall(r"`(/[a-z_/]+)`", (ROOT / "msg_docs" / "graph.md").read_text()))


def test_rviz_config_has_every_display_in_frame_world():
    data = yaml.safe_load((ROOT / "rviz" / "push_planner.rviz").read_text())
    manager = data["Visualization Manager"]
    assert manager["Global Options"]["Fixed Frame"] == "world"
    topics = {d["Topic"]["Value"] if "Topic" in d else d.get("Description Topic", {}).get("Value")
              for d in manager["Displays"]}
    topics.discard(None)
    want = {"/robot_description", "/sim/markers", "/planner/rollouts", "/planner/waypoints",
            "/planner/heatmap"}
    assert want <= topics
    assert topics <= documented_topics(), topics - documented_topics()


def test_foxglove_layout_names_documented_topics():
    layout = json.loads((ROOT / "rviz" / "push_planner.foxglove.json").read_text())
    scene = layout["configById"]["3D!scene"]
    assert scene["followTf"] == "world"
    topics = set(scene["topics"])
    topics |= {c["topicPath"] for c in layout["configById"].values() if "topicPath" in c}
    assert topics <= documented_topics(), topics - documented_topics()


def test_a_missing_urdf_is_reported_and_the_sim_goes_on(monkeypatch, capfd):
    """sim_node in this process with its robot's URDF file gone after the load: the node starts,
    says why there is no /robot_description, and simulates (its physics publishes poses)."""
    import math
    import os
    import time
    from pathlib import Path

    import rclpy
    import rclpy.executors
    from geometry_msgs.msg import PoseStamped

    from push_sim import sim_node

    built = sim_node.PushWorld.__init__

    def without_urdf(self, *args, **kwargs):
        built(self, *args, **kwargs)
        self.urdf_path = Path("/no/such/robot.urdf")

    monkeypatch.setattr(sim_node.PushWorld, "__init__", without_urdf)
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(os.environ["ROS_DOMAIN_ID"]))
    node = None
    try:
        sim_node_cls = sim_node.SimNode
        monkeypatch.setattr(sim_node.Node, "__init__", _with_context(sim_node.Node.__init__,
                                                                     context))
        node = sim_node_cls()
        # the node is up and its physics thread runs: a listener in the same context hears
        # /box/pose (the physics publishes poses without a robot description)
        assert node._thread.is_alive()
        poses = []
        listener = rclpy.create_node("pose_listener", context=context)
        listener.create_subscription(PoseStamped, "/box/pose", poses.append, 10)
        executor = rclpy.executors.SingleThreadedExecutor(context=context)
        executor.add_node(listener)
        deadline = time.monotonic() + 20.0
        while not poses and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        executor.remove_node(listener)
        listener.destroy_node()
        assert poses, "no /box/pose within 20 s from the sim without a URDF"
        assert poses[-1].header.frame_id == "world"
        assert all(math.isfinite(v) for v in (poses[-1].pose.position.x,
                                              poses[-1].pose.position.y))
    finally:
        if node is not None:
            node.shutdown()
            node.destroy_node()
        rclpy.shutdown(context=context)
    err = capfd.readouterr().err
    assert "no /robot_description" in err and "/no/such/robot.urdf" in err, err[-2000:]


def _with_context(init, context):
    def wrapped(self, name, *args, **kwargs):
        kwargs.setdefault("context", context)
        return init(self, name, *args, **kwargs)
    return wrapped
