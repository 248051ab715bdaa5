"""Axis-aligned rectangles of the table: (x_min, x_max, y_min, y_max), metres, world frame."""
from __future__ import annotations

import math
from typing import Sequence

Region = tuple[float, float, float, float]


def check_region(region: Sequence[float], name: str = "region", error: type = ValueError) -> Region:
    """``region`` as four floats with min < max; else ``error`` naming ``name`` and the value."""
    try:
        values = tuple(float(v) for v in region)
    except (TypeError, ValueError):
        raise error(f"{name} {region!r}: expected four numbers x_min, x_max, y_min, "
                    "y_max") from None
    if len(values) != 4 or not all(math.isfinite(v) for v in values):
        raise error(f"{name} {region!r}: expected four finite numbers x_min, x_max, y_min, y_max")
    if not (values[0] < values[1] and values[2] < values[3]):
        raise error(f"{name} {region!r}: needs x_min < x_max and y_min < y_max")
    return values
