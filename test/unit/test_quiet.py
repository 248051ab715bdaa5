"""push_common.quiet: C-level output inside the block goes to the log file, not the terminal."""
import os
import subprocess
import sys


def test_c_and_python_output_go_to_the_file_and_the_terminal_gets_it_back(tmp_path):
    # in a child whose stdout is a pipe (block-buffered C stdio, as under the demo)
    code = f"""
import ctypes, os, sys
from push_common.quiet import c_output_to
libc = ctypes.CDLL(None)
print("before", flush=True)
with c_output_to({str(tmp_path / 'logs' / 'c.log')!r}):
    libc.printf(b"from C printf\\n")
    os.write(2, b"from fd 2\\n")
    print("from python")
print("after")
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
                       env=dict(os.environ))
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["before", "after"]
    assert r.stderr == ""
    log = (tmp_path / "logs" / "c.log").read_text()
    for line in ("from C printf", "from fd 2", "from python"):
        assert line in log


def test_pybullet_banner_and_urdf_warnings_go_to_the_ros_log_unless_verbose(tmp_path):
    """A node's import of pybullet and its URDF load print nothing on the terminal: the banner
    and the importer's b3Warnings land in <ROS_LOG_DIR>/pybullet.log; PUSH_VERBOSE=1 shows
    them."""
    code = """
from push_common.world_config import world_config
from push_sim.world import PushWorld
world = PushWorld(world_config("baxter"), seed=0)   # the Baxter URDF: b3Warnings
print("done")
"""
    env = dict(os.environ, ROS_LOG_DIR=str(tmp_path / "ros"))
    env.pop("PUSH_VERBOSE", None)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                       env=env)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "done" and "b3Warning" not in r.stderr, (r.stdout, r.stderr)
    log = (tmp_path / "ros" / "pybullet.log").read_text()
    assert "pybullet build time" in log and "b3Warning" in log
    loud = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120, env=dict(env, PUSH_VERBOSE="1"))
    assert loud.returncode == 0, loud.stderr
    assert "pybullet build time" in loud.stdout + loud.stderr
