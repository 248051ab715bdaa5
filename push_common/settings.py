"""Configuration as data: a dataclass field that carries its description and its range (pure).

Every config of the system (MPPI, the path optimiser, the worlds, the nodes) declares its fields
with :func:`setting`. The field's metadata is then the one place its meaning and its valid values
are written: :func:`check_settings` validates an instance against it, and
``push_common.ros_params`` declares the ROS parameters of a node from it (description, range,
choices) and validates a parameter change before it is applied.

A setting's kind follows its default: ``bool``, ``int``, ``float``, ``str``, or a tuple of numbers
(a ROS double array, ``length`` entries); ``kind="strs"`` makes a tuple of strings (a ROS string
array). A setting whose default is ``None`` gives its ROS
stand-in in ``none_as`` (ROS parameters cannot be None) and its kind in ``kind``.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any, Optional, Sequence

_KEY = "setting"
KINDS = ("bool", "int", "float", "str", "floats", "strs")


@dataclasses.dataclass(frozen=True)
class Meta:
    """What a setting is: its description, kind and valid values."""

    doc: str
    kind: str
    lo: Optional[float] = None          # inclusive bounds of a number (of each entry of floats)
    hi: Optional[float] = None
    lo_open: bool = False               # lo itself is not allowed (a value must be > lo)
    choices: Optional[tuple] = None     # the allowed values of a str
    length: Optional[int] = None        # entries of a floats setting
    none_as: Any = None                 # the ROS stand-in for None (None: never None)
    read_only: bool = False             # set at start only (a ROS read-only parameter)

    def range_text(self) -> str:
        parts = []
        if self.choices is not None:
            parts.append("one of " + ", ".join(repr(c) for c in self.choices))
        if self.lo is not None or self.hi is not None:
            lo = "-inf" if self.lo is None else _number_text(self.lo)
            hi = "inf" if self.hi is None else _number_text(self.hi)
            parts.append(f"{'(' if self.lo_open else '['}{lo}, {hi}]")
        if self.length is not None:
            parts.append(f"{self.length} entries")
        if self.none_as is not None:
            parts.append(f"{self.none_as!r}: none")
        if self.read_only:
            parts.append("read-only")
        return "; ".join(parts)


def _number_text(v: float) -> str:
    return str(int(v)) if float(v).is_integer() and abs(v) < 2**63 else f"{v:g}"


def _kind_of(default) -> str:
    if isinstance(default, bool):
        return "bool"
    if isinstance(default, int):
        return "int"
    if isinstance(default, float):
        return "float"
    if isinstance(default, str):
        return "str"
    if isinstance(default, (tuple, list)):
        return "floats"
    raise TypeError(f"a setting's default must be bool, int, float, str or a tuple of numbers, "
                    f"got {default!r}")


def setting(default, doc: str, *, lo: Optional[float] = None, hi: Optional[float] = None,
            lo_open: bool = False, choices: Optional[Sequence] = None,
            length: Optional[int] = None, none_as: Any = None, kind: Optional[str] = None,
            read_only: bool = False, any_length: bool = False):
    """A dataclass field with its description and range in the metadata (see module docstring).

    Tuple defaults are frozen to tuples; ``length`` defaults to the default's length, unless
    ``any_length`` (a list of any length, ``[]`` included: ROS declares it dynamically typed).
    """
    if default is None:
        if none_as is None or kind is None:
            raise TypeError("a setting with default None needs none_as and kind")
    kind = kind or _kind_of(default)
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    if kind == "floats":
        default = None if default is None else tuple(float(v) for v in default)
        if any_length:
            length = None
        elif length is None and default is not None:
            length = len(default)
    if kind == "strs":
        default = tuple(str(v) for v in default)
    meta = Meta(doc=doc, kind=kind, lo=lo, hi=hi, lo_open=lo_open,
                choices=None if choices is None else tuple(choices), length=length,
                none_as=none_as, read_only=read_only)
    return dataclasses.field(default=default, metadata={_KEY: meta})


def meta_of(f: dataclasses.Field) -> Optional[Meta]:
    return f.metadata.get(_KEY)


def settings_of(cls_or_obj) -> list[tuple[dataclasses.Field, Meta]]:
    """The fields of a config class (or instance) declared with :func:`setting`, in order."""
    return [(f, meta_of(f)) for f in dataclasses.fields(cls_or_obj) if meta_of(f) is not None]


def check_value(name: str, value, meta: Meta):
    """``value`` converted to the setting's kind, or ValueError/TypeError naming it."""
    if value is None:
        if meta.none_as is None:
            raise TypeError(f"{name} must not be None")
        return None
    if meta.kind == "bool":
        if not isinstance(value, bool):
            raise TypeError(f"{name} must be true or false, got {value!r}")
        return value
    if meta.kind == "str":
        if not isinstance(value, str):
            raise TypeError(f"{name} must be a string, got {value!r}")
        if meta.choices is not None and value not in meta.choices:
            raise ValueError(f"{name} must be one of {meta.choices}, got {value!r}")
        return value
    if meta.kind == "strs":
        if isinstance(value, (str, bytes)) or not all(isinstance(v, str) for v in value):
            raise TypeError(f"{name} must be a sequence of strings, got {value!r}")
        values = tuple(value)
        if meta.choices is not None and any(v not in meta.choices for v in values):
            raise ValueError(f"{name} entries must be in {meta.choices}, got {value!r}")
        if meta.length is not None and len(values) != meta.length:
            raise ValueError(f"{name} must have {meta.length} entries, got {value!r}")
        return values
    if meta.kind == "floats":
        try:
            values = tuple(float(v) for v in value)
        except (TypeError, ValueError):
            raise TypeError(f"{name} must be a sequence of numbers, got {value!r}") from None
        if isinstance(value, (str, bytes)) or any(isinstance(v, bool) for v in value):
            raise TypeError(f"{name} must be a sequence of numbers, got {value!r}")
        if meta.length is not None and len(values) != meta.length:
            raise ValueError(f"{name} must have {meta.length} entries, got {value!r}")
        for v in values:
            _check_number(name, v, meta, value)
        return values
    if isinstance(value, bool) or not _is_number(value):
        raise TypeError(f"{name} must be {'an int' if meta.kind == 'int' else 'a number'}, "
                        f"got {value!r}")
    if meta.kind == "int":
        if float(value) != int(value):
            raise TypeError(f"{name} must be an int, got {value!r}")
        value = int(value)
    else:
        value = float(value)
    _check_number(name, value, meta, value)
    return value


def _is_number(value) -> bool:
    try:
        float(value)
    except (TypeError, ValueError):
        return False
    return not isinstance(value, (str, bytes))


def _check_number(name: str, v: float, meta: Meta, shown) -> None:
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {shown!r}")
    if meta.lo is not None and (v < meta.lo or (meta.lo_open and v == meta.lo)):
        raise ValueError(f"{name} must be {'>' if meta.lo_open else '>='} {meta.lo:g}, "
                         f"got {shown!r}")
    if meta.hi is not None and v > meta.hi:
        raise ValueError(f"{name} must be <= {meta.hi:g}, got {shown!r}")


def check_settings(obj):
    """Validate and normalise every setting of ``obj`` in place (tuples, ints, floats); raise
    ValueError/TypeError naming the first bad field and its value; return ``obj``.

    Works on frozen dataclasses too (it sets through ``object.__setattr__``, as their
    ``__post_init__`` may).
    """
    for f, meta in settings_of(obj):
        value = check_value(f.name, getattr(obj, f.name), meta)
        object.__setattr__(obj, f.name, value)
    return obj


def describe(cls_or_obj) -> list[dict]:
    """One row per setting: name, kind, default, range, description (for docs and --help)."""
    rows = []
    for f, meta in settings_of(cls_or_obj):
        default = f.default if f.default is not dataclasses.MISSING else None
        rows.append({"name": f.name, "kind": meta.kind, "default": default,
                     "range": meta.range_text(), "doc": meta.doc})
    return rows
