"""push_planner.runs.launching: a script that starts nodes and is then terminated leaves none
behind."""
import os
import signal
import subprocess
import sys
import textwrap

from ros_helpers import wait_until

SCRIPT = textwrap.dedent("""
    import sys, time
    from push_planner.runs.launching import Launcher, exit_on_sigterm
    exit_on_sigterm()
    launcher = Launcher(sys.argv[1])
    node = launcher.start("model_server", params={"model_path": "physics"})
    print(node.pid, flush=True)
    try:
        time.sleep(600)
    finally:
        print("finally ran", flush=True)
""")


def _gone(pid: int) -> bool:
    try:
        os.killpg(pid, 0)
    except ProcessLookupError:
        return True
    return False


def test_sigterm_on_a_launching_script_stops_its_nodes(tmp_path):
    proc = subprocess.Popen([sys.executable, "-c", SCRIPT, str(tmp_path / "logs")],
                            stdout=subprocess.PIPE, text=True, start_new_session=True)
    node_pid = None
    try:
        node_pid = int(proc.stdout.readline())
        assert wait_until(lambda: any("ready" in p.read_text() or "serving" in p.read_text()
                                      for p in (tmp_path / "logs").glob("*.log")), 60.0)
        assert not _gone(node_pid)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=60) == 128 + signal.SIGTERM
        assert "finally ran" in proc.stdout.read()
        assert wait_until(lambda: _gone(node_pid), 10.0), "model_server outlived the script"
    finally:
        for pid in (node_pid, proc.pid):
            if pid and not _gone(pid):
                os.killpg(pid, signal.SIGKILL)


def test_restore_sigint_undoes_an_inherited_ignore():
    code = ("import signal; from push_planner.runs.launching import restore_sigint; "
            "print(signal.getsignal(signal.SIGINT) == signal.SIG_IGN); restore_sigint(); "
            "print(signal.getsignal(signal.SIGINT) is signal.default_int_handler)")
    out = subprocess.run(["bash", "-c", "trap '' INT; exec \"$@\"", "x", sys.executable, "-c",
                          code],
                         capture_output=True, text=True, timeout=60)
    assert out.stdout.split() == ["True", "True"], out.stdout + out.stderr


STEP = textwrap.dedent("""
    import sys
    from pathlib import Path
    from push_planner.runs.demo import run_logged
    from push_planner.runs.launching import exit_on_sigterm
    exit_on_sigterm()
    run_logged("step", ["bash", "-c", "echo $$; exec sleep 600"], Path(sys.argv[1]), 600.0,
               echo="")
""")


def test_sigterm_on_the_demo_stops_the_step_it_is_running(tmp_path):
    """A demo step (push_train, collect.sh) runs in its own session; the demo terminated with
    SIGTERM stops it too, not only on Ctrl-C."""
    log = tmp_path / "step.log"
    proc = subprocess.Popen([sys.executable, "-c", STEP, str(log)], start_new_session=True)
    step = None
    try:
        assert wait_until(lambda: log.exists() and log.read_text().strip().isdigit(), 30.0)
        step = int(log.read_text())
        assert not _gone(step)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=60) == 128 + signal.SIGTERM
        assert wait_until(lambda: _gone(step), 10.0), "the step outlived the demo"
    finally:
        for pid in (step, proc.pid):
            if pid and not _gone(pid):
                os.killpg(pid, signal.SIGKILL)


SLOW_TO_STOP = textwrap.dedent("""
    import signal, sys, time
    def on_int(*_):
        time.sleep(1.0)   # a node's shutdown: about a second
        sys.exit(3)
    signal.signal(signal.SIGINT, on_int)
    print("up", flush=True)
    while True:
        time.sleep(0.1)
""")

DEAF = ("import signal, time; signal.signal(signal.SIGINT, signal.SIG_IGN); "
        "print('up', flush=True); time.sleep(600)")


def test_stop_all_stops_every_process_at_once_and_kills_one_that_does_not_listen(tmp_path):
    """Launcher.stop_all signals every process before it waits for any: four processes that take
    1 s each to end on SIGINT stop in well under 4 s; one that ignores SIGINT is killed at the
    deadline, and every exit code comes back."""
    import time

    from push_planner.runs.launching import Launcher
    launcher = Launcher(tmp_path / "logs")
    try:
        slow = [launcher.start_command([sys.executable, "-c", SLOW_TO_STOP], f"slow{k}")
                for k in range(4)]
        deaf = launcher.start_command([sys.executable, "-c", DEAF], "deaf")
        assert wait_until(lambda: all("up" in p.log() for p in [*slow, deaf]), 30.0)
        t0 = time.monotonic()
        codes = launcher.stop_all(timeout=2.0)
        took = time.monotonic() - t0
        assert codes == {**{f"slow{k}": 3 for k in range(4)}, "deaf": -signal.SIGKILL}, codes
        assert 1.0 <= took < 3.5, took      # one second and the deadline, not four seconds
        assert all(_gone(p.pid) for p in [*slow, deaf])
        assert launcher.stop_all() == codes  # stopped ones only report their codes again
    finally:
        for p in launcher.processes:
            if not _gone(p.pid):
                os.killpg(p.pid, signal.SIGKILL)
