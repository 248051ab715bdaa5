"""Where a bag's data files are: bag directories, data files, folders of bags (pure).

Bag layout (the data files are named like ``ros2 bag``'s, split or not)::

    <bag>/metadata.yaml          written on close only
    <bag>/<bag>.mcap             without splitting
    <bag>/<bag>_0.mcap, ...      with splitting; the file being written lives in <bag>/<bag>_<i>/
"""
from __future__ import annotations

from pathlib import Path
from typing import Iterable, Optional

_STORAGE_OF_SUFFIX = {".mcap": "mcap", ".db3": "sqlite3"}


def storage_of(path: Path) -> Optional[str]:
    """"mcap" or "sqlite3" by the file's suffix; None when it is no bag data file."""
    return _STORAGE_OF_SUFFIX.get(Path(path).suffix)


def find_data_files(bag_dir: Path) -> list[Path]:
    """Data files of a bag directory that has no metadata.yaml: ``*.mcap``/``*.db3`` in it and in
    its ``<name>_<i>/`` sub-folders (where the writer keeps the file being written), in split
    order."""
    files = [p for p in bag_dir.iterdir() if p.is_file() and storage_of(p)]
    for sub in bag_dir.iterdir():
        if sub.is_dir() and sub.name.startswith(bag_dir.name + "_") and \
                not (sub / "metadata.yaml").exists():
            files += [p for p in sub.iterdir() if p.is_file() and storage_of(p)]
    return sorted(files, key=_file_order)


def _file_order(path: Path):
    tail = path.stem.rsplit("_", 1)[-1]
    return (int(tail) if tail.isdigit() else -1, str(path))


def is_bag(path: Path) -> bool:
    """A bag directory (metadata.yaml or data files) or a data file."""
    path = Path(path)
    if path.is_file():
        return storage_of(path) is not None
    return path.is_dir() and ((path / "metadata.yaml").exists() or bool(find_data_files(path)))


def expand_bag_paths(paths: Iterable) -> list[Path]:
    """Each path as given, except a folder that is not a bag but holds bags (for example the
    output of ``scripts/collect.sh --workers K``): its bags, sorted."""
    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir() and not is_bag(p):
            subs = sorted(s for s in p.iterdir() if s.is_dir() and is_bag(s))
            out += subs if subs else [p]
        else:
            out.append(p)
    return out
