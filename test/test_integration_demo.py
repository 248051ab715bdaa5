"""The full graph end to end through the README's main command, at a tiny size: collection into
a bag, training, and sim + executor + model server + planner pushing the box to a goal."""
import csv
import os

from ros_helpers import ROOT, wait_until


def test_demo_pushes_box_closer_and_writes_table(launch, tmp_path):
    out, data = tmp_path / "results", tmp_path / "data"
    env = dict(os.environ, PUSH_DEMO_DOMAIN_ID=os.environ["ROS_DOMAIN_ID"])
    cmd = ["bash", str(ROOT / "scripts" / "demo.sh"), "--out", str(out), "--data", str(data),
           "--pushes", "20", "--workers", "1", "--epochs", "100", "--budget", "5",
           "--treatments", "emdn"]
    demo = launch.start_command(cmd, "demo", env=env)
    assert wait_until(lambda: not demo.alive(), 280.0), demo.log()[-3000:]
    assert demo.popen.returncode == 0, demo.log()[-3000:]
    rows = list(csv.DictReader(open(out / "table.csv")))
    assert {r["start_pose"] for r in rows} == {"Pose 1", "Pose 2"}
    for r in rows:
        assert r["treatment"] == "MPPI-E-MDN"
        assert float(r["final_cost"]) < float(r["initial_cost"]), r
        assert 1 <= int(r["pushes"]) <= 5
    assert (out / "table.md").read_text().count("MPPI-E-MDN") == 2
    assert (out / "pushes_emdn_pose1.png").stat().st_size > 10000
    log = demo.log()
    assert "collecting 20 random pushes" in log and "done in" in log


def test_demo_unknown_option_prints_usage(tmp_path):
    import subprocess
    r = subprocess.run(["bash", str(ROOT / "scripts" / "demo.sh"), "--frobnicate"],
                       capture_output=True, text=True, timeout=30)
    assert r.returncode == 2
    assert "unknown option '--frobnicate'" in r.stderr and "Usage" in r.stderr
