"""The full graph end to end through the README's main command, at a tiny size: collection into
a bag, training, and sim + executor + model server + planner pushing the box to a goal."""
import json
import os
import re

import pytest

from push_common import provenance

from ros_helpers import ROOT, wait_until


def run_demo(launch, tmp_path, name, *options):
    """scripts/demo.sh with ``options`` at a tiny size, in this test's domain; it must end with
    status 0 within ten minutes (a hang, not a slow machine, is what it catches: the demo test
    takes about 2 min alone on a 2-core machine, 5 min on a slower one under the suite's load;
    its pytest timeout is above the ten minutes). Returns (process, results folder)."""
    out, data = tmp_path / "results", tmp_path / "data"
    env = dict(os.environ, PUSH_DEMO_DOMAIN_ID=os.environ["ROS_DOMAIN_ID"])
    cmd = ["bash", str(ROOT / "scripts" / "demo.sh"), "--out", str(out), "--data", str(data),
           "--workers", "1", "--epochs", "30", "--aversion-epochs", "10", *options]
    demo = launch.start_command(cmd, name, env=env)
    assert wait_until(lambda: not demo.alive(), 600.0), demo.log()[-3000:]
    assert demo.popen.returncode == 0, demo.log()[-3000:]
    return demo, out


@pytest.mark.timeout(660)  # run_demo's own ten minutes, not the suite's five (pytest.ini)
def test_demo_pushes_box_closer_writes_table_and_says_what_aversion_bought(launch, tmp_path):
    """The whole graph (sim, executor, collector, recorder, trainer, model server, planner) in
    the Baxter world for Table I, then step 5 in the planar world: collection, the hybrid on
    general pushes and the three planners across the zone. One demo run for both worlds (two
    runs cost four minutes more; the planar world's planning over the graph is also
    test_parallel_episodes')."""
    demo, out = run_demo(launch, tmp_path, "demo", "--pushes", "12", "--budget", "3",
                         "--treatments", "emdn", "--aversion-pushes", "12",
                         "--aversion-budget", "2")
    rows = provenance.csv_rows(out / "table.csv")
    assert {r["start_pose"] for r in rows} == {"Pose 1", "Pose 2"}
    for r in rows:
        assert r["treatment"] == "MPPI-E-MDN"
        assert float(r["final_cost"]) < float(r["initial_cost"]), r
        assert 1 <= int(r["pushes"]) <= 3
    assert (out / "table.md").read_text().count("| MPPI-E-MDN |") == 2
    log = demo.log()
    for noise in ("b3Warning", "pybullet build time", "argv[0]"):
        assert noise not in log, noise
    assert (out / "pushes_emdn_pose1.png").stat().st_size > 10000
    assert (out / "baxter_pushing.png").stat().st_size > 0
    assert "collecting 12 random pushes" in log and "done in" in log
    # progress: the collection's done/total with rate (collect.sh's lines, every 10 s) and one
    # line per push of every planning run (push k of the budget, cost, sigma-hat)
    assert re.search(r"\d+/12 pushes, [\d.]+/min", log), log[-3000:]
    assert re.search(r"push 1/3: cost [\d.]+, predicted sigma-hat [\d.]+ mm", log), log[-3000:]
    # step 5: the three planners across the zone, the figure and the one-line summary
    runs = json.loads((out / "aversion.json").read_text())
    assert runs.pop("provenance")["seeds"] == {"seed": 0}
    assert set(runs) == {"gamma0", "averse", "alg2"}
    for r in runs.values():
        assert 1 <= r["pushes"] <= 2 and len(r["poses"]) == r["pushes"] + 1, r
        # every push recorded: its status, the poses, the action and the planner's sigma-hat
        assert len(r["push_records"]) == r["attempts"] and r["lost"] is False, r
        executed = [p for p in r["push_records"] if p["executed"]]
        assert [p["pose_after"] for p in executed] == r["poses"][1:], r
        assert all(p["predicted_uncertainty"] > 0 for p in r["push_records"]), r
        assert r["parameters"]["file"].startswith("planar_")
    assert len(runs["alg2"]["waypoints"]) >= 3
    assert (out / "aversion.png").stat().st_size > 0
    assert re.search(r"aversion bought: reached (yes|no) -> (yes|no) \(Algorithm 2: (yes|no)\), "
                     r"box kept -> kept \(kept\), pushes \d+ -> \d+ \(\d+\)", log), log[-3000:]
    assert "general pushes, the hybrid model" in log
    # the wall time of every step, printed and written
    timings = json.loads((out / "timings.json").read_text())["seconds"]
    assert {"collection", "training", "Table I runs", "total"} <= set(timings)
    assert 0 < timings["Table I runs"] < timings["total"]
    assert "wall time by step:" in log


def test_demo_unknown_option_prints_usage(tmp_path):
    import subprocess
    r = subprocess.run(["bash", str(ROOT / "scripts" / "demo.sh"), "--frobnicate"],
                       capture_output=True, text=True, timeout=30)
    assert r.returncode == 2
    assert "unknown option '--frobnicate'" in r.stderr and "Usage" in r.stderr


def test_demo_failing_step_is_named_with_its_log(launch, tmp_path):
    # The data folder cannot be created (a file stands where its parent should be): the
    # collection step fails; the demo names it, points at its log and exits 1.
    (tmp_path / "not_a_dir").write_text("")
    out = tmp_path / "results"
    env = dict(os.environ, PUSH_DEMO_DOMAIN_ID=os.environ["ROS_DOMAIN_ID"])
    demo = launch.start_command(
        ["bash", str(ROOT / "scripts" / "demo.sh"), "--out", str(out), "--data",
         str(tmp_path / "not_a_dir" / "data"), "--pushes", "5", "--workers", "1"], "demo_fail",
        env=env)
    assert wait_until(lambda: not demo.alive(), 120.0), demo.log()[-3000:]
    log = demo.log()
    assert demo.popen.returncode == 1, log[-3000:]
    assert "demo: step 'collect' failed: exit code" in log, log[-3000:]
    collect_log = out / "logs" / "collect.log"
    assert f"demo: its log is {collect_log}" in log and collect_log.stat().st_size > 0
