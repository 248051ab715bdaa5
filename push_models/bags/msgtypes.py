"""Message types of the bags: rosbags typestores that know the project's interfaces (pure).

rosbags' Jazzy typestore knows the common interfaces; the ``push_interfaces`` types are read from
the *installed* ``.msg`` files (``ament_index_python``: ``share/push_interfaces/msg``) and
registered with :func:`rosbags.typesys.get_types_from_msg`, so every bag written carries the exact
message definitions (MCAP schema ``ros2msg`` text and the RIHS01 type hash, equal to the one
rosidl generates) and ``ros2 bag``, Foxglove and the ``mcap`` readers decode it.

A bag is decoded from its *own* embedded definitions first (:func:`reader_typestore`), so a bag
stays readable where ``push_interfaces`` is not installed or has changed since.
"""
from __future__ import annotations

from pathlib import Path
from typing import Iterable, Iterator, Sequence

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from push_models.bags.errors import BagError

#: Packages whose message types are always registered from their installed .msg files.
PROJECT_MSG_PACKAGES = ("push_interfaces",)
_SEPARATOR = "=" * 80


def _split_msgtype(msgtype: str) -> tuple[str, str, str]:
    parts = msgtype.split("/")
    if len(parts) == 2:  # "pkg/Name" (the ROS 1 / rosbag2 msgdef spelling)
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3 or not all(parts):
        raise BagError(f"message type {msgtype!r} is not of the form 'package/msg/Name'")
    return parts[0], parts[1], parts[2]


def _share_directory(pkg: str, what: str) -> Path:
    """The installed share/ folder of ``pkg``; BagError naming ``what`` needed it."""
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

    try:
        return Path(get_package_share_directory(pkg))
    except (PackageNotFoundError, ValueError, LookupError) as exc:
        raise BagError(f"package {pkg!r}{what} is not installed in AMENT_PREFIX_PATH ({exc}); "
                       f"run scripts/setup.sh and source scripts/env.sh") from None


def installed_msg_file(msgtype: str) -> Path:
    """The installed ``.msg`` file of ``msgtype`` ("pkg/msg/Name"), via the ament index."""
    pkg, kind, name = _split_msgtype(msgtype)
    path = _share_directory(pkg, f" of type {msgtype!r}") / kind / f"{name}.msg"
    if not path.is_file():
        raise BagError(f"{path} does not exist: {msgtype!r} is not an installed message type")
    return path


def _field_types(parsetree) -> Iterator[str]:
    """Names of the message types a parse tree's fields refer to."""
    _consts, fields = parsetree
    for _name, desc in fields:
        while desc[0].name in ("ARRAY", "SEQUENCE"):
            desc = desc[1][0]
        if desc[0].name == "NAME":
            yield desc[1]


def register_installed_types(typestore: Typestore, msgtypes: Iterable[str]) -> list[str]:
    """Register ``msgtypes`` and every type they use from their installed ``.msg`` files.

    Types the typestore already has are left alone. Returns the names registered.
    Raises BagError when a type (or one it uses) is not installed.
    """
    todo = [t for t in msgtypes if t not in typestore.fielddefs]
    found: dict = {}
    while todo:
        msgtype = todo.pop()
        if msgtype in found or msgtype in typestore.fielddefs:
            continue
        types = get_types_from_msg(installed_msg_file(msgtype).read_text(), msgtype)
        found.update(types)
        for tree in types.values():
            todo.extend(t for t in _field_types(tree)
                        if t not in found and t not in typestore.fielddefs)
    if found:
        typestore.register(found)
    return sorted(found)


def project_msgtypes(packages: Sequence[str] = PROJECT_MSG_PACKAGES) -> list[str]:
    """Every message type of the installed project packages ('push_interfaces/msg/...')."""
    names = []
    for pkg in packages:
        msg_dir = _share_directory(pkg, "") / "msg"
        names += [f"{pkg}/msg/{p.stem}" for p in sorted(msg_dir.glob("*.msg"))]
    return names


def project_typestore(extra_msgtypes: Iterable[str] = ()) -> Typestore:
    """rosbags' ROS 2 Jazzy typestore plus the installed project types and ``extra_msgtypes``."""
    store = get_typestore(Stores.ROS2_JAZZY)
    register_installed_types(store, list(project_msgtypes()) + list(extra_msgtypes))
    return store


def types_from_msgdef(msgtype: str, msgdef: str) -> dict:
    """Parse a rosbag2 ``ros2msg`` definition (the type's text, then ``MSG: pkg/Name`` sections)."""
    types: dict = {}
    name = msgtype
    lines: list[str] = []
    for line in msgdef.splitlines() + [_SEPARATOR]:
        if line.strip() == _SEPARATOR:
            if name is not None:
                types.update(get_types_from_msg("\n".join(lines), name))
            name, lines = None, []
        elif name is None and line.startswith("MSG: "):
            pkg, kind, short = _split_msgtype(line[5:].strip())
            name = f"{pkg}/{kind}/{short}"
        else:
            lines.append(line)
    return types


def reader_typestore(connections: Iterable[tuple[str, str]]) -> tuple[Typestore, list[str]]:
    """A typestore that decodes a bag: its embedded definitions first, installed ones for the rest.

    Args:
        connections: (msgtype, msgdef text) per topic; msgdef may be empty.
    Returns:
        the typestore and a list of notes (definitions that could not be used).
    """
    connections = list(connections)
    store = get_typestore(Stores.ROS2_JAZZY)
    notes = []
    for msgtype, msgdef in connections:
        if msgtype in store.fielddefs or not msgdef:
            continue
        try:
            store.register(types_from_msgdef(msgtype, msgdef))
        except Exception as exc:  # noqa: BLE001 - rosbags raises many types for a bad definition
            notes.append(f"embedded definition of {msgtype} not usable: {exc}")
    try:
        register_installed_types(store, project_msgtypes())
    except BagError as exc:
        notes.append(str(exc))
    except Exception as exc:  # noqa: BLE001 - an installed type conflicting with the bag's own
        notes.append(f"installed project types not registered: {exc}")
    for msgtype, _ in connections:
        if msgtype not in store.fielddefs:
            try:
                register_installed_types(store, [msgtype])
            except BagError as exc:
                notes.append(str(exc))
    return store, notes
