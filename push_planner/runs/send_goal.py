"""Send one goal to a running mppi_node's /push_box action and wait for its result (used by
scripts/plan.sh).

    python -m push_planner.runs.send_goal X Y THETA [--plan-waypoints] [--budget N]
        [--position-tolerance M] [--angle-tolerance RAD] [--timeout S]

Prints a line per push (the action's feedback) and the result; exits 0 when the goal was
reached, 1 when it ended otherwise (rejected, push budget used up, box lost, failure) or timed
out (the goal is then cancelled), 2 on bad usage.
"""
from __future__ import annotations

import argparse
import math
import sys

from push_planner.runs.episodes import EpisodeClient, push_box_goal


def feedback_line(fb) -> str:
    """One line of PushBox feedback."""
    sigma = ("-" if not math.isfinite(fb.last_uncertainty)
             else f"{fb.last_uncertainty * 1e3:.1f} mm")
    return (f"  {fb.phase}: pushes {fb.pushes_sent}, cost {fb.cost:.4f}, "
            f"{fb.distance_to_go * 1e3:.0f} mm and {math.degrees(fb.yaw_to_go):.0f} deg to go, "
            f"sigma-hat {sigma}, model {fb.model}")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="send_goal", description=__doc__.split("\n\n")[0])
    p.add_argument("x", type=float)
    p.add_argument("y", type=float)
    p.add_argument("theta", type=float)
    p.add_argument("--plan-waypoints", action="store_true",
                   help="ask path_optimizer_node (Algorithm 2) for waypoints and follow them")
    p.add_argument("--budget", type=int, default=0, help="push budget (0: the node's)")
    p.add_argument("--position-tolerance", type=float, default=0.0, help="m (0: the node's)")
    p.add_argument("--angle-tolerance", type=float, default=0.0, help="rad (0: the node's)")
    p.add_argument("--timeout", type=float, default=600.0, help="seconds to wait (default 600)")
    args = p.parse_args(argv)
    goal = (args.x, args.y, args.theta)
    if not all(math.isfinite(v) for v in goal):
        print("send_goal: the goal must be finite", file=sys.stderr)
        return 2
    with EpisodeClient("send_goal") as client:
        if not client.action.wait_for_server(timeout_sec=30.0):
            print("send_goal: no /push_box action server within 30 s (is mppi_node running?)",
                  file=sys.stderr)
            return 1
        last = []

        def on_feedback(fb):
            # one line per push answered and per change of phase
            key = (fb.phase, fb.pushes_sent)
            if not last or last[-1] != key:
                last.append(key)
                print(feedback_line(fb), flush=True)
        request = push_box_goal(goal, client.node.get_clock().now().to_msg(),
                                plan_waypoints=args.plan_waypoints, push_budget=args.budget,
                                position_tolerance=args.position_tolerance,
                                angle_tolerance=args.angle_tolerance)
        try:
            result = client.send(request, args.timeout, feedback=on_feedback)
        except TimeoutError as exc:
            print(f"send_goal: {exc}", file=sys.stderr)
            return 1
    if result is None:
        print("rejected: mppi_node says why on /planner/status and in its log")
        return 1
    print(f"{result.outcome}: {result.message}")
    print(f"pushes {result.pushes_sent} sent, {result.pushes_succeeded} succeeded; final pose "
          f"{[round(v, 4) for v in result.final_pose]}; position error "
          f"{result.position_error * 1e3:.1f} mm, yaw error "
          f"{math.degrees(result.yaw_error):.1f} deg")
    return 0 if result.outcome == result.OUTCOME_REACHED else 1


if __name__ == "__main__":
    sys.exit(main())
