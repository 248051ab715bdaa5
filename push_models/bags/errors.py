"""The exception of the bag modules, and how an exception reads in a one-line report."""
from __future__ import annotations


class BagError(Exception):
    """A bag cannot be written or read; the message names the file and what is wrong."""


def one_line(exc: BaseException) -> str:
    """An exception's text on one line (a report line per bag), or its type when it has none."""
    return " ".join(str(exc).split()) or type(exc).__name__
