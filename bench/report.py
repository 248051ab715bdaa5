"""Write bench/RESULTS.md from the JSON files that bench/run_all.sh collected.

Run: ``python -m bench.report OUT_DIR [--results bench/RESULTS.md]`` (run_all.sh does it). Each
section is one benchmark of the earlier issues; every figure with a target in an issue is shown
with its ratio against that target and "met" or "MISSED". A benchmark whose JSON is missing
(it failed: its log is next to it) is listed as such, not left out.
"""
from __future__ import annotations

import argparse
import math
import os
import platform
import shlex
import statistics
import subprocess
import sys
from datetime import datetime, timezone
from pathlib import Path
from typing import Optional

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # for bench.common
from bench.common import load_json
from push_common import provenance

TRAIN_TARGET_S = 120.0          # issue 5: E-MDN at the paper's setting, under 2 minutes


def _load(folder: Path, name: str) -> Optional[object]:
    path = folder / f"{name}.json"
    if not path.exists():
        return None
    return load_json(path)


def _sources(folder: Path) -> dict:
    """{benchmark: its provenance's commit, dirty flag, command and wall time} of every JSON
    that run_all.sh collected (push_common.provenance)."""
    out = {}
    for path in sorted(folder.glob("*.json")):
        rec = provenance.read_provenance(path)
        if rec:
            out[path.stem] = {k: rec.get(k) for k in ("commit", "dirty", "command",
                                                      "wall_time_s")}
    return out


def machine() -> list[str]:
    cpu = platform.processor() or "?"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem = "?"
    try:
        kb = int(Path("/proc/meminfo").read_text().split()[1])
        mem = f"{kb / 2**20:.0f} GiB"
    except (OSError, ValueError, IndexError):
        pass
    try:
        import torch
        torch_v = torch.__version__
    except ImportError:
        torch_v = "?"
    return [f"- CPU: {cpu}, {os.cpu_count()} logical cores; memory {mem}",
            f"- OS: {platform.platform()}; Python {platform.python_version()}; torch {torch_v}; "
            f"RMW {os.environ.get('RMW_IMPLEMENTATION', '?')}",
            f"- report written at commit {_git('rev-parse', '--short', 'HEAD')}"
            f"{' (with uncommitted changes)' if _tracked_changes() else ''}"]


def _tracked_changes() -> bool:
    """Uncommitted changes to tracked files (untracked ones, such as a linked .venv, do not
    count: provenance.git_state's rule)."""
    return bool(provenance.git_state(Path(__file__).resolve().parents[1])["dirty"])


def _git(*args) -> str:
    try:
        return subprocess.run(["git", *args], capture_output=True, text=True, timeout=10,
                              cwd=Path(__file__).resolve().parents[1]).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""


def _verdict(ok: bool) -> str:
    return "met" if ok else "**MISSED**"


def _med(values) -> float:
    return statistics.median(values) if values else float("nan")


def section_sim(d) -> list[str]:
    w = d["world"]
    out = ["## Simulation (`bench/bench_sim.py`)", "",
           "| figure | value |", "|---|---|",
           f"| IK + trajectory planning per push | {_med(w['plan_s']):.3f} s |",
           f"| physics of one push (world alone) | {_med(w['run_s']):.3f} s |",
           f"| sim steps per second while pushing / idle | {_med(w['steps_per_s']):.0f} / "
           f"{w['bare_steps_per_s']:.0f} |",
           f"| real-time factor while pushing (world alone) | {_med(w['rtf']):.1f} |"]
    if "ros" in d:
        r = d["ros"]
        alone = _med(w['plan_s']) + _med(w['run_s'])
        ratio = _med(r['push_wall_s']) / alone
        out += [f"| one push, command to result through sim_node + executor_node (wall) | "
                f"{_med(r['push_wall_s']):.2f} s |",
                f"| the same push in the world alone (IK + physics) | {alone:.2f} s |",
                f"| through the nodes / world alone (issue 15: <= 1.5x) | {ratio:.2f}x: "
                f"{_verdict(ratio <= 1.5)} |",
                f"| real-time factor through the nodes | {_med(r['rtf']):.1f} |",
                f"| start-up until serving | {r['startup_s']:.1f} s |"]
    return out + ["", "Both halves ran in the same bench run, one after the other."]


def section_collect(rows) -> list[str]:
    out = ["## Data collection (`bench/bench_collect.py`)", "",
           "| world | workers | pushes | pushes/min end to end | pushes/min while collecting | "
           "MB per 1000 pushes |", "|---|---|---|---|---|---|"]
    for r in rows:
        out.append(f"| {r.get('world', 'baxter')} | {r['workers']} | {r['pushes']} | "
                   f"{r['pushes_per_min_end_to_end']:.0f} | "
                   f"{r['pushes_per_min_collecting']:.0f} | "
                   f"{r['bag_mb_per_1000_pushes']:.1f} |")
    out += ["", "| target (issue 13) | value | |", "|---|---|---|"]
    for k in sorted({r["workers"] for r in rows}):
        rate = {r.get("world", "baxter"): r["pushes_per_min_collecting"] for r in rows
                if r["workers"] == k}
        if "baxter" in rate and "planar" in rate:
            ratio = rate["planar"] / rate["baxter"]
            out.append(f"| planar world >= 10x the Baxter world's pushes per minute ({k} "
                       f"worker(s), while collecting) | {ratio:.1f}x | {_verdict(ratio >= 10)} |")
    return out


def section_zones(rows) -> list[str]:
    out = ["## Outcome spread inside and outside the unpredictable zone (`bench/bench_zones.py`)",
           "", "The same push repeated from one pose; spread = sqrt(s_x^2 + s_y^2 + "
           "(0.1 m/rad s_theta)^2).", "",
           "| world | where | pose | action | repeats | spread mm | s_theta deg |",
           "|---|---|---|---|---|---|---|"]
    for r in rows:
        out.append(f"| {r['world']} | {r['where']} | {r['pose']} | {r['action']} | "
                   f"{r.get('repeats', '-')} | {r['spread_mm']:.1f} | {r['stheta_deg']:.1f} |")
    out += ["", "| target (issue 13) | value | |", "|---|---|---|"]
    for world in sorted({r["world"] for r in rows}):
        ins = [r["spread_mm"] for r in rows if r["world"] == world and r["where"] == "inside"]
        outs = [r["spread_mm"] for r in rows if r["world"] == world and r["where"] == "outside"]
        if ins and outs:
            a, b = statistics.mean(ins), statistics.mean(outs)
            out.append(f"| {world}: spread inside >= 3x outside and >= 8 mm | {a:.1f} / "
                       f"{b:.1f} mm = {a / b:.1f}x | {_verdict(a >= 3 * b and a >= 8)} |")
    return out


def section_box2d(d) -> list[str]:
    out = ["## Box2D baseline model (`bench/bench_box2d.py`)", "", "| figure | value | |",
           "|---|---|---|"]
    for n, ms in sorted(d["latency_ms"].items(), key=lambda kv: int(kv[0])):
        ok = "" if n != "150" else f"target <= 50 ms: {_verdict(ms <= 50.0)}"
        out.append(f"| predict, N={n} | {ms:.1f} ms | {ok} |")
    f = d.get("vs_fine")
    if f:
        out.append(f"| default stepping against 1/240 s, 50/50 iterations | {f['pos_mean_mm']:.2f}"
                   f" mm / {f['ang_mean_deg']:.2f} deg mean | |")
    f = d.get("vs_physics")
    if f:
        out.append(f"| against the pybullet physics model at nominal friction | "
                   f"{f['pos_mean_mm']:.1f} mm / {f['ang_mean_deg']:.1f} deg mean | |")
    return out


_KIND_NAMES = {"emdn": "E-MDN", "hybrid": "hybrid", "gp": "GP", "box2d": "Box2D",
               "analytic": "analytic"}


def section_world_models(rows) -> list[str]:
    out = ["## Forward models in the world with zones (`bench/bench_world_models.py`)", ""]
    for r in rows:
        heat = r["heatmap"]
        kinds = list(heat)
        pushes = "through the centre" if r.get("through_centre") else "general pushes"
        out += [f"### {r['world']} world: {r['pushes']} pushes (protocol even, {pushes}), "
                f"E-MDN M=10 3x20, {r['epochs']} epochs"
                + (f", yaw terms sin / cos of k theta for k = "
                   f"{', '.join(map(str, r['yaw_harmonics']))}" if r.get("yaw_harmonics")
                   else ""), "",
                "| sigma-hat heat map | model | inside the zone | clear of it | ratio | |",
                "|---|---|---|---|---|---|"]
        for kind in kinds:
            for component, h in heat[kind].items():
                goal = f"target >= 2: {_verdict(h['ratio'] >= 2)}" if component == "total" \
                    else ""
                out.append(f"| {component} | {_KIND_NAMES.get(kind, kind)} | "
                           f"{h['inside_mm']:.1f} mm | {h['outside_mm']:.1f} mm | "
                           f"{h['ratio']:.2f} | {goal} |")
        for kind, rec in (r.get("place_field") or {}).items():
            out += ["", f"Place field of the {_KIND_NAMES.get(kind, kind)} "
                    "(push_models.place_field): " + (rec["skipped"] if "skipped" in rec else
                    f"bandwidth {rec['bandwidth']} m from {rec['how']}; held-out NLL "
                    f"{rec['nll_without']:.3f} without it, {rec['nll_with']:.3f} with it")]
        # models with test errors (a model's "without place field" twin has a heat map only)
        errs = [k for k in (*kinds, "box2d") if any(k in e for e in r["errors"].values())]
        kinds = [k for k in kinds if any(f"{k}_sigma_hat_mm" in e for e in r["errors"].values())]
        out += ["", "| test pushes starting | n | " + " | ".join(
            f"{_KIND_NAMES.get(k, k)} error mm (pos mm / yaw deg)" for k in errs) + " | "
                + " | ".join(f"{_KIND_NAMES.get(k, k)} sigma-hat mm" for k in kinds) + " |",
                "|---|---|" + "---|" * (len(errs) + len(kinds))]
        for g, e in r["errors"].items():
            cells = [f"{e[k]['scalar_mm']:.1f} ({e[k]['pos_mm']:.1f} / {e[k]['yaw_deg']:.1f})"
                     for k in errs if k in e]
            sig = [f"{e[f'{k}_sigma_hat_mm']:.1f}" for k in kinds if f"{k}_sigma_hat_mm" in e]
            out.append(f"| {g} | {e['n']} | " + " | ".join(cells + sig) + " |")
        out.append("")
    return out[:-1]


def _mm_deg(r) -> str:
    return f"{1e3 * r['position_rmse']:.2f} mm / {math.degrees(r['yaw_rmse']):.2f} deg"


def _verdict_rows(verdicts) -> list[str]:
    out = ["| target | value | |", "|---|---|---|"]
    for v in verdicts:
        value = v["value"] if isinstance(v["value"], str) else f"{v['value']:.2f}"
        out.append(f"| {v['target']} | {value} | {_verdict(v['ok'])} |")
    return out


def section_real_pushes(d) -> list[str]:
    out = ["## Real pushes: MIT Push rect1 on plywood (`bench/bench_real_pushes.py`)", ""]
    if not d.get("measured"):
        return out + [f"Not measured: {d.get('note', 'no data')}."]
    out += [f"Box {1e3 * d['box_size'][0]:.2f} x {1e3 * d['box_size'][1]:.2f} mm, tip radius "
            f"{1e3 * d['pusher_radius']:.2f} mm; {d['trials']['train']} train and "
            f"{d['trials']['val']} val trials; E-MDN {d['epochs']} epochs. Errors are RMS over "
            "held-out trials.", ""]
    for name, rows in d["protocols"].items():
        out += [f"### {name}", "", "| model | position / yaw RMS | within 2 sigma | "
                "within 1 sigma | train s |", "|---|---|---|---|---|"]
        for kind, r in rows.items():
            if kind == "baselines":
                continue
            out.append(f"| {_KIND_NAMES.get(kind, kind)} | {_mm_deg(r)} | "
                       f"{100 * r['within_2sigma_all']:.1f} % | "
                       f"{100 * r['within_1sigma_all']:.1f} % | {r.get('seconds', 0):.0f} |")
        for b, r in rows.get("baselines", {}).items():
            out.append(f"| ({b}) | {_mm_deg(r)} | | | |")
        out.append("")
    return out + _verdict_rows(d.get("verdicts", []))


def section_data_efficiency(d) -> list[str]:
    out = ["## Data efficiency (`bench/bench_data_efficiency.py`)", "",
           f"Position / yaw RMS on held-out pushes against the training pushes (E-MDN "
           f"{d['epochs']} epochs; {100 * d['validation_share']:.0f} % of each set for "
           "calibration, cross-validation below 20).", ""]
    for part in ("sim", "real"):
        if part not in d:
            continue
        curves = d[part]["curves"]
        sizes = sorted({r["pushes"] for rows in curves.values() for r in rows})
        label = (f"sim ({d['sim']['world']} world, general pushes, {d['sim']['test_pushes']} "
                 "test pushes)" if part == "sim" else
                 f"real (MIT Push, {d['real']['test_trials']} val trials)")
        out += [f"### {label}", "", "| model | " + " | ".join(str(n) for n in sizes) + " |",
                "|---|" + "---|" * len(sizes)]
        for kind, rows in curves.items():
            by = {r["pushes"]: r for r in rows}
            out.append(f"| {_KIND_NAMES.get(kind, kind)} | " + " | ".join(
                (f"{1e3 * by[n]['position_rmse']:.1f} / "
                 f"{math.degrees(by[n]['yaw_rmse']):.1f} "
                 f"({100 * by[n]['within_2sigma_all']:.0f} %)") if n in by else ""
                for n in sizes) + " |")
        out.append("")
    out.append("Cells: position mm / yaw deg (within 2 sigma).")
    if d.get("verdicts"):
        out += [""] + _verdict_rows(d["verdicts"])
    return out


_VARIANT_NAMES = {"none": "E-MDN as the paper (tanh, no prior)",
                  "prior": "E-MDN, randomized priors (EMDNConfig's beta, the default)",
                  "relu": "E-MDN, ReLU members, no prior", "gp": "GP"}


def _variant(key: str) -> str:
    """A bench_epistemic result key (``emdn:prior=2``, ``planar:emdn none``, ``gp``) named."""
    name = key.split(":", 1)[-1].replace("emdn ", "").replace("emdn:", "")
    if name.startswith("prior="):
        return f"E-MDN, randomized priors, beta {name.split('=', 1)[1]}"
    return _VARIANT_NAMES.get(name, name)


def _per_seed(runs: dict, key: str, fmt) -> str:
    """One cell: ``fmt(result)`` of every seed's run that has ``key``, joined by " / "."""
    return " / ".join(fmt(r[key]) for r in runs.values() if key in r)


def _ratio(v: float) -> str:
    """A ratio with two decimals, fewer once it is large (50 m outside: hundreds)."""
    return f"{v:.2f}" if v < 10 else f"{v:.1f}" if v < 100 else f"{v:.0f}"


def section_epistemic(d) -> list[str]:
    st, runs = d["settings"], d["seeds"]
    first = next(iter(runs.values()))
    n = next(iter(first.values()))["pushes"]
    dist = [f"{x:g}" for x in st["distances_m"]]
    out = ["## Epistemic sigma-hat away from the data (`bench/bench_epistemic.py`)", "",
           f"Planar world, {n['train']} training pushes through the centre (none starting in "
           f"the lesion x {st['lesion'][0]:g}..{st['lesion'][1]:g}, y {st['lesion'][2]:g}.."
           f"{st['lesion'][3]:g} m), {n['heldout']} held-out; E-MDN M = 10, 3 x 20, "
           f"{st['epochs']} epochs. sigma_epistemic over its in-data median, the mean over "
           f"{st['directions']} lines leaving the hull of the training starts, at the distance "
           f"outside it; seeds {' / '.join(runs)} in each cell.", "",
           "| model | " + " | ".join(f"{x} m out" for x in dist)
           + " | in the lesion | held-out RMSE x, y (mm) | NLL |",
           "|---|" + "---|" * (len(dist) + 3)]
    for key in first:
        ratios = [_per_seed(runs, key, lambda r, x=x: _ratio(r["probe"]["lines"][x]["mean_ratio"]))
                  for x in dist]
        lesion = _per_seed(runs, key, lambda r: f"{r['probe']['lesion']['median_ratio']:.2f}")
        rmse = _per_seed(runs, key, lambda r: ", ".join(f"{v:.1f}"
                                                        for v in r["heldout"]["rmse_mm"]))
        nll = _per_seed(runs, key, lambda r: f"{r['heldout']['nll']:.2f}")
        out.append(f"| {_variant(key)} | " + " | ".join(ratios)
                   + f" | {lesion} | {rmse} | {nll} |")
    at = "0.3" if "0.3" in dist else dist[len(dist) // 2]
    default = "emdn:prior"
    if default in first:
        worst = min(r[default]["probe"]["lines"][at]["mean_ratio"] for r in runs.values())
        out += [""] + _verdict_rows([{"target": f"E-MDN (default) at {at} m outside >= 2x "
                                      "its in-data median, every seed",
                                      "value": f"{worst:.2f}x", "ok": worst >= 2.0}])
    return out


def section_calibration(d) -> list[str]:
    st, runs = d["settings"], d["seeds"]
    out = ["## Calibrated sigma-hat (`bench/bench_epistemic.py --part calibration`)", "",
           f"Through-centre pushes per world ({', '.join(map(str, st['pushes']))}), E-MDN "
           f"{st['epochs']} epochs; scales fitted on the validation part "
           "(push_models.calibration), coverage within 1 / 2 sigma on the test part (ideal "
           "68.3 / 95.4 %); seed " + " / ".join(runs) + ".", "",
           "| world, model | train / validation / test | raw | calibrated | Gaussian-MLE scale "
           "| sigma scale dx / dy / dtheta |", "|---|---|---|---|---|---|"]

    def cov(r):
        return f"{100 * r['within_1sigma']:.1f} / {100 * r['within_2sigma']:.1f} %"
    verdicts = []
    for seed, rows in runs.items():
        for key, r in rows.items():
            world = key.split(":", 1)[0] + (f" (seed {seed})" if len(runs) > 1 else "")
            p = r["pushes"]
            out.append(f"| {world}, {_variant(key)} | {p['train']} / {p['validation']} / "
                       f"{p['test']} | {cov(r['raw'])} | {cov(r['coverage']['test'])} | "
                       f"{cov(r['mle']['test'])} | "
                       + " / ".join(f"{v:.2f}" for v in r["coverage"]["sigma_scale"]) + " |")
            t = r["coverage"]["test"]
            verdicts.append(max(abs(100 * t["within_1sigma"] - 68.3),
                                abs(100 * t["within_2sigma"] - 95.4)))
    if verdicts:
        out += [""] + _verdict_rows([{"target": "calibrated coverage within 8 points of 68.3 / "
                                      "95.4 %, every row", "value": f"{max(verdicts):.1f} "
                                      "points at worst", "ok": max(verdicts) <= 8.0}])
    return out


def section_models(d) -> list[str]:
    out = ["## Models (`bench/bench_models.py`)", "", "| figure | value | target | |",
           "|---|---|---|---|"]
    if "emdn_train" in d:
        t = d["emdn_train"]
        full = t["epochs"] == 3000
        secs = t["seconds"] if full else t["projected_3000_epochs_s"]
        value = (f"{secs:.0f} s" if full else f"{t['seconds']:.0f} s for {t['epochs']} epochs, "
                 f"{secs:.0f} s projected to 3000")
        out.append(f"| E-MDN training at the paper's setting (326 transitions, M=10, 3x20, batch "
                   f"5, 3000 epochs, adversarial) | {value} | < {TRAIN_TARGET_S:.0f} s "
                   f"({secs / TRAIN_TARGET_S:.2f} of it) | {_verdict(secs < TRAIN_TARGET_S)} |")
    if "gp_train" in d:
        out.append(f"| GP training, {d['gp_train']['n']} points (exact, gpytorch) | "
                   f"{d['gp_train']['seconds']:.1f} s | - | |")
    lat = d.get("latency_us", {})
    for key in sorted(k for k in lat if not k.endswith(".min")):
        name, n = key.split("@")
        out.append(f"| predict latency, {name}, N={n} | {lat[key]:.0f} us "
                   f"(min {lat.get(key + '.min', float('nan')):.0f}) | - | |")
    for n, s in sorted(d.get("physics_s", {}).items(), key=lambda kv: int(kv[0])):
        out.append(f"| PhysicsModel predict, N={n} (accurate settings) | {s * 1e3:.1f} ms | - | |")
    return out


def section_service(d) -> list[str]:
    out = ["## PredictPush over DDS (`bench/bench_service.py`)", "",
           "| figure | p50 | p99 |", "|---|---|---|"]
    for n, r in sorted(d["round_trip_ms"].items(), key=lambda kv: int(kv[0])):
        out.append(f"| round trip, N={n} ({r['requests']} requests) | {r['p50']:.2f} ms | "
                   f"{r['p99']:.2f} ms |")
    for name, ms in d["mppi_step_ms"].items():
        out.append(f"| MPPI step N=150, T=2, L=20, model {name} | {ms:.1f} ms (median) | |")
    return out + ["", "Under load (8 clients x 1000 requests) see `scripts/test.sh "
                  "test/graph/test_load.py --slow -s`: it prints p50/p99 and requires every "
                  "reply."]


def section_graph_planning(d) -> list[str]:
    targets = {"paper N=150 T=2 L=20": 1.5, "N=1000 T=10 L=20": 1.2}
    out = ["## The MPPI control step through the graph (`bench/bench_graph_planning.py`)", "",
           f"mppi_node on the planar world's sim_node and executor_node, model_server serving "
           f"{d['model']}; median PlannerStatus.plan_time over {d['pushes']} pushes (the first "
           "left out), against MPPI.step on the same file in the bench process before the graph "
           "started (nothing else running), same run.", "",
           "| setting | planner | median step | ratio to in-process | target (issue 15) |",
           "|---|---|---|---|---|"]
    for label, row in d["rows"].items():
        for name, r in row.items():
            goal = ""
            if name == "mppi_node, mirror" and label in targets:
                goal = (f"<= {targets[label]}x: "
                        f"{_verdict(r['ratio'] <= targets[label])}")
            out.append(f"| {label} | {name} | {r['median_ms']:.1f} ms | {r['ratio']:.2f}x | "
                       f"{goal} |")
    out += ["", "`mirror` (the default) loads model_server's announced file in-process; "
            "`service` sends each of the T (L + 1) calls over `/forward_model/predict`; "
            "`file` is the planner's own model_path."]
    route = d.get("goal_route")
    if route:
        ms = route["push_cycle_ms"]
        out += ["", f"The goal's route ({route['setting']}, model source mirror, one mppi_node, "
                f"{route['rounds']} goals per route in turn): time from one `pushing` status to "
                "the next (planning, the push, its result and the messages between), median "
                "over the pushes after each goal's first.", "",
                "| route | median push cycle | pushes | target (issue 25) |", "|---|---|---|---|",
                f"| `/goal_pose` topic | {ms['topic']:.1f} ms | {route['pushes']['topic']} | |",
                f"| `/push_box` action | {ms['action']:.1f} ms | {route['pushes']['action']} | "
                f"{route['ratio_action_to_topic']:.3f}x; <= {route['target']:.2f}x: "
                f"{_verdict(route['target_met'])} |"]
    return out


def section_mppi(d) -> list[str]:
    out = [f"## MPPI against pytorch_mppi {d['pytorch_mppi']} (`bench/bench_mppi.py`)", "",
           f"One control step (L + 1 iterations of T model calls), E-MDN M=10 3x20, "
           f"{d['threads']} thread, {d['stat']} of interleaved rounds, {d['clock']} clock.", "",
           "| N | T | L | ours ms | pytorch_mppi ms | speedup | floor (model calls alone) ms "
           "| ours / floor | bound: pytorch_mppi / floor |",
           "|---|---|---|---|---|---|---|---|---|"]
    for r in d["rows"]:
        out.append(f"| {r['N']} | {r['T']} | {r['L']} | {r['ours'] * 1e3:.2f} | "
                   f"{r['ptmppi_lean'] * 1e3:.2f} | {r['speedup_lean']:.2f}x | "
                   f"{r['floor_lean'] * 1e3:.2f} | {r['floor_ratio_lean']:.2f}x | "
                   f"{r['bound_lean']:.2f}x |")
    out += ["", "| target (issue 6) | value | |", "|---|---|---|"]
    for v in d["verdicts"]:
        if v["ok"] is None:
            continue
        out.append(f"| {v['target']} | {v['value']} | {_verdict(v['ok'])} |")
    out += ["", "pytorch_mppi drives the same model path (`lean`: predict_mean_uncertainty) and "
            "cost. No controller that makes the same T (L + 1) model calls can be faster than "
            "the floor, so the last column bounds the speedup any such controller can show."]
    return out


def section_mppi_device(d) -> list[str]:
    out = ["## MPPI on a GPU (`bench/bench_mppi.py --device cuda`)", ""]
    if not d["measured"]:
        return out + [f"Not measured: {d['note']}.", "",
                      "| setting | GPU step | target (issue 15) |", "|---|---|---|",
                      "| N=4000, T=20, L=20 | not measured | <= 50 ms: not measured |"]
    out += [f"MPPI.step with an untrained E-MDN (M=10, 3x20) on {d['device']} ({d['name']}) "
            "beside the same step on the CPU, interleaved, CUDA synchronised; the floor is the "
            "GPU model's T (L + 1) calls alone.", "",
            "| N | T | L | GPU step ms | GPU floor ms | CPU step ms | CPU / GPU | target |",
            "|---|---|---|---|---|---|---|---|"]
    for r in d["rows"]:
        goal = ""
        if (r["N"], r["T"], r["L"]) == (4000, 20, 20):
            goal = f"<= 50 ms: {_verdict(r['device'] <= 50.0)}"
        out.append(f"| {r['N']} | {r['T']} | {r['L']} | {r['device']:.2f} | {r['floor']:.2f} | "
                   f"{r['cpu']:.2f} | {r['speedup']:.2f}x | {goal} |")
    return out


def section_mppi_hybrid(d) -> list[str]:
    out = ["## MPPI with the hybrid model (`bench/bench_mppi.py --hybrid`)", "",
           f"One control step with the hybrid (analytic table + E-MDN residual) against the "
           f"E-MDN alone, {d['threads']} thread, {d['stat']} of interleaved rounds, "
           f"{d['clock']} clock; with a place field (push_models.place_field) where the run "
           f"timed one.", "", "| N | T | L | E-MDN ms | hybrid ms | ratio | |",
           "|---|---|---|---|---|---|---|"]
    for r in d["rows"]:
        out.append(f"| {r['N']} | {r['T']} | {r['L']} | {r['emdn_ms']:.2f} | "
                   f"{r['hybrid_ms']:.2f} | {r['ratio']:.2f}x | target <= "
                   f"{d['target_ratio']:.1f}x: {_verdict(r['ok'])} |")
        if "hybrid_place_ms" in r:    # runs before the place field have no such column
            out.append(f"| {r['N']} | {r['T']} | {r['L']} | {r['emdn_ms']:.2f} | "
                       f"{r['hybrid_place_ms']:.2f} (place field) | {r['place_ratio']:.2f}x | "
                       f"target <= {d['target_ratio']:.1f}x: {_verdict(r['place_ok'])} |")
    return out


SECTIONS = (("sim", section_sim), ("collect", section_collect), ("zones", section_zones),
            ("models", section_models), ("box2d", section_box2d),
            ("world_models", section_world_models), ("service", section_service),
            ("graph_planning", section_graph_planning), ("mppi", section_mppi),
            ("mppi_device", section_mppi_device), ("mppi_hybrid", section_mppi_hybrid),
            ("real_pushes", section_real_pushes), ("data_efficiency", section_data_efficiency),
            ("calibration", section_calibration), ("epistemic", section_epistemic))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("folder", type=Path, help="where run_all.sh put the JSON files and logs")
    p.add_argument("--results", type=Path,
                   default=Path(__file__).resolve().with_name("RESULTS.md"))
    p.add_argument("--seconds", type=float, default=None, help="wall time of the whole run")
    p.add_argument("--only", nargs="+", choices=[name for name, _ in SECTIONS], default=None,
                   help="these benchmarks' sections alone (run_all.sh --only)")
    p.add_argument("--made-by", default=None, metavar="COMMAND",
                   help="the command that ran the benchmarks, when it was not run_all.sh (a "
                        "benchmark run on its own, e.g. 'python bench/bench_data_efficiency.py "
                        "--sizes 50 400'); the report names it instead of run_all.sh")
    args = p.parse_args(argv)
    sections = [(n, fn) for n, fn in SECTIONS if args.only is None or n in args.only]
    now = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    sources = {k: v for k, v in _sources(args.folder).items()
               if args.only is None or k in args.only}
    made_by = args.made_by or "bench/run_all.sh" + (f" --only {' '.join(args.only)}"
                                                     if args.only else "")
    run = provenance.begin(argv=shlex.split(made_by))
    if any(v.get("dirty") for v in sources.values()):
        run.git["dirty"] = True
        run.git["dirty_files"] = [f"(benchmark {k} ran on a dirty tree)"
                                  for k, v in sources.items() if v.get("dirty")]
    commits = sorted({str(v.get("commit")) for v in sources.values()})
    record = run.record(sources=sources, **({"wall_time_s": round(args.seconds, 1)}
                                            if args.seconds else {}))
    if len(commits) > 1:
        record["warning_commits"] = f"the benchmarks ran at {len(commits)} commits: {commits}"
    lines = ["# Benchmark results", "",
             f"Generated by `{made_by}` on {now}"
             + (f" in {args.seconds / 60:.1f} min" if args.seconds else "") + ". Do not edit: "
             "run it again.", "",
             "Benchmarks ran at commit " + ", ".join(c[:12] for c in commits)
             + (" (a dirty tree: see the provenance)" if run.git["dirty"] else " (clean)")
             + ".", "", "Machine:", *machine()]
    load = _load(args.folder, "loadavg")
    if load:
        lines.append(f"- load average before / after: {load['before'][0]:.2f} / "
                     f"{load['after'][0]:.2f} (other processes inflate every figure)")
    lines.append("")
    failed = []
    for name, fn in sections:
        data = _load(args.folder, name)
        if data is None:
            failed.append(name)
            lines += [f"## {name}: no result", "", f"The benchmark failed or did not finish; "
                      f"its log was `{name}.log` beside the JSON files of the run.", ""]
            continue
        lines += fn(data) + [""]
    recorded = Path(__file__).resolve().with_name("recorded.md")
    if recorded.exists() and args.only is None:
        # hand-kept figures that run_all.sh does not measure again
        lines += recorded.read_text().rstrip().splitlines() + [""]
    provenance.write_markdown(args.results, "\n".join(lines), record)
    print(f"wrote {args.results}" + (f" ({len(failed)} benchmark(s) failed: "
                                     f"{', '.join(failed)})" if failed else ""))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
