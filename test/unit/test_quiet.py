"""push_sim.quiet: C-level output inside the block goes to the log file, not the terminal."""
import os
import subprocess
import sys


def test_c_and_python_output_go_to_the_file_and_the_terminal_gets_it_back(tmp_path):
    # in a child whose stdout is a pipe (block-buffered C stdio, as under the demo)
    code = f"""
import ctypes, os, sys
from push_sim.quiet import c_output_to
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


def test_pybullet_banner_and_urdf_warnings_stay_out_of_stdout(tmp_path):
    code = f"""
from push_sim.quiet import c_output_to
with c_output_to({str(tmp_path / 'pb.log')!r}):
    from push_common.world_config import world_config
    from push_sim.world import PushWorld
    world = PushWorld(world_config("baxter"), seed=0)   # the Baxter URDF: b3Warnings
print("done")
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "done" and "b3Warning" not in r.stderr
    log = (tmp_path / "pb.log").read_text()
    assert "pybullet build time" in log and "b3Warning" in log
