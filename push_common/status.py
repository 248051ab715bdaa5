"""Push outcome codes and their names, taken from the constants of push_interfaces/msg/PushResult.

``STATUS_NAMES[code]`` is the constant's name without ``STATUS_``, in lower case
(``3 -> "ik_failed"``): the name collectors count failures by and data sets give skip reasons by.
"""
from __future__ import annotations

from push_interfaces.msg import PushResult

STATUS_SUCCESS = int(PushResult.STATUS_SUCCESS)
STATUS_INVALID_COMMAND = int(PushResult.STATUS_INVALID_COMMAND)
STATUS_BUSY = int(PushResult.STATUS_BUSY)
STATUS_IK_FAILED = int(PushResult.STATUS_IK_FAILED)
STATUS_OUT_OF_WORKSPACE = int(PushResult.STATUS_OUT_OF_WORKSPACE)
STATUS_BOX_OFF_TABLE = int(PushResult.STATUS_BOX_OFF_TABLE)
STATUS_EXECUTION_FAILED = int(PushResult.STATUS_EXECUTION_FAILED)
STATUS_DUPLICATE = int(PushResult.STATUS_DUPLICATE)

STATUS_NAMES: dict[int, str] = {
    int(getattr(PushResult, name)): name[len("STATUS_"):].lower()
    for name in dir(PushResult) if name.startswith("STATUS_")}


def status_name(code: int) -> str:
    """The name of ``code``, or ``status_<code>`` for a code PushResult does not define."""
    return STATUS_NAMES.get(int(code), f"status_{int(code)}")
