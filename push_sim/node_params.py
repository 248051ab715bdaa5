"""What sim_node, executor_node and collector_node add to push_common.ros_params: parameters that
are set at start-up only.

push_common.ros_params declares and reads the settings of config dataclasses. What it does not
cover is needed here:

* a config with parts that are not settings (WorldConfig's surface, pusher, noise) keeps its
  own parts (:func:`declare_parts`, which ``ros_params.declare`` now does itself);
* a setting the node reads once (the world it builds, the arm it loads) must refuse a change at
  run time, with the reason, instead of being accepted and ignored: :func:`refuse_fixed`;
* a list whose length varies (zones, patches, holes, avoided regions: 4 or 5 numbers per item,
  any number of items) is declared with push_common.ros_params.declare_list and read with
  read_list (a :class:`push_common.settings.Meta` with ``length=None``), as the settings made
  with ``any_length`` are.
"""
from __future__ import annotations

from typing import Iterable, Mapping, Optional

from rcl_interfaces.msg import SetParametersResult

from push_common.ros_params import declare


def declare_parts(node, config, prefix: str = "", skip: Iterable[str] = ()):
    """``ros_params.declare(node, config, prefix, skip)``: ``config`` with its settings as the
    parameters give them and its parts (non-setting fields) kept; ValueError or TypeError when
    the result is not valid."""
    return declare(node, config, prefix, skip)


def refuse(reason: str) -> SetParametersResult:
    return SetParametersResult(successful=False, reason=reason)


def startup_only(node, run_time: Iterable[str]) -> set[str]:
    """The parameters declared so far, less ``run_time`` and rclpy's own ``use_sim_time``."""
    return set(node.list_parameters([], 0).names) - set(run_time) - {"use_sim_time"}


def refuse_fixed(changed: Mapping, fixed: Iterable[str]) -> Optional[SetParametersResult]:
    """A refusal when ``changed`` names a start-up-only parameter, else None."""
    named = sorted(set(changed) & set(fixed))
    if named:
        return refuse(f"{', '.join(named)} can only be set at start-up")
    return None
