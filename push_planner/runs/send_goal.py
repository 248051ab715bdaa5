"""Send one goal to a running mppi_node and wait for its final status (used by scripts/plan.sh).

    python -m push_planner.runs.send_goal X Y THETA [--timeout S]

Prints the final PlannerStatus and exits 0 when the goal was reached, 1 when the planner stopped
otherwise (push budget used up, goal refused, failure) or timed out, 2 on bad usage.
"""
from __future__ import annotations

import argparse
import math
import sys

from push_planner.runs.episodes import EpisodeClient, weighted_cost


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="send_goal", description=__doc__.split("\n\n")[0])
    p.add_argument("x", type=float)
    p.add_argument("y", type=float)
    p.add_argument("theta", type=float)
    p.add_argument("--timeout", type=float, default=600.0, help="seconds to wait (default 600)")
    args = p.parse_args(argv)
    goal = (args.x, args.y, args.theta)
    if not all(math.isfinite(v) for v in goal):
        print("send_goal: the goal must be finite", file=sys.stderr)
        return 2
    with EpisodeClient("send_goal") as client:
        try:
            start = client.pose(timeout=30.0)
            ep = client.run(start, goal, timeout=args.timeout, reset=False, executor=None)
        except TimeoutError as exc:
            print(f"send_goal: {exc}", file=sys.stderr)
            return 1
    print(f"{ep.final_phase}: {ep.message}")
    print(f"pushes {ep.pushes} (commands answered {ep.attempts}); cost "
          f"{weighted_cost(ep.poses[0], goal):.4f} -> {weighted_cost(ep.poses[-1], goal):.4f}; "
          f"final pose {[round(v, 4) for v in ep.poses[-1]]}")
    return 0 if ep.reached else 1


if __name__ == "__main__":
    sys.exit(main())
