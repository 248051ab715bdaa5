"""Start the package's executables in their own process groups and stop them by group (ROS
glue shared by the demo, the experiments and the tests).

Every process is started with ``start_new_session=True``: SIGINT reaches the whole group (a node
started in the background from a script would otherwise ignore it), and nothing outlives
:meth:`Launcher.stop_all`.
"""
from __future__ import annotations

import atexit
import os
import signal as _signal
import subprocess
import threading
import time
import weakref
from pathlib import Path
from typing import Optional

ROOT = Path(os.environ.get("PUSH_PLANNER_ROOT", Path(__file__).resolve().parents[2]))


def _lib_dir() -> Path:
    """Where this package's executables are installed (where `ros2 run push_planner` looks)."""
    try:
        from ament_index_python.packages import get_package_prefix
        return Path(get_package_prefix("push_planner")) / "lib" / "push_planner"
    except Exception:  # noqa: BLE001 - not on AMENT_PREFIX_PATH: the repository's workspace
        return ROOT / "install" / "push_planner" / "lib" / "push_planner"


LIB_DIR = _lib_dir()


def executable(name: str) -> Path:
    """Path of an installed node or CLI of this package (where `ros2 run push_planner` looks)."""
    path = LIB_DIR / name
    if not path.exists():
        raise FileNotFoundError(f"{path} is not installed: run scripts/setup.sh")
    return path


def _param_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return "[" + ",".join(_param_value(v) for v in value) + "]"
    if isinstance(value, str):
        return value if value else "''"
    return repr(value)


class NodeProcess:
    """One started executable in its own process group, with its output in a log file."""

    def __init__(self, name: str, args: list[str], log_path: Path, env: dict):
        self.name = name
        self.log_path = log_path
        self._log = open(log_path, "wb")
        # A child inherits the starting thread's blocked signals: a Ray worker blocks SIGINT,
        # and a node started from it could then not be stopped with SIGINT.
        mask = _signal.pthread_sigmask(_signal.SIG_UNBLOCK, {_signal.SIGINT, _signal.SIGTERM})
        try:
            self.popen = subprocess.Popen(args, stdout=self._log, stderr=subprocess.STDOUT,
                                          env=env, start_new_session=True, cwd=str(ROOT))
        finally:
            _signal.pthread_sigmask(_signal.SIG_SETMASK, mask)
        self.pid = self.popen.pid
        self._stopped = False

    def alive(self) -> bool:
        return self.popen.poll() is None

    def log(self) -> str:
        if not self._log.closed:
            self._log.flush()
        try:
            return self.log_path.read_text(errors="replace")
        except OSError:
            return ""

    def send_signal(self, sig: int) -> None:
        """Send ``sig`` to the whole process group (no-op if it already ended)."""
        try:
            os.killpg(self.pid, sig)
        except ProcessLookupError:
            pass

    def stop(self, timeout: float = 20.0, sig: int = _signal.SIGINT) -> Optional[int]:
        """SIGINT the group, wait up to ``timeout`` s, then SIGKILL. Returns the exit code.

        Once stopped, later calls (Launcher.stop_all at exit, say) only return the code: the
        group id may belong to another process by then."""
        if self._stopped:
            return self.popen.returncode
        if self.alive():
            self.send_signal(sig)
        return self._reap(timeout)

    def _reap(self, timeout: float) -> Optional[int]:
        """Wait up to ``timeout`` s for the signalled process, SIGKILL it after that; end what
        is left of its group, close the log. Returns the exit code."""
        if self._stopped:
            return self.popen.returncode
        try:
            self.popen.wait(timeout=max(0.0, timeout))
        except subprocess.TimeoutExpired:
            self.send_signal(_signal.SIGKILL)
            self.popen.wait(timeout=5.0)
        # Children of a node that left them behind: end the group in any case.
        self.send_signal(_signal.SIGKILL)
        self._log.close()
        self._stopped = True
        return self.popen.returncode

    def wait_for_log(self, text: str, timeout: float) -> bool:
        """Wait until ``text`` appears in the log (or the process ends)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if text in self.log():
                return True
            if not self.alive():
                return text in self.log()
            time.sleep(0.05)
        return False


def restore_sigint() -> None:
    """Give SIGINT back its default meaning if this process started with it ignored.

    A process started in the background of a non-interactive shell (as CI runners start test
    suites) begins with SIGINT ignored, Python then leaves it ignored, and every process it
    starts inherits that across exec: a launcher script cannot even trap it (bash refuses to
    trap a signal ignored on entry), so the SIGINT that should stop it and its nodes is lost.
    Called by :class:`Launcher`; call it before starting processes some other way."""
    if (threading.current_thread() is threading.main_thread()
            and _signal.getsignal(_signal.SIGINT) == _signal.SIG_IGN):
        _signal.signal(_signal.SIGINT, _signal.default_int_handler)


def exit_on_sigterm() -> None:
    """Make SIGTERM (and SIGHUP) raise SystemExit in the main thread, so that ``finally`` blocks
    and :meth:`Launcher.stop_all` run and no started node outlives a terminated script (Python's
    default for SIGTERM ends the process at once). Call it from a script's main()."""
    def handler(signum, _frame):
        raise SystemExit(128 + signum)
    for sig in (_signal.SIGTERM, _signal.SIGHUP):
        _signal.signal(sig, handler)


#: Every Launcher alive in this process (:func:`stop_every_launcher`).
_LIVE: "weakref.WeakSet[Launcher]" = weakref.WeakSet()


def stop_every_launcher() -> None:
    """Stop what every Launcher of this process started. For a signal handler of a process
    that exits without running ``atexit`` (a multiprocessing worker ends with os._exit), so
    that no node outlives it whatever line the signal interrupted."""
    for launcher in list(_LIVE):
        launcher.stop_all()


class Launcher:
    """Starts executables and remembers them, so that teardown ends every one (also at
    interpreter exit, for a caller that forgot :meth:`stop_all`, and from
    :func:`stop_every_launcher`)."""

    def __init__(self, log_dir: Path, env: Optional[dict] = None):
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.env = dict(os.environ if env is None else env)
        self.processes: list[NodeProcess] = []
        restore_sigint()
        atexit.register(self.stop_all)
        _LIVE.add(self)

    def start(self, exe: str, params: Optional[dict] = None, args: Optional[list[str]] = None,
              name: Optional[str] = None, remap: Optional[dict] = None,
              env: Optional[dict] = None) -> NodeProcess:
        """Start installed executable ``exe`` with ROS parameters ``params``."""
        cmd = [str(executable(exe))] + list(args or [])
        ros_args = []
        for key, value in (params or {}).items():
            ros_args += ["-p", f"{key}:={_param_value(value)}"]
        for src, dst in (remap or {}).items():
            ros_args += ["-r", f"{src}:={dst}"]
        if name:
            ros_args += ["-r", f"__node:={name}"]
        if ros_args:
            cmd += ["--ros-args"] + ros_args
        return self.start_command(cmd, name or exe, env)

    def start_command(self, cmd: list[str], name: str, env: Optional[dict] = None) -> NodeProcess:
        """Start any command (a script under scripts/, say) in its own process group, its
        output in ``<log_dir>/<name>-<k>.log``."""
        log_path = self.log_dir / f"{name}-{len(self.processes)}.log"
        proc = NodeProcess(name, cmd, log_path, {**self.env, **(env or {})})
        self.processes.append(proc)
        return proc

    def stop_all(self, timeout: float = 20.0) -> dict:
        """Stop every process started: SIGINT to all of them at once (the last started first),
        then wait for each, SIGKILL for one still running after ``timeout`` s. All at once, as
        ``ros2 launch`` ends its nodes: one after the other, a graph of five nodes took 2-6 s
        to stop on a loaded machine (rclpy's shutdown of a node is about a second). Returns
        {name: exit code}."""
        for proc in reversed(self.processes):
            if not proc._stopped and proc.alive():
                proc.send_signal(_signal.SIGINT)
        deadline = time.monotonic() + timeout
        return {proc.name: proc._reap(deadline - time.monotonic())
                for proc in reversed(self.processes)}
