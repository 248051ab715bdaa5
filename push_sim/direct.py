"""Random pushes in a world without the ROS graph (pybullet, no rclpy): for benchmarks.

The same decisions as collector_node (push_sim.collection.CollectionPlan: pushes, resets), the
same push planning as executor_node (push_sim.kinematics.plan_push with Baxter's IK or the
planar world's gantry), the same world (push_sim.world.PushWorld, one ``begin_push`` per push).
What it leaves out is the graph: no DDS, no bags, no timing of messages. Benchmarks that need
many pushes fast (bench/bench_world_models.py, bench/bench_zones.py) use it; the data of the
experiments and the demo goes through the graph into bags.

Arrays: N rows; states, next_states [N, 3] (world frame); actions [N, 3] (s, alpha, L) in the
box frame (push_common.geometry).
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Optional

import numpy as np

from push_common.world_config import PushPlanConfig
from push_sim import gantry, kinematics
from push_sim.collection import (
    RESET_AFTER,
    STATUS_BOX_OFF_TABLE,
    STATUS_IK_FAILED,
    STATUS_OUT_OF_WORKSPACE,
    STATUS_SUCCESS,
    CollectionPlan,
)
from push_sim.kinematics import BaxterKinematics, PlanningError, Workspace, plan_push
from push_sim.world import PushWorld


def kinematics_for(world: PushWorld):
    """(kinematics, workspace) the executor would use in ``world``: Baxter's right arm, or the
    planar world's gantry (push_sim.gantry). Close the kinematics when done."""
    cfg = world.config
    if cfg.name == "planar":
        t = cfg.table_rectangle
        lim = gantry.joint_limits(t.x, t.y, cfg.table_height)
        return (gantry.GantryKinematics(lim, cfg.pusher),
                Workspace(lim["pusher_x"], lim["pusher_y"], lim["pusher_z"]))
    return BaxterKinematics(), Workspace()


def plan_config_for(world: PushWorld, push_speed: Optional[float] = None) -> PushPlanConfig:
    """The executor's default PushPlanConfig in ``world`` (the gantry moves faster between
    pushes), with ``push_speed`` if given."""
    plan = PushPlanConfig()
    if world.config.name == "planar":
        plan = replace(plan, **gantry.PLAN_SPEEDS)
    if push_speed is not None:
        plan = replace(plan, push_speed=float(push_speed))
    return plan


@dataclass
class DirectData:
    """Successful pushes (N rows) and the count of failed ones by status."""

    states: np.ndarray
    actions: np.ndarray
    next_states: np.ndarray
    failures: dict

    @property
    def push_length(self) -> np.ndarray:
        """[N] m, the actions' L."""
        return self.actions[:, 2]


def push_once(world: PushWorld, kin, workspace: Workspace, action, plan: PushPlanConfig,
              settle_time: float = 2.0) -> tuple[int, np.ndarray]:
    """One push ``action`` [3] (s, alpha, L) from where the box is: (PushResult status, box
    pose after)."""
    names = world.arm_joint_names()
    _, q, _ = world.joint_state(names)
    try:
        traj = plan_push(kin, world.box_pose(), action, q, world.config.box_size,
                         world.config.table_height, plan, workspace)
    except PlanningError as exc:
        status = (STATUS_OUT_OF_WORKSPACE if exc.status == kinematics.STATUS_OUT_OF_WORKSPACE
                  else STATUS_IK_FAILED)
        return status, world.box_pose()
    world.begin_push()
    out = world.run_trajectory(names, traj.times, traj.positions, settle_time=settle_time)
    if not out.box_on_table:
        return STATUS_BOX_OFF_TABLE, world.box_pose()
    return STATUS_SUCCESS, world.box_pose()


def collect(world: PushWorld, plan: CollectionPlan, push_plan: Optional[PushPlanConfig] = None,
            max_consecutive_failures: int = 50) -> DirectData:
    """Carry out ``plan`` (a CollectionPlan) in ``world`` until it has its pushes."""
    kin, ws = kinematics_for(world)
    push_plan = push_plan or plan_config_for(world)
    rows = []
    reason: Optional[str] = "start"
    try:
        while not plan.done:
            pose = world.box_pose()
            reason = reason or plan.reset_reason(pose)
            action = None if reason else plan.next_action(pose)
            if reason is None and action is None:
                reason = "no_feasible_push"
            if reason:
                world.reset_box(plan.reset_pose())
                plan.reset_done(reason)
                reason = None
                continue
            before = world.box_pose()
            status, after = push_once(world, kin, ws, action, push_plan)
            reason = plan.record_result(status == STATUS_SUCCESS, status)
            if status == STATUS_SUCCESS:
                rows.append((before, action, after))
            elif plan.stats.consecutive_failures >= max_consecutive_failures:
                raise RuntimeError(f"{max_consecutive_failures} failed pushes in a row: "
                                   f"{dict(plan.stats.failures)}")
            if reason is None and status != STATUS_SUCCESS and status not in RESET_AFTER:
                reason = "failed"
    finally:
        kin.close()
    states, actions, nexts = (np.array([r[k] for r in rows]).reshape(-1, 3) for k in range(3))
    return DirectData(states, actions, nexts, dict(plan.stats.failures))
