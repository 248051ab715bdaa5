"""Repair the CMake exports that the ROS 2 Jazzy PyPI wheels ship.

Why: the wheels were built on a manylinux image, and their exported CMake targets
(``share/*/cmake/export_*__rosidl_generator_pyExport.cmake``) name that image's include
directories, ``/opt/python/cp311-cp311/include/python3.11`` and its numpy include folder.
Building any interface package against them (our push_interfaces) then stops with
``Imported target "..." includes non-existent path``. We replace the two paths by this
interpreter's own include folder and ``numpy.get_include()``.

Idempotent: files that no longer contain the foreign paths are left untouched, so a second run
changes nothing. Usage: ``python scripts/fix_ros_wheel_cmake.py PREFIX`` (the venv).
"""
import re
import sys
import sysconfig
from pathlib import Path

import numpy

# /opt/python/cp311-cp311/include/python3.11 and
# /opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include
FOREIGN_PYTHON_INCLUDE = re.compile(r"/opt/python/cp3\d+-cp3\d+/include/python3\.\d+")
FOREIGN_NUMPY_INCLUDE = re.compile(
    r"/opt/python/cp3\d+-cp3\d+/lib/python3\.\d+/site-packages/numpy/(?:_core|core)/include")


def fix_prefix(prefix: Path) -> int:
    """Rewrite every affected export file under ``prefix/share``; return how many changed."""
    python_include = sysconfig.get_paths()["include"]
    numpy_include = numpy.get_include()
    changed = 0
    for path in sorted(prefix.glob("share/*/cmake/export_*Export*.cmake")):
        text = path.read_text()
        new = FOREIGN_NUMPY_INCLUDE.sub(numpy_include, text)
        new = FOREIGN_PYTHON_INCLUDE.sub(python_include, new)
        if new != text:
            tmp = path.with_suffix(path.suffix + ".tmp")
            tmp.write_text(new)
            tmp.replace(path)
            changed += 1
    return changed


def main() -> int:
    if len(sys.argv) != 2:
        print("usage: fix_ros_wheel_cmake.py PREFIX", file=sys.stderr)
        return 2
    prefix = Path(sys.argv[1])
    if not (prefix / "share").is_dir():
        print(f"fix_ros_wheel_cmake: {prefix}/share does not exist", file=sys.stderr)
        return 2
    n = fix_prefix(prefix)
    if n:
        print(f"fix_ros_wheel_cmake: repaired {n} CMake export files under {prefix}/share")
    return 0


if __name__ == "__main__":
    sys.exit(main())
