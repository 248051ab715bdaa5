"""The foundation: setup.sh's checks and idempotence, env.sh, the colcon workspace."""
import fcntl
import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def run(cmd, env=None, timeout=120):
    return subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=timeout, start_new_session=True)


def test_second_setup_run_is_quick_and_changes_nothing():
    before = (ROOT / "install" / ".push_build.sha256").stat().st_mtime
    result = run(["bash", "scripts/setup.sh"])
    assert result.returncode == 0, result.stderr
    assert "ready" in result.stdout
    assert "building" not in result.stdout and "installing" not in result.stdout
    assert (ROOT / "install" / ".push_build.sha256").stat().st_mtime == before


def test_setup_without_python311_says_so_in_one_line(tmp_path):
    env = dict(os.environ, PYTHON=shutil.which("true") or "/bin/true")
    result = run(["bash", "scripts/setup.sh"], env=env)
    assert result.returncode != 0
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "Python 3.11" in lines[0] and "install" in lines[0]


def test_setup_without_cmake_says_so(tmp_path):
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    for tool in ("dirname",):
        (bin_dir / tool).symlink_to(shutil.which(tool))
    env = dict(os.environ, PATH=str(bin_dir), PYTHON=sys.executable)
    result = run(["/bin/bash", "scripts/setup.sh"], env=env)
    assert result.returncode != 0
    assert "cmake not found" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


def test_concurrent_setup_waits_for_the_first():
    with open(ROOT / ".setup.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        proc = subprocess.Popen(["bash", "scripts/setup.sh"], cwd=ROOT, stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True, start_new_session=True)
        try:
            first = proc.stdout.readline()
            assert "another set-up is running" in first
            assert proc.poll() is None  # still waiting for the lock
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
        out, _ = proc.communicate(timeout=120)
    assert proc.returncode == 0
    assert "ready" in out


def test_env_sh_sets_up_ros_and_keeps_dds_local():
    script = (". scripts/env.sh && python -c 'from push_interfaces.srv import PredictPush; "
              "import os; print(os.environ[\"ROS_AUTOMATIC_DISCOVERY_RANGE\"]); "
              "print(os.environ[\"AMENT_PREFIX_PATH\"])'")
    env = {k: v for k, v in os.environ.items()
           if k not in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "AMENT_PREFIX_PATH", "PYTHONPATH")}
    result = run(["bash", "-c", script], env=env)
    assert result.returncode == 0, result.stderr
    discovery, prefixes = result.stdout.split()
    assert discovery == "LOCALHOST"
    assert str(ROOT / ".venv") in prefixes.split(":")
    assert str(ROOT / "install" / "push_planner") in prefixes.split(":")
    # A caller's choice wins.
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "SUBNET"
    result = run(["bash", "-c", ". scripts/env.sh && echo $ROS_AUTOMATIC_DISCOVERY_RANGE"], env=env)
    assert result.stdout.strip() == "SUBNET"


def test_colcon_sees_both_packages():
    result = run(["bash", "-c", ". scripts/env.sh && colcon list --base-paths push_interfaces ."])
    assert result.returncode == 0, result.stderr
    names = {line.split()[0] for line in result.stdout.splitlines()}
    assert names == {"push_interfaces", "push_planner"}
