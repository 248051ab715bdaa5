"""ROS parameters from config dataclasses (push_common.settings): declared, read and validated in
one place.

A node declares every setting of each of its configs with :func:`declare` (one ROS parameter per
field; its description and range come from the field's metadata) and rebuilds a config from its
parameters with :func:`read`. A parameter change is validated whole before any of it is applied::

    def _on_set_parameters(self, params):
        changed = changes(params)
        try:
            planner = read(self, MPPIConfig, changed)      # every config the change touches
            tuning = read(self, NodeSettings, changed)
        except (TypeError, ValueError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        ...apply planner and tuning...

so a refused change leaves the node as it was.
"""
from __future__ import annotations

import dataclasses
from typing import Any, Iterable, Mapping, Optional

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

from push_common.settings import Meta, check_value, meta_of, settings_of


def to_ros(value, meta: Meta):
    """A setting's value as a ROS parameter value (None -> its stand-in, tuples -> lists)."""
    if value is None:
        return meta.none_as
    if meta.kind == "floats":
        return [float(v) for v in value]
    if meta.kind == "strs":
        return [str(v) for v in value]
    return value


def from_ros(name: str, value, meta: Meta):
    """A ROS parameter value as the setting's value, validated (ValueError/TypeError naming it)."""
    if meta.none_as is not None and not isinstance(value, (list, tuple)) \
            and type(value) is type(meta.none_as) and value == meta.none_as:
        return None
    if meta.kind == "floats" and meta.length is None and value is None:
        return ()   # a list of any length set to [] arrives unset
    if meta.kind in ("floats", "strs") and value is not None \
            and not isinstance(value, (str, bytes)):
        value = list(value)
    return check_value(name, value, meta)


def descriptor(meta: Meta) -> ParameterDescriptor:
    """The ROS descriptor of a setting: its description with the range, and the range itself
    where ROS can hold it (both ends given, closed, no None stand-in outside it)."""
    rng = meta.range_text()
    desc = ParameterDescriptor(description=meta.doc + (f" ({rng})" if rng else ""),
                               read_only=meta.read_only)
    if meta.choices is not None:
        desc.additional_constraints = "one of " + ", ".join(meta.choices)
    if meta.lo is None or meta.hi is None or meta.lo_open or meta.none_as is not None:
        return desc
    if meta.kind == "int":
        desc.integer_range = [IntegerRange(from_value=int(meta.lo), to_value=int(meta.hi),
                                           step=1)]
    elif meta.kind == "float":
        desc.floating_point_range = [FloatingPointRange(from_value=float(meta.lo),
                                                        to_value=float(meta.hi), step=0.0)]
    return desc


def declare(node, config, prefix: str = "", skip: Iterable[str] = ()):
    """Declare one parameter ``prefix + field`` per setting of ``config`` (a config instance,
    whose values are the defaults, or a class, whose defaults are). Returns the config built
    from the declared values (a parameter file or command line may have set them); raises
    ValueError/TypeError with the reason when they are not valid."""
    instance = config() if isinstance(config, type) else config
    skipped = set(skip)
    for f, meta in settings_of(instance):
        if f.name in skipped:
            continue
        if meta.kind == "floats" and meta.length is None:
            declare_list(node, prefix + f.name, getattr(instance, f.name), meta)
        else:
            node.declare_parameter(prefix + f.name, to_ros(getattr(instance, f.name), meta),
                                   descriptor(meta))
    return read(node, type(instance), prefix=prefix, base=instance, skip=skipped)


def declare_list(node, name: str, value, meta: Meta) -> None:
    """Declare ``name``, a double array of any length (``meta.length`` None), at ``value``:
    ``[]`` has no ROS type, so an empty list is declared unset and dynamically typed (and
    :func:`from_ros` reads it back as ``()``)."""
    desc = descriptor(meta)
    desc.dynamic_typing = True
    node.declare_parameter(name, to_ros(tuple(value), meta) or None, desc)


def read_list(node, name: str, meta: Meta, changed: Optional[Mapping[str, Any]] = None) -> tuple:
    """The list ``name`` (with ``changed`` applied first) as a tuple of floats.
    ValueError/TypeError naming it."""
    changed = changed or {}
    value = changed[name] if name in changed else node.get_parameter(name).value
    return from_ros(name, value, meta)


def changes(params) -> dict[str, Any]:
    """{name: value} of a parameter callback's list of rclpy Parameters."""
    return {p.name: p.value for p in params}


def read(node, cls, changed: Optional[Mapping[str, Any]] = None, prefix: str = "",
         base=None, skip: Iterable[str] = ()):
    """``cls`` built from the node's current parameters, with ``changed`` (name -> new ROS
    value) applied first; fields in ``skip`` (not declared) and fields that are not settings
    (nested configs) come from ``base``, or from the defaults when it is None.
    Raises ValueError/TypeError naming the parameter and its value."""
    changed = changed or {}
    skipped = set(skip)
    kwargs = {}
    if base is not None:  # the parts that are not settings (nested configs) come from base
        kwargs = {f.name: getattr(base, f.name) for f in dataclasses.fields(cls)
                  if f.init and meta_of(f) is None}
    for f, meta in settings_of(cls):
        if f.name in skipped:
            if base is not None:
                kwargs[f.name] = getattr(base, f.name)
            continue
        name = prefix + f.name
        value = changed[name] if name in changed else node.get_parameter(name).value
        kwargs[f.name] = from_ros(name, value, meta)
    return cls(**kwargs)


def names(cls, prefix: str = "") -> list[str]:
    """The parameter names of ``cls``'s settings."""
    return [prefix + f.name for f, _ in settings_of(cls)]



def replace_from(config, changed: Mapping[str, Any], prefix: str = ""):
    """``config`` with the settings named in ``changed`` replaced (validated by the class)."""
    updates = {}
    for f, meta in settings_of(config):
        if prefix + f.name in changed:
            updates[f.name] = from_ros(prefix + f.name, changed[prefix + f.name], meta)
    return dataclasses.replace(config, **updates) if updates else config
