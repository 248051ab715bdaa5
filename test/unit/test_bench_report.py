"""bench/run_all.sh's usage and bench/report.py's RESULTS.md: targets shown with their verdict,
a failed benchmark named, not left out."""
import json
import subprocess
from pathlib import Path

import pytest
import torch

from bench import report

ROOT = Path(__file__).resolve().parents[2]


def test_run_all_unknown_option_prints_usage():
    p = subprocess.run(["bash", str(ROOT / "bench" / "run_all.sh"), "--bogus"],
                       capture_output=True, text=True, timeout=30)
    assert p.returncode == 2
    assert "unknown option '--bogus'" in p.stderr and "Usage: bench/run_all.sh" in p.stderr


def test_report_marks_targets_and_names_the_failed_benchmarks(tmp_path):
    row = {"N": 150, "T": 2, "L": 20, "ours": 0.009, "ptmppi_lean": 0.0126,
           "speedup_lean": 1.4, "floor_lean": 0.0081, "floor_ratio_lean": 1.11,
           "bound_lean": 1.56}
    (tmp_path / "mppi.json").write_text(json.dumps({
        "threads": 1, "clock": "cpu", "stat": "min", "pytorch_mppi": "0.9.1", "rows": [row],
        "verdicts": [{"target": "N=150 T=2 L=20: >= 3x pytorch_mppi(lean)", "ok": False,
                      "value": "1.40x"},
                     {"target": "N=150 T=2 L=20: ours <= 2 x floor(lean)", "ok": True,
                      "value": "1.11x"},
                     {"target": "bound", "ok": None, "value": "1.56x"}]}))
    (tmp_path / "models.json").write_text(json.dumps({
        "emdn_train": {"seconds": 130.0, "epochs": 3000, "projected_3000_epochs_s": 130.0},
        "latency_us": {"emdn.predict@150": 200.0, "emdn.predict@150.min": 150.0}}))
    out = tmp_path / "RESULTS.md"
    assert report.main([str(tmp_path), "--results", str(out)]) == 1   # sim etc. missing
    text = out.read_text()
    assert "| N=150 T=2 L=20: >= 3x pytorch_mppi(lean) | 1.40x | **MISSED** |" in text
    assert "| N=150 T=2 L=20: ours <= 2 x floor(lean) | 1.11x | met |" in text
    assert "| 130 s | < 120 s (1.08 of it) | **MISSED** |" in text
    for name in ("sim", "collect", "service"):
        assert f"## {name}: no result" in text and f"{name}.log" in text
    assert "| 150 | 2 | 20 | 9.00 | 12.60 | 1.40x |" in text


def test_report_world_sections_show_their_targets(tmp_path):
    def zone_row(world, where, spread):
        return {"world": world, "where": where, "pose": [0, 0, 0], "action": [1, 0, 0.5],
                "repeats": 20, "spread_mm": spread, "stheta_deg": 1.0}
    (tmp_path / "zones.json").write_text(json.dumps([
        zone_row("planar", "inside", 12.0), zone_row("planar", "outside", 2.0),
        zone_row("baxter", "inside", 7.0), zone_row("baxter", "outside", 2.0)]))
    collect = {"pushes": 40, "pushes_per_min_end_to_end": 40.0, "bag_mb_per_1000_pushes": 30.0}
    (tmp_path / "collect.json").write_text(json.dumps([
        dict(collect, world="baxter", workers=1, pushes_per_min_collecting=50.0),
        dict(collect, world="planar", workers=1, pushes_per_min_collecting=250.0)]))
    (tmp_path / "box2d.json").write_text(json.dumps({"latency_ms": {"1": 0.4, "150": 26.0}}))
    out = tmp_path / "RESULTS.md"
    report.main([str(tmp_path), "--results", str(out)])
    text = out.read_text()
    assert "| planar: spread inside >= 3x outside and >= 8 mm | 12.0 / 2.0 mm = 6.0x | met |" \
        in text
    # 3.5x but under 8 mm: missed.
    assert "| baxter: spread inside >= 3x outside and >= 8 mm | 7.0 / 2.0 mm = 3.5x | " \
           "**MISSED** |" in text
    assert "(1 worker(s), while collecting) | 5.0x | **MISSED** |" in text
    assert "| predict, N=150 | 26.0 ms | target <= 50 ms: met |" in text


def test_gpu_section_says_not_measured_without_a_gpu_and_checks_the_target_with_one(tmp_path):
    from bench.bench_mppi import bench_device
    measured = bench_device("cuda")
    if torch.cuda.is_available():
        pytest.skip("a GPU is here: bench_device times it (bench/run_all.sh)")
    assert not measured["measured"] and "not measured" in measured["note"]
    text = "\n".join(report.section_mppi_device(measured))
    assert "| N=4000, T=20, L=20 | not measured | <= 50 ms: not measured |" in text
    row = {"N": 4000, "T": 20, "L": 20, "device": 61.0, "floor": 40.0, "cpu": 1900.0,
           "speedup": 31.1}
    text = "\n".join(report.section_mppi_device(
        {"measured": True, "device": "cuda:0", "name": "GPU", "note": "", "rows": [row]}))
    assert "| 4000 | 20 | 20 | 61.00 | 40.00 | 1900.00 | 31.10x | <= 50 ms: **MISSED** |" in text
