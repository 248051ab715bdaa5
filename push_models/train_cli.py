"""push_train and push_eval: forward models from bags, and their held-out evaluation.

    push_train --bags data/run1 data/run2 --model emdn|gp|box2d|analytic|hybrid
               --out models/emdn.pt [--epochs 3000] [--no-calibrate]
               [--calibration-method coverage|mle] [--box-size SX SY]
    push_eval --model models/emdn.pt models/gp.pt --bags data/run3 [--json eval.json]

Transitions come from the bags' /push_result messages (push_models.dataset; the pushed box's
size from the bags' /box/info, or ``--box-size``). The split into training, validation and test
rows is seeded and stable (a row's part depends on the row only). Training goes through the one
training path (push_models.training.train_model): the training part, and the learned models'
sigma calibrated on the validation part, or by cross-validation when it is too small (a few
dozen real pushes; push_models.calibration; ``--no-calibrate`` keeps the raw sigma); the
held-out metrics in the model file and printed at the end use the test part, raw and
calibrated. A saved model records its bags with their SHA-256, the counts, the calibration and
the metrics. push_eval's JSON gives per model the position error (RMS of the box centre's
error, m) and the yaw error (RMS, rad) beside the per-dimension figures.
"""
from __future__ import annotations

import argparse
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
              quiet: bool = False, box_size: Optional[Sequence[float]] = None):
    """Read, lesion and split the transitions of ``bags``; returns (data, train, val, test,
    info): ``data`` every usable transition once; ``test`` what is evaluated as held out (of a
    tiny data set the validation rows as well, or the training rows: ``info``'s
    ``evaluated_on`` says which)."""
    try:
        data, report = read_transitions(list(bags), box_size=box_size)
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
    from push_common.provenance import relative
    from push_models.io import sha256_of  # torch-heavy: after the cheap checks
    info = {
        "bags": [{"path": relative(Path(b).resolve()), "sha256": sha256_of(b)}
                 for b in bags if Path(b).exists()],
        "left_out": report.left_out,
        "transitions": len(data), "lesioned": removed, "lesion_regions": [list(r) for r in
                                                                          regions],
        "split": {"fractions": list(SPLIT), "seed": seed, "train": len(train),
                  "validation": len(val), "test": len(test), "evaluated_on": held_out},
        "skipped": dict(report.skipped),
        "box_size": list(data.box_size), "pusher_radius": data.pusher_radius,
        "push_length": {"min": float(data.push_length.min()),
                        "max": float(data.push_length.max())} if len(data) else None,
    }
    return data, train, val, test, info


def train_model(kind: str, train: Transitions, epochs: Optional[int] = None, seed: int = 0,
                members: Optional[int] = None, hidden: Optional[Sequence[int]] = None,
                batch_size: Optional[int] = None, adversarial: bool = True,
                progress: bool = True, validation: Optional[Transitions] = None,
                calibration_method: str = "coverage", prior_scale: Optional[float] = None,
                calibrate: bool = True, place_field: bool = False, fold_workers: int = 1,
                yaw_harmonics: Optional[Sequence[int]] = None,
                place_field_lengths: bool = False):
    """push_models.training.train_model with these settings and, with ``progress``, a tqdm bar
    of the epochs; returns (model, history)."""
    from push_models.training import KINDS, TrainingConfig
    from push_models.training import train_model as train_one
    if kind not in KINDS:
        raise CliError(f"unknown model type {kind!r}: use one of {', '.join(KINDS)}")
    cfg = TrainingConfig(epochs=epochs, seed=seed, members=members,
                         hidden=tuple(hidden) if hidden else None, batch_size=batch_size,
                         adversarial=adversarial, prior_scale=prior_scale,
                         calibrate=calibrate and validation is not None,
                         calibration_method=calibration_method, place_field=place_field,
                         place_field_lengths=place_field_lengths,
                         fold_workers=fold_workers,
                         yaw_harmonics=tuple(yaw_harmonics) if yaw_harmonics else None)
    if not progress or kind in ("box2d", "analytic"):
        return train_one(kind, train, cfg, validation)
    from tqdm import tqdm
    total = epochs if epochs is not None else (150 if kind == "gp" else 3000)
    bar = tqdm(total=total, desc=kind, unit="epoch", dynamic_ncols=True,
               disable=not sys.stderr.isatty() and total < 1)

    def update(epoch, loss):
        bar.update(1)
        if epoch % 10 == 0 or epoch == total:
            bar.set_postfix(loss=f"{loss:.4f}")
    try:
        return train_one(kind, train, cfg, validation, progress=update)
    finally:
        bar.close()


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


def error_summary(m: dict) -> dict:
    """The position error (RMS of the box centre's distance from where it went, m) and the yaw
    error (RMS, rad) of evaluate()'s world-frame metrics."""
    r = m["world"]["rmse"]
    return {"position_rmse": float(math.hypot(r[0], r[1])), "yaw_rmse": float(r[2])}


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
    p.add_argument("--model", choices=("emdn", "gp", "box2d", "analytic", "hybrid"),
                   required=True, help="emdn, gp; box2d (its frictions fitted); analytic (the "
                   "quasi-static model, its two parameters fitted); hybrid (analytic + E-MDN)")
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
    p.add_argument("--box-size", nargs=2, type=float, metavar=("SX", "SY"),
                   help="the pushed box's size (m) instead of the bags' /box/info")
    p.add_argument("--place-field", action="store_true",
                   help="hybrid: add a variance over the table fitted on out-of-fold errors, and "
                   "the doubt where the data have no pushes (push_models.place_field; "
                   "cross-validation folds cost 5 more trainings)")
    p.add_argument("--place-field-lengths", action="store_true",
                   help="with --place-field: the field grows with the push length, (L / "
                        "L_ref)^q, q in 0, 1, 2 chosen by the held-out likelihood (not in the "
                        "paper)")
    p.add_argument("--fold-workers", type=int, default=1,
                   help="processes that train the cross-validation's folds at once (place "
                        "field, or calibration on few validation pushes); the same model with "
                        "any number (default 1)")
    p.add_argument("--yaw-harmonics", nargs="+", type=int, metavar="K",
                   help="emdn, hybrid: add sin(K theta) and cos(K theta) of the box's world yaw "
                        "to the network's inputs (not in the paper; 4: a table that repeats "
                        "every 90 deg)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.ERROR, format="%(levelname)s %(name)s: %(message)s")
    try:
        if args.place_field and args.model != "hybrid":
            raise CliError(f"--place-field is for --model hybrid, not {args.model}")
        if args.place_field_lengths and not args.place_field:
            raise CliError("--place-field-lengths needs --place-field")
        if args.yaw_harmonics and args.model not in ("emdn", "hybrid"):
            raise CliError(f"--yaw-harmonics is for --model emdn or hybrid, not {args.model}")
        if args.yaw_harmonics:               # EMDNConfig's own check, before the data load
            from push_models.emdn import EMDNConfig
            EMDNConfig(yaw_harmonics=tuple(args.yaw_harmonics))
        if args.fold_workers < 1:
            raise CliError(f"--fold-workers must be >= 1, got {args.fold_workers}")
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
        _, train, val, test, info = load_data(args.bags, args.lesion, args.seed, args.quiet,
                                              args.box_size)
        use = "unused: --no-calibrate" if args.no_calibrate else "for calibration"
        print(f"training {args.model} on {len(train)} transitions ({len(val)} validation, "
              f"{use}; {len(test)} held out for testing)")
        t0 = time.perf_counter()
        model, history = train_model(args.model, train, args.epochs, args.seed, args.members,
                                     hidden, args.batch_size, not args.no_adversarial,
                                     progress=not args.quiet, validation=val,
                                     calibration_method=args.calibration_method,
                                     calibrate=not args.no_calibrate,
                                     place_field=args.place_field,
                                     fold_workers=args.fold_workers,
                                     yaw_harmonics=args.yaw_harmonics,
                                     place_field_lengths=args.place_field_lengths)
        seconds = time.perf_counter() - t0
        meta = dict(info, train_seconds=seconds,
                    trained_at=time.strftime("%Y-%m-%dT%H:%M:%S%z"))
        record = history.get("calibration") if isinstance(history, dict) else None
        if record is not None and "skipped" in record:
            print(f"not calibrated: {record['skipped']}")
            meta["calibration"] = record
        elif record is not None:
            s = record["sigma_scale"]
            scales = f"x {s[0]:.3f} (dx), {s[1]:.3f} (dy), {s[2]:.3f} (dtheta)"
            if "cross-validation" in record.get("how", ""):
                raw_c, cal_c = record["raw"], record["calibrated"]
                print(f"calibrated sigma by {record['how']} ({record['method']}): {scales}; "
                      f"out-of-fold within 1 / 2 sigma raw "
                      f"{100 * raw_c['within_1sigma_all']:.1f} / "
                      f"{100 * raw_c['within_2sigma_all']:.1f} %, calibrated "
                      f"{100 * cal_c['within_1sigma_all']:.1f} / "
                      f"{100 * cal_c['within_2sigma_all']:.1f} % (ideal 68.3 / 95.4 %)")
            else:
                val_cal, val_raw = evaluate_both(model, val)
                record["validation_world"] = {"raw": val_raw["world"],
                                              "calibrated": val_cal["world"]}
                print(f"calibrated sigma on {len(val)} validation transitions "
                      f"({record['method']}): {scales}; validation within 1 / 2 sigma raw "
                      f"{coverage_text(val_raw)}, calibrated {coverage_text(val_cal)} "
                      f"(ideal 68.3 / 95.4 %)")
        place = history.get("place_field") if isinstance(history, dict) else None
        if place is not None:
            meta["place_field"] = place
            if "skipped" in place:
                print(f"no place field: {place['skipped']}")
            else:
                top = model.place.describe()["max_var"]
                print(f"place field from {place['how']}: bandwidth {place['bandwidth']} m, "
                      f"largest extra sigma {1e3 * max(top[0], top[1]) ** 0.5:.1f} mm, "
                      f"{top[2] ** 0.5:.3f} rad; held-out NLL {place['nll_without']:.3f} -> "
                      f"{place['nll_with']:.3f}")
        cov = None if place is None else place.get("coverage")
        if cov is not None:
            sig = cov["prior_sigma"]
            print(f"doubt where the data have no pushes (bandwidth {cov['bandwidth']} m): "
                  f"up to {1e3 * max(sig[0], sig[1]):.1f} mm, {sig[2]:.3f} rad")
        if history.get("trained_on") == "training + validation":
            print(f"trained on the training and validation parts ({history['n_transitions']} "
                  "transitions: too few validation pushes to hold out for calibration)")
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
    p.add_argument("--box-size", nargs=2, type=float, metavar=("SX", "SY"),
                   help="the pushed box's size (m) instead of the bags' /box/info")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.ERROR, format="%(levelname)s %(name)s: %(message)s")
    try:
        every, _, _, test, info = load_data(args.bags, args.lesion, args.seed, quiet=True,
                                            box_size=args.box_size)
        # (of a tiny data set the held-out part holds the validation rows too: "all" is not
        # the parts concatenated)
        data = test if args.split == "test" else every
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
            m.update(error_summary(m))
            results[path] = m
            if raw is None:
                print(format_metrics(Path(path).name, m))
                continue
            m["uncalibrated"] = raw
            m["calibration"] = model.describe().get("calibration")
            print(format_metrics(Path(path).name + " (raw)", raw))
            print(format_metrics(Path(path).name + " (calibrated)", m))
        if args.json:
            from push_common import provenance
            run = provenance.current()
            run.add_data(b for b in args.bags if Path(b).exists())
            run.add_seeds(split_seed=args.seed)
            provenance.write_json(args.json, {"data": info, "split": args.split,
                                              "models": results}, run.record())
            print(f"wrote {args.json}")
        return 0
    except (CliError, DatasetError, ValueError) as exc:
        print(f"push_eval: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(train_main())
