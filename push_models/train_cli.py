"""push_train and push_eval: forward models from bags, and their held-out evaluation.

    push_train --bags data/run1 data/run2 --model emdn --out models/emdn.pt [--epochs 3000]
               [--no-calibrate] [--calibration-method coverage|mle]
    push_eval --model models/emdn.pt models/gp.pt --bags data/run3 [--json eval.json]

Transitions come from the bags' /push_result messages (push_models.dataset). The split into
training, validation and test rows is seeded and stable (a row's part depends on the row only).
Training uses the training part; an E-MDN's or GP's sigma is then calibrated on the validation
part (push_models.calibration: one variance scale per box-frame dimension, stored in the model
file; ``--no-calibrate`` keeps the raw sigma); the held-out metrics in the model file and
printed at the end use the test part, raw and calibrated. A saved model records its bags with
their SHA-256, the counts, the calibration and the metrics.
"""
from __future__ import annotations

import argparse
import json
import logging
import math
import sys
import time
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from push_models.dataset import DatasetError, Transitions, parse_region, read_transitions

LOG = logging.getLogger("push_train")
SPLIT = (0.8, 0.1, 0.1)


class CliError(Exception):
    """A user error: printed as one line, exit code 2."""


def load_data(bags: Sequence[str], lesion: Sequence[str] = (), seed: int = 0,
              quiet: bool = False):
    """Read, lesion and split the transitions of ``bags``; returns (train, val, test, info)."""
    try:
        data, report = read_transitions(list(bags))
    except DatasetError as exc:
        raise CliError(str(exc)) from None
    if not quiet:
        for line in report.lines():
            print(line)
    for path in report.left_out:
        print(f"warning: left out {path}: "
              f"{'; '.join(b.errors[0] for b in report.bags if b.path == path)}", file=sys.stderr)
    regions = [parse_region(r) for r in lesion]
    removed = 0
    if regions:
        data, removed = data.lesion(regions)
        if not quiet:
            print(f"lesioned {removed} transitions in {len(regions)} region(s)")
    if len(data) < 3:
        raise CliError(f"only {len(data)} usable transitions in {', '.join(bags)}: need >= 3")
    train, val, test = data.split(SPLIT, seed=seed)
    held_out = "test"
    if len(test) < 2:  # a tiny data set: evaluate on what is held out, else on the training rows
        test, held_out = Transitions.concat([val, test]), "validation+test"
        if len(test) < 2:
            test, held_out = train, "training (too few transitions to hold any out)"
    from push_models.io import sha256_of  # torch-heavy: after the cheap checks
    info = {
        "bags": [{"path": str(Path(b).resolve()), "sha256": sha256_of(b)}
                 for b in bags if Path(b).exists()],
        "left_out": report.left_out,
        "transitions": len(data), "lesioned": removed, "lesion_regions": [list(r) for r in
                                                                          regions],
        "split": {"fractions": list(SPLIT), "seed": seed, "train": len(train),
                  "validation": len(val), "test": len(test), "evaluated_on": held_out},
        "skipped": dict(report.skipped),
        "push_length": float(np.median(data.push_length)) if len(data) else None,
    }
    return train, val, test, info


def _with_progress(train_fn, train: Transitions, config, total: int, desc: str, progress: bool):
    """``train_fn(states, actions, next_states, config, progress=...)`` with a tqdm bar of
    ``total`` epochs (when ``progress``), closed also when training raises."""
    if not progress:
        return train_fn(train.states, train.actions, train.next_states, config, progress=None)
    from tqdm import tqdm
    bar = tqdm(total=total, desc=desc, unit="epoch", dynamic_ncols=True,
               disable=not sys.stderr.isatty() and total < 1)

    def update(epoch, loss):
        bar.update(1)
        if epoch % 10 == 0 or epoch == total:
            bar.set_postfix(loss=f"{loss:.4f}")
    try:
        return train_fn(train.states, train.actions, train.next_states, config, progress=update)
    finally:
        bar.close()


def train_model(kind: str, train: Transitions, epochs: Optional[int] = None, seed: int = 0,
                members: Optional[int] = None, hidden: Optional[Sequence[int]] = None,
                batch_size: Optional[int] = None, adversarial: bool = True,
                progress: bool = True, validation: Optional[Transitions] = None,
                calibration_method: str = "coverage", prior_scale: Optional[float] = None):
    """Train an ``emdn`` or ``gp``, or fit a ``box2d`` model's friction and torque factor, on
    ``train``; returns (model, history). For box2d, ``epochs`` caps the Nelder-Mead
    simulations after the grid (default 40), the push length is the data's median and the
    history is the fit record (push_models.box2d_fit.fit_box2d).

    With ``validation`` transitions, an emdn's or gp's sigma is calibrated on them
    (push_models.calibration.calibrate with ``calibration_method``; skipped, with the reason in
    ``history["calibration"]``, when there are fewer than calibration.MIN_ROWS of them).
    ``prior_scale`` sets an emdn's randomized prior (EMDNConfig.prior_scale; 0 = the paper's
    network; None = the default)."""
    model, history = _train_model(kind, train, epochs, seed, members, hidden, batch_size,
                                  adversarial, progress, prior_scale)
    if validation is not None and getattr(model, "supports_calibration", False):
        from push_models.calibration import MIN_ROWS, calibrate
        if len(validation) < MIN_ROWS:
            history["calibration"] = {"skipped": f"only {len(validation)} validation "
                                                 f"transitions (need >= {MIN_ROWS})"}
        else:
            history["calibration"] = calibrate(model, validation.states, validation.actions,
                                               validation.next_states, calibration_method)
    return model, history


def _train_model(kind, train, epochs, seed, members, hidden, batch_size, adversarial, progress,
                 prior_scale=None):
    from push_models import training
    if kind == "emdn":
        from push_models.emdn import EMDNConfig
        kw = {"seed": seed, "adversarial": adversarial}
        if epochs is not None:
            kw["epochs"] = epochs
        if members is not None:
            kw["n_members"] = members
        if hidden is not None:
            kw["hidden"] = tuple(hidden)
        if batch_size is not None:
            kw["batch_size"] = batch_size
        if prior_scale is not None:
            kw["prior_scale"] = float(prior_scale)
        config = EMDNConfig(**kw)
        return _with_progress(training.train_emdn, train, config, config.epochs, "E-MDN",
                              progress)
    if kind == "gp":
        from push_models.gp import GPConfig
        kw = {"seed": seed}
        if epochs is not None:
            kw["training_iters"] = epochs
        config = GPConfig(**kw)
        return _with_progress(training.train_gp, train, config, config.training_iters, "GP",
                              progress)
    if kind == "box2d":
        from push_models.box2d_fit import fit_box2d
        from push_models.box2d_model import Box2DConfig
        if len(train) < 2:
            raise CliError(f"box2d: only {len(train)} training transitions, need >= 2")
        config = Box2DConfig.from_world_config(push_length=float(np.median(train.push_length)))
        kw = {} if epochs is None else {"max_evals": epochs}
        model = fit_box2d(train.inputs(), train.targets(), config, **kw)
        return model, model.metadata["fit"]
    raise CliError(f"unknown model type {kind!r}: use emdn, gp or box2d")


def coverage_text(m: dict) -> str:
    """'57.1 / 79.4 %': world-frame fractions within 1 / 2 sigma of evaluate()'s metrics."""
    w = m["world"]
    return f"{100 * w['within_1sigma_all']:.1f} / {100 * w['within_2sigma_all']:.1f} %"


def evaluate_both(model, data: Transitions) -> tuple[dict, Optional[dict]]:
    """(metrics as the model predicts, raw metrics or None when it carries no calibration)."""
    from push_models.calibration import uncalibrated
    from push_models.training import evaluate
    metrics = evaluate(model, data.states, data.actions, data.next_states)
    if getattr(model, "calibration", None) is None:
        return metrics, None
    with uncalibrated(model):
        raw = evaluate(model, data.states, data.actions, data.next_states)
    return metrics, raw


def format_metrics(name: str, m: dict) -> str:
    w = m["world"]
    r = w["rmse"]
    return (f"{name:<28} {m['n']:>5} {r[0] * 1e3:>8.2f} {r[1] * 1e3:>8.2f} "
            f"{math.degrees(r[2]):>8.2f} {np.mean(w['nll']):>8.3f} "
            f"{100 * w['within_1sigma_all']:>6.1f}% {100 * w['within_2sigma_all']:>6.1f}% "
            f"{m['mean_uncertainty'] * 1e3:>8.2f}")


HEADER = (f"{'model':<28} {'n':>5} {'rmse x':>8} {'rmse y':>8} {'rmse th':>8} {'NLL':>8} "
          f"{'<1sig':>7} {'<2sig':>7} {'sigma':>8}\n{'':<28} {'':>5} {'(mm)':>8} {'(mm)':>8} "
          f"{'(deg)':>8} {'(nats)':>8} {'(68%)':>7} {'(95%)':>7} {'(mm)':>8}")


def train_main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="push_train", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--bags", nargs="+", required=True, help="bag directories or files")
    p.add_argument("--model", choices=("emdn", "gp", "box2d"), required=True)
    p.add_argument("--out", required=True, help="model file to write")
    p.add_argument("--lesion", nargs="*", default=[], metavar="XMIN,XMAX,YMIN,YMAX",
                   help="drop transitions that start in these rectangles (m, world)")
    p.add_argument("--epochs", type=int, help="E-MDN epochs (default 3000), GP iterations or "
                   "box2d fit simulations (default 40)")
    p.add_argument("--members", type=int, help="E-MDN ensemble size M (default 10)")
    p.add_argument("--hidden", help="E-MDN hidden layers, e.g. 20,20,20 (default) or 25")
    p.add_argument("--batch-size", type=int, help="E-MDN batch size (default 5)")
    p.add_argument("--no-adversarial", action="store_true", help="train without FGSM examples")
    p.add_argument("--no-calibrate", action="store_true",
                   help="keep the raw sigma (default: calibrate it on the validation part)")
    p.add_argument("--calibration-method", choices=("coverage", "mle"), default="coverage",
                   help="variance-scale rule (push_models.calibration; default coverage)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.ERROR, format="%(levelname)s %(name)s: %(message)s")
    try:
        hidden = None
        if args.hidden:
            try:
                hidden = [int(v) for v in args.hidden.split(",")]
            except ValueError:
                raise CliError(f"--hidden {args.hidden!r}: expected integers like 20,20,20") \
                    from None
        out = Path(args.out)
        if not out.parent.exists():
            raise CliError(f"--out {out}: folder {out.parent} does not exist")
        train, val, test, info = load_data(args.bags, args.lesion, args.seed, args.quiet)
        use = "unused: --no-calibrate" if args.no_calibrate else "for calibration"
        print(f"training {args.model} on {len(train)} transitions ({len(val)} validation, "
              f"{use}; {len(test)} held out for testing)")
        t0 = time.perf_counter()
        model, history = train_model(args.model, train, args.epochs, args.seed, args.members,
                                     hidden, args.batch_size, not args.no_adversarial,
                                     progress=not args.quiet,
                                     validation=None if args.no_calibrate else val,
                                     calibration_method=args.calibration_method)
        seconds = time.perf_counter() - t0
        meta = dict(info, train_seconds=seconds,
                    trained_at=time.strftime("%Y-%m-%dT%H:%M:%S%z"))
        record = history.get("calibration") if isinstance(history, dict) else None
        if record is not None and "skipped" in record:
            print(f"not calibrated: {record['skipped']}")
            meta["calibration"] = record
        elif record is not None:
            val_cal, val_raw = evaluate_both(model, val)
            record["validation_world"] = {"raw": val_raw["world"], "calibrated": val_cal["world"]}
            s = record["sigma_scale"]
            print(f"calibrated sigma on {len(val)} validation transitions ({record['method']}): "
                  f"x {s[0]:.3f} (dx), {s[1]:.3f} (dy), {s[2]:.3f} (dtheta); validation "
                  f"within 1 / 2 sigma raw {coverage_text(val_raw)}, calibrated "
                  f"{coverage_text(val_cal)} (ideal 68.3 / 95.4 %)")
        metrics, raw = evaluate_both(model, test)
        meta["held_out"] = metrics
        if raw is not None:
            meta["held_out_uncalibrated"] = raw
        from push_models.io import save_model
        save_model(model, out, metadata=meta)
        print(f"trained in {seconds:.1f} s; held-out evaluation:")
        print(HEADER)
        if raw is not None:
            print(format_metrics(out.name + " (raw)", raw))
            print(format_metrics(out.name + " (calibrated)", metrics))
        else:
            print(format_metrics(out.name, metrics))
        print(f"wrote {out}")
        return 0
    except (CliError, DatasetError, ValueError) as exc:
        print(f"push_train: error: {exc}", file=sys.stderr)
        return 2


def eval_main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="push_eval", description="Evaluate forward models on the "
                                "held-out transitions of bags, side by side; a calibrated model "
                                "gets two rows, its raw and its calibrated sigma.")
    p.add_argument("--model", nargs="+", required=True, help="model files (or 'physics', 'box2d')")
    p.add_argument("--bags", nargs="+", required=True)
    p.add_argument("--lesion", nargs="*", default=[], metavar="XMIN,XMAX,YMIN,YMAX")
    p.add_argument("--split", choices=("test", "all"), default="test",
                   help="evaluate on the seeded test part (default) or on every transition")
    p.add_argument("--seed", type=int, default=0, help="split seed (as used for training)")
    p.add_argument("--json", help="also write the metrics as JSON here")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.ERROR, format="%(levelname)s %(name)s: %(message)s")
    try:
        train, val, test, info = load_data(args.bags, args.lesion, args.seed, quiet=True)
        data = test if args.split == "test" else Transitions.concat([train, val, test])
        from push_models.io import load_forward_model
        results = {}
        print(f"{len(data)} transitions ({args.split}) from {', '.join(args.bags)}")
        print(HEADER)
        for path in args.model:
            try:
                model = load_forward_model(path)
            except (ValueError, OSError) as exc:
                raise CliError(str(exc)) from None
            m, raw = evaluate_both(model, data)
            results[path] = m
            if raw is None:
                print(format_metrics(Path(path).name, m))
                continue
            m["uncalibrated"] = raw
            m["calibration"] = model.describe().get("calibration")
            print(format_metrics(Path(path).name + " (raw)", raw))
            print(format_metrics(Path(path).name + " (calibrated)", m))
        if args.json:
            Path(args.json).write_text(json.dumps({"data": info, "split": args.split,
                                                   "models": results}, indent=2, default=float))
            print(f"wrote {args.json}")
        return 0
    except (CliError, DatasetError, ValueError) as exc:
        print(f"push_eval: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(train_main())
