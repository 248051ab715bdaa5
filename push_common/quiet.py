"""Keep C libraries' output (pybullet's banner, its URDF importer's warnings) off the terminal.

pybullet prints with C ``printf``, below Python's ``sys.stdout``, so redirecting ``sys.stdout``
does not catch it. :func:`c_output_to` points the process's file descriptors 1 and 2 at a log
file for the duration of a block and flushes C's stdio buffers on both sides of the switch (a
pipe's output is block-buffered, and what was buffered inside the block would otherwise reach
the terminal after it).

:func:`quiet_c` is that redirect to ``pybullet.log`` in the ROS log folder (``ROS_LOG_DIR``,
else ``~/.ros/log``), used around ``import pybullet`` and every URDF load of the nodes, so their
terminal shows only our own lines; ``PUSH_VERBOSE=1`` (the scripts' ``--verbose``) lets it through.
"""
from __future__ import annotations

import contextlib
import ctypes
import os
import sys
from pathlib import Path
from typing import Iterator

_LIBC = ctypes.CDLL(None)


def _flush_all() -> None:
    sys.stdout.flush()
    sys.stderr.flush()
    _LIBC.fflush(None)


@contextlib.contextmanager
def c_output_to(path) -> Iterator[Path]:
    """Everything written to stdout and stderr inside the block, by Python or by C, is appended to
    ``path`` (its folder is created); the terminal gets it back afterwards."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    _flush_all()
    saved = (os.dup(1), os.dup(2))
    try:
        with open(path, "ab") as fh:
            os.dup2(fh.fileno(), 1)
            os.dup2(fh.fileno(), 2)
            try:
                yield path
            finally:
                _flush_all()
                os.dup2(saved[0], 1)
                os.dup2(saved[1], 2)
    finally:
        for fd in saved:
            os.close(fd)


def pybullet_log() -> Path:
    """Where :func:`quiet_c` puts C output: ``pybullet.log`` in the ROS log folder."""
    folder = os.environ.get("ROS_LOG_DIR") or (Path.home() / ".ros" / "log")
    return Path(folder) / "pybullet.log"


@contextlib.contextmanager
def quiet_c() -> Iterator[None]:
    """C-level output of the block (pybullet's banner, URDF warnings) to :func:`pybullet_log`,
    unless ``PUSH_VERBOSE=1``. Keep the block short: it holds fds 1 and 2 for the process."""
    if os.environ.get("PUSH_VERBOSE") == "1":
        yield
        return
    try:
        target = pybullet_log()
        target.parent.mkdir(parents=True, exist_ok=True)
    except OSError:  # no writable log folder: say nothing rather than fail
        yield
        return
    with c_output_to(target):
        yield
