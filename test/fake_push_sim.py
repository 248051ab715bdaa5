"""A stand-in for sim_node + executor_node with the same interfaces, for the collector's tests:
/sim/reset_box (ResetBox), /push_command -> /push_result, /box/pose at 20 Hz.

The box moves 0.8 push_length along the push direction and turns by (0.5 - contact) * 0.2 rad;
every 7th command fails with STATUS_IK_FAILED (box untouched) and a push that would take the box
centre off the table x [0.35, 1.15], y [-0.80, 0.40] reports STATUS_BOX_OFF_TABLE.
Run: python test/fake_push_sim.py [--push-time SECONDS]  (each result comes that long after its
command; default 0, at once)
"""
from __future__ import annotations

import argparse
import math

import rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from push_interfaces.msg import PushCommand, PushResult
from push_interfaces.srv import ResetBox

QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
TABLE = (0.35, 1.15, -0.80, 0.40)


class FakeSim(Node):
    def __init__(self, push_time: float = 0.0):
        super().__init__("fake_sim")
        self.push_time = push_time
        self.pose = [0.62, -0.25, 0.0]
        self.commands = 0
        self.results = self.create_publisher(PushResult, "/push_result", QOS)
        self.poses = self.create_publisher(PoseStamped, "/box/pose", QOS)
        self.create_subscription(PushCommand, "/push_command", self.on_command, QOS)
        self.create_service(ResetBox, "/sim/reset_box", self.on_reset)
        self.create_timer(0.05, self.publish_pose)

    def publish_pose(self):
        m = PoseStamped()
        m.header.stamp = self.get_clock().now().to_msg()
        m.header.frame_id = "world"
        m.pose.position.x, m.pose.position.y = self.pose[0], self.pose[1]
        m.pose.orientation.z, m.pose.orientation.w = (math.sin(self.pose[2] / 2),
                                                      math.cos(self.pose[2] / 2))
        self.poses.publish(m)

    def on_reset(self, request, response):
        self.pose = [float(v) for v in request.pose]
        response.success, response.message, response.pose = True, "", list(self.pose)
        return response

    def on_command(self, cmd: PushCommand):
        self.commands += 1
        r = PushResult()
        r.header.frame_id = "world"
        r.command = cmd
        r.pose_before = list(self.pose)
        if self.commands % 7 == 0:
            r.success, r.status, r.message = False, PushResult.STATUS_IK_FAILED, "fake IK failure"
        else:
            x, y, th = self.pose
            n = math.hypot(cmd.direction_x, cmd.direction_y)
            dx, dy = cmd.direction_x / n, cmd.direction_y / n
            step = 0.8 * cmd.push_length
            wx, wy = math.cos(th) * dx - math.sin(th) * dy, math.sin(th) * dx + math.cos(th) * dy
            nth = math.atan2(math.sin(th + (0.5 - cmd.contact) * 0.2),
                             math.cos(th + (0.5 - cmd.contact) * 0.2))
            self.pose = [x + step * wx, y + step * wy, nth]
            on_table = TABLE[0] <= self.pose[0] <= TABLE[1] and TABLE[2] <= self.pose[1] <= TABLE[3]
            r.success = on_table
            r.status = PushResult.STATUS_SUCCESS if on_table else PushResult.STATUS_BOX_OFF_TABLE
        r.pose_after = list(self.pose)
        if self.push_time <= 0:
            r.header.stamp = self.get_clock().now().to_msg()
            self.results.publish(r)
            return

        def answer():
            self.destroy_timer(timer)
            r.header.stamp = self.get_clock().now().to_msg()
            self.results.publish(r)
        timer = self.create_timer(self.push_time, answer)


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--push-time", type=float, default=0.0)
    args, ros_args = p.parse_known_args()
    rclpy.init(args=ros_args)
    node = FakeSim(args.push_time)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
