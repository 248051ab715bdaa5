"""Training of the E-MDN (push_models.emdn) with hand-derived gradients and no autograd graph.

:func:`fit_emdn` is how an :class:`~push_models.emdn.EnsembleMDN` is trained (the trainer
depends on the model; the model does not know its trainer). One optimiser step updates all M
members of the ensemble at once, on the flat parameter buffer: the loss per member is
NLL(h) + NLL(h_adv) with the fast-gradient-sign adversarial input, its gradient written out
layer by layer (checked against autograd in test/unit/test_models_emdn.py). Why by hand: at the
paper's setting (326 transitions, batch 5, 3000 epochs) training is about 200 000 sequential
steps on tiny tensors, where autograd's per-op overhead dominates (bench/bench_emdn_step.py;
bench/RESULTS.md).

**Residual targets (the hybrid model, push_models.hybrid).** When the ensemble learns what a
differentiable base model ``a(h)`` misses, its target is ``r = y - a(h)``, which moves with the
input. The adversarial example is then the whole model's: with ``J = d a / d h`` per training
row (normalised units, [n, 3, 8]) the input gradient of ``NLL(y - a(h) | h)`` is
``g_h + (d NLL / d mu) J`` (d NLL / d r = -d NLL / d mu), and the adversarial row's target is
``r - J (h_adv - h)``, first order in the FGSM step as FGSM itself is
(test/unit/test_models_hybrid.py checks both against autograd through the base model).
"""
from __future__ import annotations

import contextlib
import functools
import logging
import math
import time
from typing import Callable, Optional

import numpy as np
import torch

from push_models.base import CPU, training_tensors
from push_models.emdn import EnsembleMDN

_LOG = logging.getLogger(__name__)


class EMDNTrainer:
    """Hand-differentiated, all-members-at-once training loop of an :class:`EnsembleMDN`.

    Per step, with ``a_0 = h`` [M, B, 8] and ``out`` the last layer:

    1. (adversarial) forward on h, backward to the input only, ``h_adv = h + eps*sign(g_h)``
       (with a base model's Jacobian J [M, B, 3, 8], the residual form of the module docstring);
    2. forward on ``[h; h_adv]`` [M, 2B, 8], backward into the flat gradient buffer, each half
       weighted by 1/B (the loss is the sum of the two batch means);
    3. one Adam update of the flat parameter buffer: torch.optim.Adam(fused=True)'s kernel.

    Args:
        model: the model whose ``flat`` buffer is trained in place.
        direct_adam: call the fused Adam kernel directly (:func:`_direct_adam_available`) or,
            False, through ``torch.optim.Adam(fused=True).step()``; None: directly where this
            torch's kernel gives the public optimiser's numbers. Both paths give the same bits.
    """

    def __init__(self, model: EnsembleMDN, direct_adam: Optional[bool] = None):
        self.m = model
        c = model.config
        self.c = c
        self.K = c.n_mixtures
        self.floor = torch.tensor(float(c.min_sigma))
        self.one = torch.tensor(1.0)
        self.eps = torch.tensor(float(c.adversarial_eps))
        self.grad = torch.zeros_like(model.flat)
        self.gW, self.gb = model._views(self.grad)
        self.WT = [w.transpose(1, 2) for w in model.weights]  # views: follow in-place updates
        self.direct_adam = _direct_adam_available() if direct_adam is None else direct_adam
        if self.direct_adam:
            self.exp_avg = torch.zeros_like(model.flat)
            self.exp_avg_sq = torch.zeros_like(model.flat)
            self.step_t = torch.zeros((), dtype=torch.float32)
        else:
            model.flat.grad = self.grad  # param_grad writes into it; run() detaches it again
            self.opt = torch.optim.Adam([model.flat], lr=c.lr, betas=_ADAM_BETAS, eps=_ADAM_EPS,
                                        fused=True)
        self.tanh = c.activation == "tanh"
        prior = model.prior_views()
        self.prior = None
        if prior is not None:  # fixed: (W1, b1, beta W2, W1^T, beta W2^T), no gradient of its own
            W1, b1, W2 = prior
            W2b = W2 * float(c.prior_scale)
            self.prior = (W1, b1, W2b, W1.transpose(1, 2).contiguous(),
                          W2b.transpose(1, 2).contiguous())
        self.mean_slice = slice(self.K if self.K > 1 else 0, 4 * self.K if self.K > 1 else 3)

    # output gradient -------------------------------------------------------------
    def head_grad(self, out, y, scale):
        """d(sum over rows of NLL * scale)/d out, [M, R, n_out]; y [M, R, 3], scale 0-dim."""
        K, floor = self.K, self.floor
        if K == 1:
            e = torch.exp(out)[..., 3:]             # exp of the whole block: contiguous, fast
            inv = torch.add(e, floor).reciprocal_()
            z = torch.sub(y, out[..., :3]).mul_(inv)
            inv.mul_(scale)
            g_mu = torch.mul(z, inv).neg_()
            g_ls = torch.addcmul(self.one, z, z, value=-1.0).mul_(e).mul_(inv)
            return torch.cat((g_mu, g_ls), -1)
        M, R = out.shape[0], out.shape[1]
        logits = out[..., :K]
        mu = out[..., K:4 * K].reshape(M, R, K, 3)
        e = torch.exp(out[..., 4 * K:]).reshape(M, R, K, 3)
        inv = 1.0 / (e + floor)
        z = (y.unsqueeze(2) - mu) * inv
        log_pi = torch.log_softmax(logits, -1)
        lp = log_pi + (-0.5 * z * z + torch.log(inv)).sum(-1)
        r = torch.softmax(lp, -1)                                        # responsibilities
        g_a = (log_pi.exp() - r) * scale
        rr = r.unsqueeze(-1)
        g_mu = -(rr * z * inv) * scale
        g_ls = rr * (1.0 - z * z) * e * inv * scale
        return torch.cat((g_a, g_mu.reshape(M, R, 3 * K), g_ls.reshape(M, R, 3 * K)), -1)

    def forward(self, h):
        """Activations [a_0 .. a_{L-1}] (and, with the prior, its hidden ReLU activation
        [M, R, P] last) and output; h [M, R, 8]. The prior's beta p(h) [M, R, 3] is added to
        every component's mean: d out / d (network output) stays the identity."""
        acts = [h]
        a = h
        W, b = self.m.weights, self.m.biases
        L = len(W)
        act = torch.tanh if self.tanh else torch.relu
        for i in range(L - 1):
            a = act(torch.baddbmm(b[i], a, W[i]))
            acts.append(a)
        out = torch.baddbmm(b[L - 1], a, W[L - 1])
        if self.prior is not None:
            W1, b1, W2b = self.prior[:3]
            ap = torch.relu(torch.baddbmm(b1, h, W1))
            p = torch.bmm(ap, W2b)
            out[..., self.mean_slice] += p if self.K == 1 else p.repeat(1, 1, self.K)
            acts.append(ap)
        return acts, out

    def act_backward(self, g, a):
        """Gradient through the activation, from its output ``a``: g (1 - a^2) for tanh (one
        addcmul and one mul, the same bits as autograd's tanh backward), g [a > 0] for ReLU."""
        if self.tanh:
            return torch.addcmul(self.one, a, a, value=-1.0).mul_(g)
        return g * (a > 0)

    def input_grad(self, acts, g):
        """Gradient w.r.t. the input a_0 given the output gradient g (through the network
        and, with one, the prior)."""
        WT = self.WT
        g_out = g
        for i in range(len(WT) - 1, 0, -1):
            g = self.act_backward(torch.bmm(g, WT[i]), acts[i])
        g_h = torch.bmm(g, WT[0])
        if self.prior is not None:
            W1T, W2bT = self.prior[3:]
            g_mu = g_out[..., self.mean_slice]
            if self.K > 1:  # the same prior in every component's mean: sum their gradients
                g_mu = g_mu.reshape(g_mu.shape[0], g_mu.shape[1], self.K, 3).sum(2)
            g_ap = torch.bmm(g_mu, W2bT).mul_(acts[-1] > 0)
            g_h = g_h.baddbmm_(g_ap, W1T)
        return g_h

    def param_grad(self, acts, g):
        """Write parameter gradients into the flat gradient buffer."""
        WT, gW, gb = self.WT, self.gW, self.gb
        for i in range(len(WT) - 1, -1, -1):
            torch.bmm(acts[i].transpose(1, 2), g, out=gW[i])
            torch.sum(g, 1, keepdim=True, out=gb[i])
            if i:
                g = self.act_backward(torch.bmm(g, WT[i]), acts[i])

    def mean_grad(self, g_out):
        """d NLL / d mu [M, R, 3] (the mixture's components summed) from an output gradient."""
        g_mu = g_out[..., self.mean_slice]
        if self.K > 1:
            g_mu = g_mu.reshape(g_mu.shape[0], g_mu.shape[1], self.K, 3).sum(2)
        return g_mu

    def adversarial(self, h, y, jac=None):
        """(h_adv, y_adv): h_adv = h + eps * sign(d NLL_m / d h) per member; h [M, B, 8],
        y [M, B, 3]. With ``jac`` [M, B, 3, 8] (a base model's Jacobian, module docstring) the
        gradient and the target are the residual model's; without, y_adv is y."""
        acts, out = self.forward(h)
        g_out = self.head_grad(out, y, self.one)
        g = self.input_grad(acts, g_out)
        if jac is None:
            return torch.addcmul(h, torch.sign(g), self.eps), y
        g = g + torch.einsum("mbk,mbkd->mbd", self.mean_grad(g_out), jac)
        step = torch.sign(g).mul_(self.eps)
        return h + step, y - torch.einsum("mbkd,mbd->mbk", jac, step)

    def step(self, h, y, scale, jac=None):
        """One optimiser step on h [M, B, 8], y [M, B, 3]; scale: 0-dim tensor 1/B; jac: an
        optional base model's Jacobian [M, B, 3, 8] (module docstring)."""
        if self.c.adversarial:
            h_adv, y_adv = self.adversarial(h, y, jac)
            h = torch.cat((h, h_adv), 1)
            y = torch.cat((y, y_adv), 1)
        acts, out = self.forward(h)
        self.param_grad(acts, self.head_grad(out, y, scale))
        if self.direct_adam:
            self.step_t += 1
            _fused_adam(self.m.flat, self.grad, self.exp_avg, self.exp_avg_sq, self.step_t,
                        self.c.lr)
        else:
            self.opt.step()

    def full_nll(self, Xn, Yn) -> float:
        """Mean over members and rows of the clean NLL (with the Gaussian constant)."""
        with torch.no_grad():
            nll = self.m.member_nll(Xn, Yn)
        return float(nll.mean()) + 1.5 * math.log(2 * math.pi)

    def run(self, Xn, Yn, generator, progress, jac=None):
        """``config.epochs`` epochs on normalised inputs Xn [n, 8] and targets Yn [n, 3]
        (``jac``: an optional base model's Jacobian [n, 3, 8], normalised units)."""
        c = self.c
        M, n = c.n_members, Xn.shape[0]
        history = {"epoch_nll": [], "steps": 0}
        steps = 0
        scales = {}
        with torch.no_grad(), _detach_grad_after(self.m.flat):
            for epoch in range(1, c.epochs + 1):
                perm = torch.argsort(torch.rand(M, n, generator=generator), dim=1)
                jacs = (jac[perm].split(c.batch_size, 1) if jac is not None
                        else [None] * ((n + c.batch_size - 1) // c.batch_size))
                for h, y, j in zip(Xn[perm].split(c.batch_size, 1),
                                   Yn[perm].split(c.batch_size, 1), jacs):
                    B = h.shape[1]
                    scale = scales.get(B)
                    if scale is None:
                        scale = scales[B] = torch.tensor(1.0 / B)
                    self.step(h, y, scale, j)
                    steps += 1
                nll = self.full_nll(Xn, Yn)
                if not math.isfinite(nll):
                    raise FloatingPointError(
                        f"E-MDN training diverged at epoch {epoch} (NLL {nll})")
                history["epoch_nll"].append(nll)
                if progress is not None:
                    progress(epoch, nll)
        history["steps"] = steps
        if history["epoch_nll"]:
            _LOG.info("E-MDN trained: %d epochs, %d steps, final NLL %.4f", c.epochs, steps,
                      history["epoch_nll"][-1])
        return history


# The optimiser step: the one private call kept. torch.optim.Adam(fused=True).step() reaches its
# kernel, torch._fused_adam_, through hooks, a profiler range and per-step bookkeeping in Python;
# on these tiny tensors the direct call makes the whole training step at least the 1.3x faster
# that issue 16 asks of a private call (python bench/bench_emdn_step.py --no-autograd --only
# "_fused_adam_ + addcmul" --repeats 40 --epochs 1; figures in bench/RESULTS.md). The trainer
# calls the kernel directly only where this torch has it and it gives Adam(fused=True)'s numbers
# bit for bit (checked once, on a small tensor), and uses the public optimiser otherwise, so a
# torch release that changes the private call costs speed, never correctness.
_ADAM_BETAS = (0.9, 0.999)
_ADAM_EPS = 1e-8


def _fused_adam(param, grad, exp_avg, exp_avg_sq, step, lr) -> None:
    """One Adam update in place (torch.optim.Adam's formula, no weight decay); ``step`` is the
    0-dim float32 count already including this step."""
    torch._fused_adam_([param], [grad], [exp_avg], [exp_avg_sq], [], [step], lr=lr,
                       beta1=_ADAM_BETAS[0], beta2=_ADAM_BETAS[1], weight_decay=0.0,
                       eps=_ADAM_EPS, amsgrad=False, maximize=False)


@functools.cache
def _direct_adam_available() -> bool:
    """Whether :func:`_fused_adam` works on this torch and equals torch.optim.Adam(fused=True)
    bit for bit over a few steps."""
    g = torch.Generator().manual_seed(0)
    grads = [torch.randn(37, generator=g) for _ in range(3)]
    public = torch.randn(37, generator=g)
    direct = public.clone()
    public.grad = torch.empty_like(public)
    opt = torch.optim.Adam([public], lr=1e-2, betas=_ADAM_BETAS, eps=_ADAM_EPS, fused=True)
    m, v, step = torch.zeros_like(direct), torch.zeros_like(direct), torch.zeros(())
    for grad in grads:
        public.grad.copy_(grad)
        opt.step()
    try:
        for grad in grads:
            step += 1
            _fused_adam(direct, grad, m, v, step, 1e-2)
    except (AttributeError, RuntimeError, TypeError) as e:
        _LOG.info("E-MDN training uses torch.optim.Adam(fused=True).step(): %s", e)
        return False
    if not torch.equal(direct, public):
        _LOG.info("E-MDN training uses torch.optim.Adam(fused=True).step(): the direct fused "
                  "call gives other numbers on this torch")
        return False
    return True


@contextlib.contextmanager
def _detach_grad_after(param: torch.Tensor):
    """Leave ``param`` without a ``.grad`` afterwards (the public optimiser's path sets one)."""
    try:
        yield
    finally:
        param.grad = None


def fit_emdn(model: EnsembleMDN, inputs, targets,
             progress: Optional[Callable[[int, float], None]] = None,
             generator: Optional[torch.Generator] = None, num_threads: Optional[int] = 1,
             jacobian: Optional[Callable[[torch.Tensor], torch.Tensor]] = None) -> dict:
    """Train all members of ``model`` together on inputs [n, 6] and box-frame deltas [n, 3].

    Sets the normalisation from the data, then runs ``config.epochs`` epochs of Adam on
    ``NLL + NLL_adv`` per member (push_models.emdn module docstring).

    Args:
        model: the ensemble, trained in place (a previous calibration is removed).
        inputs: [n, 6] array-like ``[x, y, theta, s, alpha, L]`` (the network sees their
            features, :meth:`EnsembleMDN.network_inputs`).
        targets: [n, 3] box-frame deltas (push_common.geometry.state_delta_box), or residuals
            of a base model.
        progress: called as ``progress(epoch, mean_nll)`` after every epoch (1-based).
        generator: torch.Generator for the shuffling; default seeded by ``config.seed + 1``.
        num_threads: torch intra-op threads during training (1 is fastest for these tiny
            tensors; restored afterwards); None leaves the setting alone.
        jacobian: for residual targets, ``jacobian(features [n, 8]) -> [n, 3, 8]``, the base
            model's d a / d features in raw units (module docstring); None: plain targets.
    Returns:
        history dict: ``epoch_nll`` (list, mean over members of the clean full-data NLL per
        row in normalised units with the 0.5 log(2 pi) constant per dimension),
        ``train_seconds``, ``steps``.
    """
    X, Y = training_tensors(inputs, targets, np.float32)
    X = model.network_inputs(X)
    device = model.device
    model.to(CPU)  # training runs on the CPU (tiny tensors: per-op overhead dominates)
    if model.calibration is not None:
        _LOG.info("E-MDN fit: the calibration of the previous weights is removed")
        model.calibration = None
    x_std, y_std = X.std(0), Y.std(0)
    x_std = torch.where(x_std > 1e-8, x_std, torch.ones_like(x_std))
    y_std = torch.where(y_std > 1e-8, y_std, torch.ones_like(y_std))
    model.set_normalisation(X.mean(0), x_std, Y.mean(0), y_std)
    Xn, Yn = model.normalise_inputs(X), model.normalise_targets(Y)
    jac = None
    if jacobian is not None:
        # raw d a / d h [n, 3, 8] -> normalised units: diag(1 / y_std) J diag(x_std)
        jac = (jacobian(X).to(torch.float32) * x_std.view(1, 1, -1)
               / y_std.view(1, -1, 1)).contiguous()
        if jac.shape != (X.shape[0], 3, X.shape[1]) or not torch.isfinite(jac).all():
            raise ValueError(f"fit_emdn: jacobian must give finite [n, 3, {X.shape[1]}], got "
                             f"{tuple(jac.shape)}")
    if generator is None:
        generator = torch.Generator().manual_seed(int(model.config.seed) + 1)
    old_threads = torch.get_num_threads()
    if num_threads is not None:
        torch.set_num_threads(int(num_threads))
    t0 = time.perf_counter()
    try:
        history = EMDNTrainer(model).run(Xn, Yn, generator, progress, jac)
    finally:
        torch.set_num_threads(old_threads)
        model.to(device)
    history["train_seconds"] = time.perf_counter() - t0
    model.refresh_inference()
    return history
