"""Simulator speed: one push from /push_command to /push_result, physics steps per second, and the
real-time factor reached with real_time_factor 0.

    python bench/bench_sim.py [--pushes 8] [--skip-ros] [--reach] [--json FILE]

* world: push_sim.world.PushWorld alone (noise off): planning time per push (push_sim.kinematics),
  physics steps per wall second and simulated / wall time while a trajectory runs;
* ros: sim_node (noise off, real_time_factor 0) and executor_node started as processes; wall time
  from publishing a PushCommand to receiving its PushResult, and simulated time elapsed on /clock
  during the push / that wall time (the real-time factor the node reached, planning and messaging
  included); the box is put back with /sim/reset_box before each push (not timed);
* --reach: the reachability map behind WorldConfig.box_workspace (fraction of the 16 face-centre
  pushes, 4 box yaws x 4 faces, that plan from the home pose, on a 5 cm grid of box centres).

The graph runs on ROS_DOMAIN_ID $PUSH_BENCH_DOMAIN_ID (default 88), away from other graphs.
"""
from __future__ import annotations

import argparse
import logging
import math
import os
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # for bench.common
from bench.common import write_json

# Pushes (s, alpha, L) of push_common.geometry: every face, through and off the centre, along
# the normal and oblique, 5 cm each.
ACTIONS = [(0.5, 0.0, 0.05), (1.5, 0.0, 0.05), (2.3, 0.0, 0.05), (3.7, 0.0, 0.05),
           (1.5, -0.6, 0.05), (0.02, 0.0, 0.05), (2.6, 0.5, 0.05), (3.98, 0.0, 0.05)]
START = (0.62, -0.25, 0.0)


def summary(values) -> str:
    v = list(values)
    return (f"median {statistics.median(v):.3f}  mean {statistics.mean(v):.3f}  "
            f"min {min(v):.3f}  max {max(v):.3f}")


def bench_world(pushes: int) -> dict:
    from push_common.world_config import NoiseConfig, WorldConfig
    from push_sim.kinematics import BaxterKinematics, plan_push
    from push_sim.world import PushWorld

    cfg = WorldConfig(noise=NoiseConfig(enabled=False))
    t0 = time.perf_counter()
    world = PushWorld(cfg)
    kin = BaxterKinematics()
    build = time.perf_counter() - t0
    names = world.arm_joint_names("right")
    plan_s, run_s, steps, sim_s = [], [], [], []
    for k in range(pushes):
        world.reset_box(START)
        _, q, _ = world.joint_state(names)
        t = time.perf_counter()
        traj = plan_push(kin, world.box_pose(), ACTIONS[k % len(ACTIONS)], q, cfg.box_size,
                         cfg.table_height)
        plan_s.append(time.perf_counter() - t)
        n0 = world.steps
        t = time.perf_counter()
        world.run_trajectory(names, traj.times, traj.positions, settle_time=2.0)
        run_s.append(time.perf_counter() - t)
        steps.append(world.steps - n0)
        sim_s.append((world.steps - n0) * cfg.time_step)
    t = time.perf_counter()
    world.step(2400)
    bare = 2400 / (time.perf_counter() - t)
    world.close()
    kin.close()
    return {"build_s": build, "plan_s": plan_s, "run_s": run_s,
            "steps_per_s": [s / r for s, r in zip(steps, run_s)],
            "rtf": [s / r for s, r in zip(sim_s, run_s)], "bare_steps_per_s": bare}


def bench_ros(pushes: int) -> dict:
    os.environ["ROS_DOMAIN_ID"] = os.environ.get("PUSH_BENCH_DOMAIN_ID", "88")
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    from rosgraph_msgs.msg import Clock

    from push_common.commands import fill_command
    from push_common.runtime import BackgroundNode
    from push_interfaces.msg import PushCommand, PushResult
    from push_interfaces.srv import ResetBox
    from push_planner.runs.launching import Launcher
    from push_sim.executor_node import QOS_RELIABLE
    from push_sim.sim_node import QOS_CLOCK

    launcher = Launcher(Path(tempfile.mkdtemp(prefix="bench_sim_")))
    client = BackgroundNode("bench_sim")
    node = client.node
    state = {"clock": None, "results": {}}
    cond = threading.Condition()

    def on_clock(msg):
        with cond:
            state["clock"] = msg.clock.sec + msg.clock.nanosec * 1e-9

    def on_result(msg):
        with cond:
            state["results"][msg.command.id] = (time.perf_counter(), msg)
            cond.notify_all()

    node.create_subscription(Clock, "/clock", on_clock, QOS_CLOCK)
    node.create_subscription(PushResult, "/push_result", on_result, QOS_RELIABLE)
    pub = node.create_publisher(PushCommand, "/push_command", QOS_RELIABLE)
    reset = node.create_client(ResetBox, "/sim/reset_box")
    out = {"push_wall_s": [], "rtf": [], "status": []}
    try:
        t0 = time.perf_counter()
        launcher.start("sim_node", params={"noise": False, "real_time_factor": 0.0})
        launcher.start("executor_node", params={"use_sim_time": True})
        deadline = time.monotonic() + 60.0
        while pub.get_subscription_count() < 1 or not reset.service_is_ready():
            if time.monotonic() > deadline:
                raise RuntimeError("sim_node / executor_node did not come up within 60 s")
            time.sleep(0.05)
        out["startup_s"] = time.perf_counter() - t0
        for k in range(pushes):
            req = ResetBox.Request()
            req.pose = list(START)
            future = reset.call_async(req)
            end = time.monotonic() + 20.0
            while not future.done() and time.monotonic() < end:
                time.sleep(0.01)
            time.sleep(0.1)  # let the reset pose reach the executor; not timed
            cmd = fill_command(PushCommand(id=k + 1), ACTIONS[k % len(ACTIONS)])
            with cond:
                clock0 = state["clock"]
            t = time.perf_counter()
            pub.publish(cmd)
            with cond:
                if not cond.wait_for(lambda cid=cmd.id: cid in state["results"], timeout=60.0):
                    raise RuntimeError(f"no result for push {cmd.id}")
                t_done, res = state["results"][cmd.id]
            wall = t_done - t
            sim = (res.header.stamp.sec + res.header.stamp.nanosec * 1e-9) - clock0
            out["push_wall_s"].append(wall)
            out["rtf"].append(sim / wall)
            out["status"].append(int(res.status))
    finally:
        launcher.stop_all()
        client.close()
    return out


def reach_map() -> None:
    from push_common.world_config import WorldConfig
    from push_sim.kinematics import BaxterKinematics, PlanningError, plan_push

    cfg = WorldConfig()
    kin = BaxterKinematics()
    xs = np.arange(0.50, 0.801, 0.05)
    ys = np.arange(-0.55, 0.051, 0.05)
    faces = [(1, 0, 0.5), (-1, 0, 0.5), (0, 1, 0.5), (0, -1, 0.5)]
    yaws = [0.0, math.pi / 4, math.pi / 2, -math.pi / 4]
    print("fraction of 16 face-centre pushes planned from the home pose; rows x, columns y (m)")
    print("        " + " ".join(f"{y:5.2f}" for y in ys))
    for x in xs:
        row = []
        for y in ys:
            ok = 0
            for th in yaws:
                for a in faces:
                    try:
                        plan_push(kin, [x, y, th], a, 0.05, cfg.right_home, cfg.box_size,
                                  cfg.table_height)
                        ok += 1
                    except PlanningError:
                        pass
            row.append(ok / (len(faces) * len(yaws)))
        print(f"x={x:.2f}  " + " ".join(f"{r:5.2f}" for r in row), flush=True)
    kin.close()


def main(argv=None) -> int:
    from push_planner.runs.launching import exit_on_sigterm
    exit_on_sigterm()  # a terminated run still stops the nodes it started
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--pushes", type=int, default=8, help="pushes per part (default 8)")
    parser.add_argument("--skip-ros", action="store_true", help="only the world part")
    parser.add_argument("--reach", action="store_true", help="print the reachability map only")
    parser.add_argument("--json", type=Path, help="also write the numbers to this file")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    if args.pushes < 1:
        parser.error("--pushes must be >= 1")
    if args.reach:
        reach_map()
        return 0
    results = {"world": bench_world(args.pushes)}
    w = results["world"]
    print(f"world (PushWorld + BaxterKinematics, noise off, {args.pushes} pushes)")
    print(f"  build world + kinematics   {w['build_s']:.2f} s")
    print(f"  plan one push (IK)         {summary(w['plan_s'])} s")
    print(f"  run one push (physics)     {summary(w['run_s'])} s")
    print(f"  steps per second, pushing  {summary(w['steps_per_s'])}")
    print(f"  steps per second, idle     {w['bare_steps_per_s']:.0f}")
    print(f"  real-time factor, pushing  {summary(w['rtf'])}")
    if not args.skip_ros:
        results["ros"] = bench_ros(args.pushes)
        r = results["ros"]
        print(f"ros (sim_node real_time_factor 0 + executor_node, {args.pushes} pushes)")
        print(f"  start-up until serving     {r['startup_s']:.2f} s")
        print(f"  command -> result (wall)   {summary(r['push_wall_s'])} s")
        print(f"  real-time factor reached   {summary(r['rtf'])}")
        print(f"  statuses                   {r['status']}")
    if args.json:
        write_json(args.json, results)
    return 0


if __name__ == "__main__":
    sys.exit(main())
