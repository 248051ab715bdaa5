r"""Microseconds per E-MDN training step: the hand-derived trainer with private or public torch
calls, and autograd for reference (prints numbers).

    python bench/bench_emdn_step.py                       # paper's sizes, 7 repeats x 20 epochs
    python bench/bench_emdn_step.py --repeats 11 --epochs 30 --json out.json
    python bench/bench_emdn_step.py --prior-scale 0       # the paper's plain ensemble
    python bench/bench_emdn_step.py --no-autograd --only "_fused_adam_ + addcmul" \
        --repeats 40 --epochs 1       # the direct fused Adam against Adam.step(), many pairs

One training step updates all M members once (push_models.emdn_trainer.EMDNTrainer): with the
adversarial term it is a forward and input-gradient pass, a forward pass on [h; h_adv], the
parameter gradients and one Adam update of the flat parameter buffer. Sizes are EMDNConfig's
defaults, the paper's Experiment 1 (M = 10, 3 x 20 tanh, K = 1, batch 5, adversarial; randomized
prior functions beta = 1 unless --prior-scale 0) on 326 synthetic transitions (the paper's count),
so an epoch is 66 steps, the last one of a single row, as in ``fit``. The two calls under test:

* the optimiser step: ``torch._fused_adam_`` on the flat buffer (private; what
  push_models.emdn calls where it gives the public optimiser's numbers) or the public
  ``torch.optim.Adam(fused=True).step()`` on the flat parameter with its ``.grad`` set, which
  runs the same kernel after its hooks, profiler range and state bookkeeping;
* the tanh derivative: ``torch.ops.aten.tanh_backward(g, a)`` (private), or g (1 - a^2)
  written with public ops, as ``torch.addcmul(1, a, a, value=-1) * g`` (two ops, the same
  bits as tanh_backward) or as the Python expression ``g * (1 - a * a)`` (three ops and a
  scalar wrapped per call).

Each variant alone separates the cost of each private call; the ratio ``all public / variant``
says how much faster a private call makes the whole step (the issue keeps a private call only
at 1.3x or more). Autograd with torch.optim.Adam (fused, foreach) is the reference the
hand-derived gradients are measured against. Repeats are interleaved across the variants so a
change of machine load hits all of them alike; the figure is the median over repeats of the
mean time per step, on one torch thread, both in wall time and in the thread's CPU time
(which leaves out the waits for a core when other processes load the machine).
"""
from __future__ import annotations

import argparse
import copy
import os
import statistics
import time

import numpy as np
import torch

from bench.common import write_json
from push_models.emdn import EMDNConfig, EnsembleMDN
from push_models.emdn_trainer import EMDNTrainer
from push_models.synthetic import SyntheticPushWorld
from push_models.training import transitions_to_xy

_TANH = {
    "private": lambda g, a, one: torch.ops.aten.tanh_backward(g, a),
    "addcmul": lambda g, a, one: torch.addcmul(one, a, a, value=-1.0).mul_(g),
    "expression": lambda g, a, one: g * (1 - a * a),
}
_TANH_NAMES = {"private": "aten.tanh_backward", "addcmul": "addcmul(1, a, a, -1) * g",
               "expression": "g * (1 - a * a)"}
_ADAM_NAMES = {True: "torch._fused_adam_", False: "Adam(fused=True).step()"}


class _HandTrainer(EMDNTrainer):
    """The hand-derived trainer with the optimiser step (direct kernel call or not) and the
    tanh derivative (a key of _TANH) chosen."""

    def __init__(self, model, direct_adam: bool, tanh: str):
        super().__init__(model, direct_adam=direct_adam)
        self.tanh_backward = _TANH[tanh]

    def act_backward(self, g, a):
        if self.tanh:
            return self.tanh_backward(g, a, self.one)
        return super().act_backward(g, a)


class _AutogradTrainer:
    """Reference: the same loss through autograd (``member_nll``) and torch.optim.Adam."""

    def __init__(self, model, **adam_kwargs):
        self.c = model.config
        self.flat = model.flat.clone().requires_grad_(True)
        self.ref = copy.copy(model)
        self.ref.weights, self.ref.biases = model._views(self.flat)
        self.opt = torch.optim.Adam([self.flat], lr=self.c.lr, **adam_kwargs)

    def step(self, h, y, scale):
        del scale  # member_nll is already the batch mean
        hh = h.clone().requires_grad_(True)
        g_h, = torch.autograd.grad(self.ref.member_nll(hh, y).sum(), hh)
        h_adv = (h + self.c.adversarial_eps * torch.sign(g_h)).detach()
        self.opt.zero_grad()
        (self.ref.member_nll(h, y) + self.ref.member_nll(h_adv, y)).sum().backward()
        self.opt.step()


PUBLIC = (False, "addcmul")  # the public replacement of both private calls


def _name(direct_adam, tanh):
    return f"{_ADAM_NAMES[direct_adam]} + {_TANH_NAMES[tanh]}"


def _variants(autograd: bool):
    """name -> (trainer factory, runs without autograd)."""
    out = {"push_models.emdn_trainer.EMDNTrainer as it is now": (EMDNTrainer, True)}
    private = hasattr(torch, "_fused_adam_") and hasattr(torch.ops.aten, "tanh_backward")
    for direct_adam in (True, False):
        for tanh in ("private", "addcmul", "expression"):
            if private or (not direct_adam and tanh != "private"):
                out[_name(direct_adam, tanh)] = (
                    lambda m, d=direct_adam, t=tanh: _HandTrainer(m, d, t), True)
    if autograd:
        out["autograd + Adam(fused=True)"] = (lambda m: _AutogradTrainer(m, fused=True), False)
        out["autograd + Adam(foreach=True)"] = (lambda m: _AutogradTrainer(m, foreach=True),
                                                False)
    return out


def _data(n: int, seed: int):
    """Normalised training inputs [n, 6] and targets [n, 3] from push_models.synthetic."""
    d = SyntheticPushWorld().sample(n, np.random.default_rng(seed))
    X, Y = (torch.as_tensor(a, dtype=torch.float32)
            for a in transitions_to_xy(d["states"], d["actions"], d["next_states"]))
    return (X - X.mean(0)) / X.std(0), (Y - Y.mean(0)) / Y.std(0)


def _epoch_batches(Xn, Yn, M, batch_size, generator):
    """One epoch's batches as ``fit`` draws them: a permutation per member, then splits."""
    perm = torch.argsort(torch.rand(M, Xn.shape[0], generator=generator), dim=1)
    return [(h, y, torch.tensor(1.0 / h.shape[1]))
            for h, y in zip(Xn[perm].split(batch_size, 1), Yn[perm].split(batch_size, 1))]


def _time_epochs(trainer, epochs, no_grad):
    """(wall, thread CPU) seconds per step over the given epochs (each a list of batches)."""
    steps = sum(len(e) for e in epochs)
    t0, c0 = time.perf_counter(), time.thread_time()
    with torch.set_grad_enabled(not no_grad):
        for batches in epochs:
            for h, y, scale in batches:
                trainer.step(h, y, scale)
    return (time.perf_counter() - t0) / steps, (time.thread_time() - c0) / steps


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=7, help="timed repeats per variant (median)")
    ap.add_argument("--epochs", type=int, default=20,
                    help="epochs per repeat (66 steps each at 326 rows, batch 5)")
    ap.add_argument("--n-train", type=int, default=326, help="training rows (paper: 326)")
    ap.add_argument("--prior-scale", type=float, default=EMDNConfig.prior_scale,
                    help="beta of the randomized prior functions (0: the paper's ensemble)")
    ap.add_argument("--no-autograd", action="store_true", help="skip the autograd references")
    ap.add_argument("--only", nargs="+", metavar="TEXT",
                    help="time only the variants whose name contains one of these (the "
                         "all-public step is always timed: the ratios refer to it)")
    ap.add_argument("--json", help="also write the numbers to this file")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    cfg = EMDNConfig(prior_scale=args.prior_scale)
    Xn, Yn = _data(args.n_train, seed=0)
    gen = torch.Generator().manual_seed(1)
    epochs = [_epoch_batches(Xn, Yn, cfg.n_members, cfg.batch_size, gen)
              for _ in range(args.epochs)]
    steps = sum(len(e) for e in epochs)
    print(f"torch {torch.__version__}, 1 thread, {os.cpu_count()} CPUs, load average "
          f"{os.getloadavg()[0]:.2f}; M={cfg.n_members}, hidden={cfg.hidden}, "
          f"K={cfg.n_mixtures}, batch {cfg.batch_size}, prior_scale {cfg.prior_scale}; "
          f"{args.repeats} repeats x {steps} steps", flush=True)
    variants = _variants(not args.no_autograd)
    if args.only:
        variants = {name: v for name, v in variants.items()
                    if name == _name(*PUBLIC) or any(text in name for text in args.only)}
    trainers = {}
    for name, (make, no_grad) in variants.items():
        trainers[name] = (make(EnsembleMDN(cfg)), no_grad)
        _time_epochs(trainers[name][0], epochs[:1], no_grad)  # warm-up
    times = {name: [] for name in variants}
    for _ in range(args.repeats):
        for name, (trainer, no_grad) in trainers.items():
            times[name].append(_time_epochs(trainer, epochs, no_grad))
    wall = {name: statistics.median(w for w, _ in t) * 1e6 for name, t in times.items()}
    cpu = {name: statistics.median(c for _, c in t) * 1e6 for name, t in times.items()}
    ref = _name(*PUBLIC)
    print(f"{'variant':50s} {'wall us/step':>12s} {'CPU us/step':>12s} {'public/this (CPU)':>18s}")
    for name in variants:
        print(f"{name:50s} {wall[name]:12.1f} {cpu[name]:12.1f} {cpu[ref] / cpu[name]:17.2f}x")
    verdicts = {}
    for label, faster in (("torch._fused_adam_", _name(True, PUBLIC[1])),
                          ("aten.tanh_backward", _name(PUBLIC[0], "private"))):
        if faster in cpu:
            verdicts[label] = cpu[ref] / cpu[faster]
            print(f"{label} alone makes the whole step {verdicts[label]:.2f}x faster than its "
                  f"public replacement (CPU time; issue 16 keeps a private call at >= 1.3x)")
    print(f"load average at the end {os.getloadavg()[0]:.2f}. Wall time includes the waits for "
          f"a core that other processes cause; the thread's CPU time leaves them out and is the "
          f"figure to compare (public/this: how much faster than the all-public step).")
    results = {"torch": torch.__version__, "steps_per_repeat": steps, "repeats": args.repeats,
               "prior_scale": cfg.prior_scale, "wall_us_per_step": wall,
               "cpu_us_per_step": cpu, "private_speedup": verdicts, "loadavg_end": os.getloadavg()}
    if args.json:
        write_json(args.json, results)
    return results


if __name__ == "__main__":
    main()
