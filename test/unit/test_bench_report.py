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


def test_gpu_section_says_not_measured_without_a_gpu():
    if torch.cuda.is_available():
        pytest.skip("a GPU is here: bench_device times it (bench/run_all.sh); the section's "
                    "measured form is checked by the next test")
    from bench.bench_mppi import bench_device
    measured = bench_device("cuda")
    assert not measured["measured"] and "not measured" in measured["note"]
    text = "\n".join(report.section_mppi_device(measured))
    assert "| N=4000, T=20, L=20 | not measured | <= 50 ms: not measured |" in text


def test_gpu_section_checks_the_target_on_measured_rows():
    """Synthetic measured rows: needs no GPU, runs on every machine."""
    row = {"N": 4000, "T": 20, "L": 20, "device": 61.0, "floor": 40.0, "cpu": 1900.0,
           "speedup": 31.1}
    text = "\n".join(report.section_mppi_device(
        {"measured": True, "device": "cuda:0", "name": "GPU", "note": "", "rows": [row]}))
    assert "| 4000 | 20 | 20 | 61.00 | 40.00 | 1900.00 | 31.10x | <= 50 ms: **MISSED** |" in text


def test_report_model_sections_judge_each_model(tmp_path):
    """The world-model table has a row per learned model; the hybrid's MPPI ratio and the
    real-push targets are judged from their numbers."""
    heat = {"total": {"inside_mm": 9.0, "outside_mm": 3.0, "ratio": 3.0},
            "epistemic": {"inside_mm": 2.0, "outside_mm": 1.0, "ratio": 2.0}}
    err = {"pos_mm": 4.0, "yaw_deg": 2.0, "scalar_mm": 5.0}
    (tmp_path / "world_models.json").write_text(json.dumps({"rows": [{
        "world": "planar", "pushes": 800, "epochs": 3000, "through_centre": False,
        "heatmap": {"emdn": dict(heat, total=dict(heat["total"], ratio=1.5, inside_mm=4.5)),
                    "hybrid": heat},
        "errors": {"zone": {"n": 12, "emdn": err, "hybrid": err, "box2d": err,
                            "emdn_sigma_hat_mm": 6.0, "hybrid_sigma_hat_mm": 7.0}}}]}))
    (tmp_path / "mppi_hybrid.json").write_text(json.dumps({
        "threads": 1, "clock": "cpu", "stat": "min", "target_ratio": 1.3,
        "rows": [{"N": 150, "T": 2, "L": 20, "emdn_ms": 10.0, "hybrid_ms": 12.0, "ratio": 1.2,
                  "ok": True},
                 {"N": 1000, "T": 10, "L": 20, "emdn_ms": 100.0, "hybrid_ms": 150.0,
                  "ratio": 1.5, "ok": False}]}))
    (tmp_path / "real_pushes.json").write_text(json.dumps({
        "measured": True, "box_size": [0.09, 0.09], "pusher_radius": 0.005, "epochs": 3000,
        "trials": {"train": 20, "val": 12},
        "protocols": {"train -> val": {
            "baselines": {"no motion": {"position_rmse": 0.0277, "yaw_rmse": 0.336}},
            "hybrid": {"position_rmse": 0.00354, "yaw_rmse": 0.0829, "within_2sigma_all": 0.944,
                       "within_1sigma_all": 0.7, "seconds": 50}}},
        "verdicts": [{"target": "train -> val: hybrid yaw <= 5 deg", "value": 4.75, "ok": True},
                     {"target": "train -> val: hybrid position <= 3 mm", "value": 3.54,
                      "ok": False}]}))
    out = tmp_path / "RESULTS.md"
    report.main([str(tmp_path), "--results", str(out)])
    text = out.read_text()
    assert "| total | E-MDN | 4.5 mm | 3.0 mm | 1.50 | target >= 2: **MISSED** |" in text
    assert "| total | hybrid | 9.0 mm | 3.0 mm | 3.00 | target >= 2: met |" in text
    assert "| zone | 12 | 5.0 (4.0 / 2.0) | 5.0 (4.0 / 2.0) | 5.0 (4.0 / 2.0) | 6.0 | 7.0 |" \
        in text
    assert "| 150 | 2 | 20 | 10.00 | 12.00 | 1.20x | target <= 1.3x: met |" in text
    assert "| 1000 | 10 | 20 | 100.00 | 150.00 | 1.50x | target <= 1.3x: **MISSED** |" in text
    assert "| hybrid | 3.54 mm / 4.75 deg | 94.4 % | 70.0 % | 50 |" in text
    assert "| (no motion) | 27.70 mm / 19.25 deg | | | |" in text
    assert "| train -> val: hybrid position <= 3 mm | 3.54 | **MISSED** |" in text


def _probe(ratio_03: float, lesion: float) -> dict:
    lines = {f"{d:g}": {"mean_ratio": r, "min_ratio": r, "mean_mm": r, "total_mean_mm": r}
             for d, r in zip((0.0, 0.1, 0.3, 1.0, 50.0), (1.0, 1.2, ratio_03, 4.5, 220.4))}
    return {"probe": {"in_data_median_mm": 1.0, "in_data_median_total_mm": 3.0, "lines": lines,
                      "lesion": {"median_ratio": lesion, "median_mm": lesion}},
            "heldout": {"rmse_mm": [3.7, 4.1], "rmse_deg": 2.0, "nll": -3.24, "nll_delta": -3.0,
                        "within_1sigma": 0.7, "within_2sigma": 0.95},
            "train_s": 10.0, "pushes": {"train": 290, "heldout": 70}}


def test_only_the_named_sections_are_written_with_their_verdicts(tmp_path):
    settings = {"part": "epistemic", "epochs": 3000, "variants": ["none", "prior"],
                "directions": 8, "actions": 32, "no_gp": True, "worlds": ["planar"],
                "pushes": [400], "distances_m": [0.0, 0.1, 0.3, 1.0, 50.0],
                "lesion": [0.18, 0.42, -0.32, -0.06]}
    (tmp_path / "epistemic.json").write_text(json.dumps({"settings": settings, "seeds": {
        "0": {"emdn:none": _probe(1.86, 1.05), "emdn:prior": _probe(2.06, 1.1)},
        "1": {"emdn:none": _probe(1.81, 1.0), "emdn:prior": _probe(1.95, 0.9)}}}))
    cov = {"within_1sigma": 0.646, "within_2sigma": 0.929, "nll": -3.0}
    row = {"raw": dict(cov, within_1sigma=0.65), "coverage": {"sigma_scale": [1.0, 0.9, 1.1],
                                                              "test": cov},
           "mle": {"sigma_scale": [1.1, 1.0, 1.2], "test": cov}, "train_s": 5.0,
           "pushes": {"train": 640, "validation": 80, "test": 80}}
    bad = dict(row, coverage={"sigma_scale": [2.0, 2.0, 2.0],
                              "test": dict(cov, within_1sigma=0.5)})
    (tmp_path / "calibration.json").write_text(json.dumps({
        "settings": dict(settings, part="calibration", worlds=["planar", "baxter"],
                         pushes=[800], lesion=None),
        "seeds": {"0": {"planar:emdn prior": row, "baxter:gp": bad}}}))
    out = tmp_path / "models.md"
    assert report.main([str(tmp_path), "--results", str(out), "--only", "epistemic",
                        "calibration"]) == 0   # the other benchmarks are not asked for
    text = out.read_text()
    assert "no result" not in text and "## Simulation" not in text
    assert "`bench/run_all.sh --only epistemic calibration`" in text
    assert ("| E-MDN as the paper (tanh, no prior) | 1.00 / 1.00 | 1.20 / 1.20 | 1.86 / 1.81 "
            "| 4.50 / 4.50 | 220 / 220 | 1.05 / 1.00 | 3.7, 4.1 / 3.7, 4.1 | -3.24 / -3.24 |"
            in text)
    # the default E-MDN reaches 2x at 0.3 m with seed 0 but not with seed 1: missed
    assert "every seed | 1.95x | **MISSED** |" in text
    assert ("| planar, E-MDN, randomized priors (EMDNConfig's beta, the default) | 640 / 80 / 80 "
            "| 65.0 / 92.9 % | 64.6 / 92.9 % | 64.6 / 92.9 % | 1.00 / 0.90 / 1.10 |" in text)
    assert "| baxter, GP |" in text
    assert "every row | 18.3 points at worst | **MISSED** |" in text


def test_run_all_refuses_an_unknown_benchmark_before_it_sets_up():
    p = subprocess.run(["bash", str(ROOT / "bench" / "run_all.sh"), "--only", "data_efficiency",
                        "bogus"], capture_output=True, text=True, timeout=30)
    assert p.returncode == 2
    assert "unknown benchmark 'bogus'" in p.stderr and "setup.sh" not in p.stdout


def test_a_report_of_a_benchmark_run_alone_names_that_command(tmp_path):
    rows = [{"pushes": n, "position_rmse": 0.004, "yaw_rmse": 0.05, "within_2sigma_all": 0.9}
            for n in (50, 400)]
    (tmp_path / "data_efficiency.json").write_text(json.dumps({
        "epochs": 3000, "validation_share": 0.2,
        "sim": {"world": "planar", "protocol": "even", "test_pushes": 300,
                "curves": {"hybrid": rows, "emdn": rows}}}))
    out = tmp_path / "eff.md"
    made_by = "python bench/bench_data_efficiency.py --sizes 50 400"
    assert report.main([str(tmp_path), "--results", str(out), "--only", "data_efficiency",
                        "--made-by", made_by]) == 0
    text = out.read_text()
    assert f"Generated by `{made_by}`" in text and "run_all.sh" not in text
    assert json.loads(text.split("<!-- provenance: ", 1)[1].split(" -->", 1)[0])[
        "command"] == made_by
    assert "| 4.0 / 2.9 (90 %) | 4.0 / 2.9 (90 %) |" in text
