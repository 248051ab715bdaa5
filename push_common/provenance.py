"""Where a result came from: the provenance record that every result file carries (pure).

Every JSON, CSV and Markdown result that the demo, the experiments, the study and the
benchmarks write records, in a ``provenance`` object (JSON) or a header (Markdown, CSV):

* ``commit`` (the checked-out commit, 40 hex digits, or ``"unknown"`` outside a git checkout) and
  ``dirty`` (whether tracked files outside the result folders had uncommitted changes when the
  run started; ``dirty_files`` lists up to 20 of them);
* ``command``: the command line, with paths relative to the repository;
* ``configs``: ``{relative path: sha256}`` of the configuration files the run read;
* ``seeds``: the seeds (a dict, as the run names them);
* ``data``: ``{relative path: sha256}`` of the data it read (a folder: the digest of its files'
  names and contents, in sorted order);
* ``machine``: CPU model, cores, OS, Python, torch and numpy versions, torch threads;
* ``started``, ``finished`` (UTC, ISO 8601) and ``wall_time_s``.

Paths are written relative to the repository root (``../shared/...`` for the shared data), never
as the absolute paths of a machine. A result written from a dirty tree says so in its first
line: JSON files start with the provenance object (its first key then is ``warning``), Markdown
and CSV files with a warning line.

:func:`check_provenance` is what the test suite and ``scripts/check_results.sh`` use to tell a
result that can be trusted (clean, at a commit that is an ancestor of the checkout) from one that
cannot, naming the file, the field and the commit.

Usage::

    run = Run.start(seeds={"seed": 0}, configs=["config/planar_averse.yaml"])
    ...
    write_json(path, data, run.record())
"""
from __future__ import annotations

import datetime as _dt
import hashlib
import json
import os
import platform
import re
import shlex
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Mapping, Optional, Sequence

#: Folders and files that hold results: writing them does not make the tree dirty.
RESULT_PATHS = ("docs/results/", "bench/RESULTS.md", "results/", "data/")
#: The marker of a Markdown result's provenance comment.
MD_MARKER = "<!-- provenance: "
#: The first line of a result written from a tree with uncommitted changes.
DIRTY_WARNING = ("WARNING: written from a tree with uncommitted changes: this result does not "
                 "come from a commit and cannot be reproduced from one")


def repo_root() -> Path:
    """The repository root: ``$PUSH_PLANNER_ROOT`` if set, else the folder above this package
    (the source tree; an installed package's parent, where there is no git checkout)."""
    env = os.environ.get("PUSH_PLANNER_ROOT")
    return Path(env).resolve() if env else Path(__file__).resolve().parents[1]


#: What a path outside the repository (and outside its sibling ``shared``) is written as: this
#: mark and the path's last part, never the machine's folders.
OUTSIDE = "<outside>"


def relative(path, root: Optional[Path] = None) -> str:
    """``path`` relative to the repository root (``../shared/x`` for the project's sibling
    ``shared`` folder); any other path outside the repository is ``<outside>/<its last part>``
    (a folder of this machine, such as /tmp/run1, says nothing on another)."""
    root = Path(root or repo_root()).resolve()
    p = Path(path)
    if not p.is_absolute():
        if not p.parts or p.parts[0] != "..":
            return p.as_posix()
        p = Path.cwd() / p      # a relative path that leaves the working folder
    p = p.resolve()
    for base, prefix in ((root, ""), (root.parent / "shared", "../shared/")):
        try:
            rest = p.relative_to(base).as_posix()
        except ValueError:
            continue
        return prefix + rest if rest != "." else (prefix.rstrip("/") or ".")
    return f"{OUTSIDE}/{p.name}"


def relative_command(argv: Sequence[str], root: Optional[Path] = None) -> str:
    """A command line with every absolute path (also after ``--opt=``) made relative to the
    repository root, quoted for a shell."""
    root = Path(root or repo_root()).resolve()
    out = []
    for arg in argv:
        arg = str(arg)
        if "=" in arg and arg.startswith("-"):
            key, value = arg.split("=", 1)
            out.append(f"{key}={relative(value, root) if os.path.isabs(value) else value}")
        elif os.path.isabs(arg):
            out.append(relative(arg, root))
        else:
            out.append(arg)
    return shlex.join(out)


def _git(root: Path, *args: str) -> Optional[str]:
    try:
        r = subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True,
                           timeout=30)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return r.stdout if r.returncode == 0 else None


def git_state(root: Optional[Path] = None) -> dict:
    """``{"commit", "dirty", "dirty_files"}`` of the checkout at ``root`` (module docstring):
    changes under :data:`RESULT_PATHS` and untracked files do not count."""
    root = Path(root or repo_root())
    commit = (_git(root, "rev-parse", "HEAD") or "").strip() or "unknown"
    status = _git(root, "status", "--porcelain", "--untracked-files=no")
    if status is None:
        return {"commit": commit, "dirty": True, "dirty_files": ["(no git checkout)"]}
    files = []
    for line in status.splitlines():
        name = line[3:].split(" -> ")[-1].strip().strip('"')
        if name and not any(name == p or name.startswith(p) for p in RESULT_PATHS):
            files.append(name)
    return {"commit": commit, "dirty": bool(files), "dirty_files": files[:20]}


def sha256_file(path, chunk: int = 1 << 20) -> str:
    """SHA-256 of one file's bytes, hex."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(chunk), b""):
            h.update(block)
    return h.hexdigest()


def digest(path) -> str:
    """SHA-256 of a file, or of a folder: its files' relative names and digests in sorted
    order (so the same files give the same digest on any machine)."""
    p = Path(path)
    if p.is_file():
        return sha256_file(p)
    if not p.is_dir():
        raise FileNotFoundError(f"provenance: no file or folder {p}")
    h = hashlib.sha256()
    for f in sorted(q for q in p.rglob("*") if q.is_file()):
        h.update(f.relative_to(p).as_posix().encode() + b"\0" + sha256_file(f).encode() + b"\n")
    return h.hexdigest()


def digests(paths: Iterable, root: Optional[Path] = None) -> dict:
    """``{relative path: digest}`` of files or folders (module docstring)."""
    return {relative(p, root): digest(p) for p in paths}


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _version(dist: str) -> str:
    try:
        from importlib.metadata import version
        return version(dist)
    except Exception:  # noqa: BLE001 - not installed, or metadata unreadable
        return "not installed"


def machine() -> dict:
    """What the run ran on: CPU model, cores, OS, Python, torch and numpy versions, threads."""
    threads = None
    if "torch" in sys.modules:
        threads = sys.modules["torch"].get_num_threads()
    return {"cpu": _cpu_model(), "cores": os.cpu_count(), "arch": platform.machine(),
            "os": f"{platform.system()} {platform.release()}",
            "python": platform.python_version(), "torch": _version("torch"),
            "numpy": _version("numpy"), "torch_threads": threads,
            "omp_num_threads": os.environ.get("OMP_NUM_THREADS")}


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat()


@dataclass
class Run:
    """One run's provenance, started when the run starts (the tree's state then) and finished
    by :meth:`record` when a result is written (module docstring)."""

    command: str
    git: dict
    started: str
    t0: float
    seeds: dict = field(default_factory=dict)
    configs: dict = field(default_factory=dict)
    data: dict = field(default_factory=dict)

    @classmethod
    def start(cls, argv: Optional[Sequence[str]] = None, seeds: Optional[Mapping] = None,
              configs: Iterable = (), data: Iterable = (),
              root: Optional[Path] = None) -> "Run":
        """Record the tree's state and the command now; ``argv`` defaults to how this Python
        was started (``python -m module args`` shown as such)."""
        root = Path(root or repo_root())
        if argv is None:
            argv = _invocation()
        return cls(command=relative_command(argv, root), git=git_state(root), started=_now(),
                   t0=time.monotonic(), seeds=dict(seeds or {}),
                   configs=digests(configs, root), data=digests(data, root))

    def add_configs(self, paths: Iterable, root: Optional[Path] = None) -> None:
        self.configs.update(digests(paths, root))

    def add_data(self, paths: Iterable, root: Optional[Path] = None) -> None:
        self.data.update(digests(paths, root))

    def add_seeds(self, **seeds) -> None:
        self.seeds.update(seeds)

    def record(self, **extra) -> dict:
        """The provenance object now (wall time so far); ``extra`` keys are added last."""
        rec: dict = {}
        if self.git["dirty"]:
            rec["warning"] = DIRTY_WARNING
        rec.update(commit=self.git["commit"], dirty=self.git["dirty"])
        if self.git["dirty"]:
            rec["dirty_files"] = self.git["dirty_files"]
        rec.update(command=self.command, configs=self.configs, seeds=self.seeds,
                   data=self.data, machine=machine(), started=self.started, finished=_now(),
                   wall_time_s=round(time.monotonic() - self.t0, 1))
        rec.update(extra)
        return rec


def _invocation() -> list[str]:
    main = sys.modules.get("__main__")
    spec = getattr(main, "__spec__", None)
    if spec is not None and spec.name:
        name = spec.name[:-len(".__main__")] if spec.name.endswith(".__main__") else spec.name
        return ["python", "-m", name, *sys.argv[1:]]
    return list(sys.argv)


# --- writing ----------------------------------------------------------------------------------
def json_text(data: Mapping, provenance: Mapping, indent: int = 2) -> str:
    """``data`` as JSON with ``provenance`` as its first key, on the first line (so a dirty
    tree's warning is the first thing in the file)."""
    body = {k: v for k, v in data.items() if k != "provenance"}
    head = json.dumps(dict(provenance), default=float)
    if not body:
        return '{"provenance": ' + head + "}\n"
    rest = json.dumps(body, indent=indent, default=float)
    return '{"provenance": ' + head + ",\n" + rest[2:] + "\n"


def write_json(path, data: Mapping, provenance: Mapping, indent: int = 2) -> Path:
    """Write :func:`json_text` to ``path``; returns it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json_text(data, provenance, indent))
    return path


def summary_line(provenance: Mapping) -> str:
    """One human line: what made the result, at which commit, on which machine, when."""
    m = provenance.get("machine", {})
    state = "uncommitted changes" if provenance.get("dirty") else "clean"
    return (f"Made by `{provenance.get('command', '?')}` at commit "
            f"{str(provenance.get('commit', '?'))[:12]} ({state}) on {m.get('cpu', '?')} "
            f"({m.get('cores', '?')} cores, torch {m.get('torch', '?')}), "
            f"{provenance.get('finished', '?')}, {provenance.get('wall_time_s', '?')} s.")


def markdown_header(provenance: Mapping) -> str:
    """The header of a Markdown result: the dirty warning (if any) first, a human summary, and
    the whole record in an HTML comment (one line) that :func:`read_provenance` reads back."""
    lines = []
    if provenance.get("dirty"):
        lines.append(f"> **{DIRTY_WARNING}**")
        lines.append("")
    lines.append(summary_line(provenance))
    lines.append(MD_MARKER + json.dumps(dict(provenance), default=float) + " -->")
    return "\n".join(lines) + "\n\n"


def csv_header(provenance: Mapping) -> str:
    """Comment lines (``# ...``) for the top of a CSV result: warning, summary, the record."""
    lines = []
    if provenance.get("dirty"):
        lines.append("# " + DIRTY_WARNING)
    lines.append("# " + summary_line(provenance))
    lines.append("# provenance: " + json.dumps(dict(provenance), default=float))
    return "\n".join(lines) + "\n"


def write_markdown(path, text: str, provenance: Mapping) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(markdown_header(provenance) + text)
    return path


def png_metadata(provenance: Mapping) -> dict:
    """matplotlib ``savefig(metadata=...)`` for a PNG: the record as its Description."""
    return {"Description": "provenance: " + json.dumps(dict(provenance), default=float)}


# --- reading and checking ----------------------------------------------------------------------
_CSV_RE = re.compile(r"^# provenance: (\{.*\})\s*$", re.M)


def read_provenance(path) -> Optional[dict]:
    """The provenance record of a result file (.json, .md, .csv), or None if it has none."""
    path = Path(path)
    text = path.read_text(errors="replace")
    if path.suffix == ".json":
        try:
            data = json.loads(text)
        except ValueError:
            return None
        p = data.get("provenance") if isinstance(data, dict) else None
        return p if isinstance(p, dict) else None
    if path.suffix == ".md":
        i = text.find(MD_MARKER)
        if i < 0:
            return None
        j = text.find(" -->", i)
        try:
            return json.loads(text[i + len(MD_MARKER):j])
        except ValueError:
            return None
    if path.suffix == ".csv":
        m = _CSV_RE.search(text)
        return json.loads(m.group(1)) if m else None
    return None


def is_ancestor(commit: str, root: Optional[Path] = None, head: str = "HEAD") -> bool:
    """Whether ``commit`` is ``head`` or one of its ancestors in the checkout at ``root``."""
    if not re.fullmatch(r"[0-9a-f]{7,40}", str(commit)):
        return False
    root = Path(root or repo_root())
    try:
        r = subprocess.run(["git", "-C", str(root), "merge-base", "--is-ancestor", commit, head],
                           capture_output=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return r.returncode == 0


REQUIRED = ("commit", "dirty", "command", "configs", "seeds", "data", "machine", "wall_time_s")
_ABSOLUTE = re.compile(r"(?<![\w.~-])/(?:home|root|tmp|work|Users|var|opt|mnt)/[\w.-]")
#: A relative path that climbs out of the repository to anything but its sibling ``shared``
#: (``../../tmp/run``): a folder of one machine all the same.
_ESCAPING = re.compile(r"(?<![\w.])(?:\.\./)+(?!shared/)[\w.-]")


def absolute_paths(text: str) -> list[str]:
    """Paths of a machine found in ``text``: absolute ones (``/home/...``, ``/tmp/...``, ...)
    and relative ones that leave the repository (``../../tmp/...``; ``../shared/...`` is the
    project's sibling folder and is not one)."""
    return [text[m.start():m.start() + 40].split()[0]
            for pattern in (_ABSOLUTE, _ESCAPING) for m in pattern.finditer(text)]


def check_provenance(path, root: Optional[Path] = None, head: str = "HEAD") -> list[str]:
    """Why the result file ``path`` cannot be trusted (empty: it can): no provenance, a field
    missing, written from a dirty tree, at a commit that is not an ancestor of ``head``, or an
    absolute path in it. Each problem names the file, the field and the commit."""
    root = Path(root or repo_root())
    name = relative(path, root)
    prov = read_provenance(path)
    if prov is None:
        return [f"{name}: no provenance record"]
    problems = [f"{name}: provenance lacks '{k}'" for k in REQUIRED if k not in prov]
    commit = str(prov.get("commit", ""))
    if prov.get("dirty"):
        problems.append(f"{name}: written from a dirty tree at {commit[:12]} "
                        f"({', '.join(prov.get('dirty_files', [])[:3])})")
    if commit and not is_ancestor(commit, root, head):
        problems.append(f"{name}: commit {commit[:12]} is not on this branch ({head})")
    found = absolute_paths(Path(path).read_text(errors="replace"))
    if found:
        problems.append(f"{name}: absolute path(s) {found[:3]}")
    return problems


# --- the process's run --------------------------------------------------------------------------
_CURRENT: Optional[Run] = None


def begin(**kwargs) -> Run:
    """Start this process's :class:`Run` (``Run.start(**kwargs)``); what :func:`current`
    returns from now on. A CLI calls it first thing in ``main``."""
    global _CURRENT
    _CURRENT = Run.start(**kwargs)
    return _CURRENT


def current() -> Run:
    """This process's run (started from ``sys.argv`` on first use if :func:`begin` was not
    called)."""
    return _CURRENT if _CURRENT is not None else begin()


def csv_rows(path) -> list[dict]:
    """The rows of a CSV result as dicts, its ``#`` header lines skipped."""
    import csv
    with open(path, newline="") as fh:
        return list(csv.DictReader(line for line in fh if not line.startswith("#")))
