"""Gaussian-process forward model (gpytorch), the paper's second learned model (pure).

Three independent GPs (a gpytorch batch of 3, "batch-independent multitask"), one per target
dimension of the box-frame state change (dx, dy, dtheta; push_common.geometry.state_delta_box), on
the normalised input ``h = [x, y, theta, cx, cy, dx, dy, L]`` (the state and the push's
features, push_common.geometry.action_features, as the E-MDN takes them). Each has a
constant mean, a scaled ARD kernel (RBF or Matern 5/2 / 3/2 over the 8 inputs) and Gaussian
noise; hyperparameters maximise the exact marginal likelihood (Adam or L-BFGS).

Predictive variance per dimension = latent variance (epistemic: lack of data) + likelihood
noise (aleatoric). ``Prediction.sigma_epistemic`` is the latent part. A calibration
(push_models.calibration) multiplies both parts by its variance scale per dimension.

Size limit: up to ``GPConfig.sparse_threshold`` training points (default 2000) the model is an
exact GP; above it, it switches automatically to an SVGP (gpytorch ApproximateGP with
``n_inducing`` learned inducing points, Cholesky variational distribution, minibatch Adam on
the variational ELBO). The exact GP's fit is O(n^3) and its predictions O(N n^2); 2000 points is
where one prediction of N=150 rows still takes milliseconds on a CPU and the n x n Cholesky
factors (3 x 2000^2 doubles, ~100 MB for the fit) still fit comfortably.

Fast predictive path (exact GP): after fitting, the Cholesky factor of ``K + noise I`` is
inverted once and cached with ``alpha = K^-1 (y - m)``; a prediction is then two batched
matmuls (mean ``K_*x alpha``, variance ``k_** - |L^-1 K_x*|^2``), the exact posterior (no
Lanczos approximation), evaluated in ``GPConfig.predict_dtype``. It is checked against
gpytorch's own posterior in test/unit/test_models_gp.py. The SVGP predicts through gpytorch in eval
mode with ``fast_pred_var`` (its caches are kept between calls).

Shapes: N rows, n training points, nx = nu = 3.
"""
from __future__ import annotations

import dataclasses
import logging
import math
import time
from dataclasses import dataclass
from typing import Callable, Optional

import gpytorch
import numpy as np
import torch

from push_models.base import (
    DEFAULT_ANGLE_LENGTH_SCALE,
    ForwardModel,
    Prediction,
    check_config,
    check_predict_rows,
    check_var_scale,
    config_from_dict,
    delta_box_to_world,
    scalar_uncertainty,
    training_tensors,
)
from push_models.features import model_inputs_t

_LOG = logging.getLogger(__name__)

N_INPUTS = 8   # [x, y, theta] + the action's features [cx, cy, dx, dy, L]
N_OUTPUTS = 3
_KERNELS = ("rbf", "matern52", "matern32")
_OPTIMIZERS = ("adam", "lbfgs")
_DTYPES = {"float32": torch.float32, "float64": torch.float64}
_CHUNK_ROWS = 4096  # rows per block of the exact GP's predictive path


@dataclass
class GPConfig:
    """Hyper-parameters of a :class:`GaussianProcessModel`.

    Attributes:
        kernel: "rbf", "matern52" or "matern32" (ARD over the 8 inputs, with an output scale).
        training_iters: optimiser iterations on the marginal likelihood (exact GP) (>= 0).
        optimizer: "adam" or "lbfgs" (exact GP).
        lr: learning rate (Adam: step size; L-BFGS: its lr) (> 0).
        min_noise: lower bound of the likelihood noise variance, normalised units (> 0).
        sparse_threshold: above this many training points the model is an SVGP (>= 1).
        n_inducing: SVGP inducing points (>= 1).
        svgp_epochs: SVGP passes over the data (>= 0).
        svgp_batch_size: SVGP minibatch (>= 1).
        svgp_lr: SVGP Adam step (> 0).
        seed: seeds the SVGP's inducing point choice and minibatches.
        predict_dtype: "float32" (default, fast) or "float64" for the cached predictive path.
        angle_length_scale: metres per radian in the scalar uncertainty (base module).
        box_size: (size_x, size_y) of the pushed box, m (where the contact point lies; set by
            the trainer from the data's box).
    """

    kernel: str = "rbf"
    training_iters: int = 150
    optimizer: str = "adam"
    lr: float = 0.1
    min_noise: float = 1e-6
    sparse_threshold: int = 2000
    n_inducing: int = 256
    svgp_epochs: int = 30
    svgp_batch_size: int = 256
    svgp_lr: float = 0.02
    seed: int = 0
    predict_dtype: str = "float32"
    angle_length_scale: float = DEFAULT_ANGLE_LENGTH_SCALE
    box_size: tuple = (0.16, 0.10)

    def __post_init__(self):
        self.box_size = tuple(float(v) for v in self.box_size)
        self.validate()

    @property
    def half_extents(self) -> tuple[float, float]:
        return (self.box_size[0] / 2.0, self.box_size[1] / 2.0)

    def validate(self) -> None:
        """Raise ValueError naming the bad field and value."""
        checks = [
            ("kernel", self.kernel in _KERNELS, f"one of {_KERNELS}"),
            ("training_iters", self.training_iters >= 0, ">= 0"),
            ("optimizer", self.optimizer in _OPTIMIZERS, f"one of {_OPTIMIZERS}"),
            ("lr", self.lr > 0, "> 0"),
            ("min_noise", self.min_noise > 0, "> 0"),
            ("sparse_threshold", self.sparse_threshold >= 1, ">= 1"),
            ("n_inducing", self.n_inducing >= 1, ">= 1"),
            ("svgp_epochs", self.svgp_epochs >= 0, ">= 0"),
            ("svgp_batch_size", self.svgp_batch_size >= 1, ">= 1"),
            ("svgp_lr", self.svgp_lr > 0, "> 0"),
            ("predict_dtype", self.predict_dtype in _DTYPES, f"one of {tuple(_DTYPES)}"),
            ("angle_length_scale", self.angle_length_scale > 0, "> 0"),
            ("box_size", len(self.box_size) == 2 and all(v > 0 for v in self.box_size),
             "two sizes > 0 (m)"),
        ]
        check_config(self, checks)

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["box_size"] = list(self.box_size)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "GPConfig":
        return config_from_dict(cls, d)


def _make_kernel(name: str, batch: torch.Size):
    if name == "rbf":
        base = gpytorch.kernels.RBFKernel(ard_num_dims=N_INPUTS, batch_shape=batch)
    else:
        nu = 2.5 if name == "matern52" else 1.5
        base = gpytorch.kernels.MaternKernel(nu=nu, ard_num_dims=N_INPUTS, batch_shape=batch)
    return gpytorch.kernels.ScaleKernel(base, batch_shape=batch)


class _ExactGP(gpytorch.models.ExactGP):
    """Batch of 3 exact GPs; train_x [3, n, 6], train_y [3, n]."""

    def __init__(self, train_x, train_y, likelihood, kernel: str):
        super().__init__(train_x, train_y, likelihood)
        batch = torch.Size([N_OUTPUTS])
        self.mean_module = gpytorch.means.ConstantMean(batch_shape=batch)
        self.covar_module = _make_kernel(kernel, batch)

    def forward(self, x):
        return gpytorch.distributions.MultivariateNormal(self.mean_module(x), self.covar_module(x))


class _SVGP(gpytorch.models.ApproximateGP):
    """Batch of 3 SVGPs with learned inducing points [3, m, 6]."""

    def __init__(self, inducing_points, kernel: str):
        batch = torch.Size([N_OUTPUTS])
        dist = gpytorch.variational.CholeskyVariationalDistribution(
            inducing_points.shape[-2], batch_shape=batch)
        strategy = gpytorch.variational.VariationalStrategy(
            self, inducing_points, dist, learn_inducing_locations=True)
        super().__init__(strategy)
        self.mean_module = gpytorch.means.ConstantMean(batch_shape=batch)
        self.covar_module = _make_kernel(kernel, batch)

    def forward(self, x):
        return gpytorch.distributions.MultivariateNormal(self.mean_module(x), self.covar_module(x))


def _kernel_of_r2(r2: torch.Tensor, kernel: str) -> torch.Tensor:
    """Unit-scale stationary kernel as a function of the squared scaled distance."""
    if kernel == "rbf":
        return torch.exp(-0.5 * r2)
    r = torch.sqrt(r2.clamp_min(1e-30))
    if kernel == "matern52":
        s5 = math.sqrt(5.0) * r
        return (1.0 + s5 + (5.0 / 3.0) * r2) * torch.exp(-s5)
    s3 = math.sqrt(3.0) * r
    return (1.0 + s3) * torch.exp(-s3)


class GaussianProcessModel(ForwardModel):
    """GP forward model (module docstring). Build with :meth:`fit` (or push_models.training).

    Args:
        config: hyper-parameters; default :class:`GPConfig()`.
    """

    model_type = "gp"
    config_class = GPConfig
    supports_calibration = True

    def __init__(self, config: Optional[GPConfig] = None):
        self._take_config(config)
        self.sparse = False
        self.gp = None
        self.likelihood = None
        self.train_x = None  # [n, 6] normalised (exact GP)
        self.train_y = None  # [3, n] normalised (exact GP)
        self.n_train = 0
        self.calibration = None
        self.x_mean = torch.zeros(N_INPUTS, dtype=torch.float64)
        self.x_std = torch.ones(N_INPUTS, dtype=torch.float64)
        self.y_mean = torch.zeros(N_OUTPUTS, dtype=torch.float64)
        self.y_std = torch.ones(N_OUTPUTS, dtype=torch.float64)
        self._cache = None

    # ------------------------------------------------------------------ fitting
    def fit(self, inputs, targets, progress: Optional[Callable[[int, float], None]] = None,
            num_threads: Optional[int] = 1) -> dict:
        """Fit on inputs [n, 6] ``[x, y, theta, s, alpha, L]`` (the GP sees the state and the
        action's features, :func:`push_models.features.model_inputs_t`) and box-frame deltas
        [n, 3].

        Exact GP for n <= ``sparse_threshold``, SVGP above (module docstring).

        Args:
            progress: called as ``progress(iteration, loss)`` (exact GP: per optimiser
                iteration, loss = negative marginal log likelihood per point summed over the 3
                GPs; SVGP: per epoch, negative ELBO per point).
            num_threads: torch intra-op threads during the fit, restored afterwards (None: leave
                the setting). 1 by default: on a loaded 2-core machine two OpenMP threads made a
                326-point fit 6-8x slower (bench/bench_models.py).
        Returns:
            history dict: ``loss`` (list), ``sparse`` (bool), ``train_seconds``, and the fitted
            ``hyperparameters`` (lengthscale [3, 8], outputscale [3], noise [3], normalised
            units).
        """
        X, Y = training_tensors(inputs, targets, np.float64)
        X = model_inputs_t(X[:, :3], X[:, 3:], self.config.half_extents)
        if self.calibration is not None:
            _LOG.info("GP fit: the calibration of the previous fit is removed")
            self.calibration = None
        x_std, y_std = X.std(0), Y.std(0)
        self.x_mean, self.y_mean = X.mean(0), Y.mean(0)
        self.x_std = torch.where(x_std > 1e-12, x_std, torch.ones_like(x_std))
        self.y_std = torch.where(y_std > 1e-12, y_std, torch.ones_like(y_std))
        Xn = (X - self.x_mean) / self.x_std
        Yn = ((Y - self.y_mean) / self.y_std).t().contiguous()           # [3, n]
        self.n_train = X.shape[0]
        self.sparse = self.n_train > self.config.sparse_threshold
        t0 = time.perf_counter()
        old_threads = torch.get_num_threads()
        if num_threads is not None:
            torch.set_num_threads(int(num_threads))
        try:
            if self.sparse:
                history = self._fit_svgp(Xn, Yn, progress)
            else:
                history = self._fit_exact(Xn, Yn, progress)
        finally:
            torch.set_num_threads(old_threads)
        history["train_seconds"] = time.perf_counter() - t0
        history["sparse"] = self.sparse
        history["hyperparameters"] = self.hyperparameters()
        return history

    def _new_likelihood(self):
        return gpytorch.likelihoods.GaussianLikelihood(
            batch_shape=torch.Size([N_OUTPUTS]),
            noise_constraint=gpytorch.constraints.GreaterThan(self.config.min_noise)).double()

    def _build_exact(self, Xn, Yn):
        self.train_x, self.train_y = Xn, Yn
        self.likelihood = self._new_likelihood()
        self.gp = _ExactGP(Xn.unsqueeze(0).expand(N_OUTPUTS, -1, -1), Yn, self.likelihood,
                           self.config.kernel).double()

    def _exact_settings(self):
        # Cholesky (not CG/Lanczos) up to the size limit: exact and deterministic.
        return gpytorch.settings.max_cholesky_size(self.config.sparse_threshold + 1)

    def _fit_exact(self, Xn, Yn, progress):
        c = self.config
        self._build_exact(Xn, Yn)
        gp, lik = self.gp, self.likelihood
        gp.train()
        lik.train()
        mll = gpytorch.mlls.ExactMarginalLogLikelihood(lik, gp)
        losses = []
        with self._exact_settings():
            if c.optimizer == "adam":
                opt = torch.optim.Adam(gp.parameters(), lr=c.lr)
                for it in range(1, c.training_iters + 1):
                    opt.zero_grad()
                    loss = -mll(gp(*gp.train_inputs), gp.train_targets).sum()
                    loss.backward()
                    opt.step()
                    losses.append(loss.item())
                    if progress is not None:
                        progress(it, losses[-1])
            else:
                opt = torch.optim.LBFGS(gp.parameters(), lr=c.lr, max_iter=20,
                                        line_search_fn="strong_wolfe")

                def closure():
                    opt.zero_grad()
                    loss = -mll(gp(*gp.train_inputs), gp.train_targets).sum()
                    loss.backward()
                    return loss

                for it in range(1, c.training_iters + 1):
                    losses.append(opt.step(closure).item())
                    if progress is not None:
                        progress(it, losses[-1])
        if losses and not math.isfinite(losses[-1]):
            raise FloatingPointError(f"GP fit diverged: final loss {losses[-1]}")
        self._refresh_cache()
        _LOG.info("exact GP fitted on %d points (%s, %d iters)", self.n_train, c.optimizer,
                  c.training_iters)
        return {"loss": losses}

    def _build_svgp(self, inducing):
        self.likelihood = self._new_likelihood()
        self.gp = _SVGP(inducing, self.config.kernel).double()

    def _fit_svgp(self, Xn, Yn, progress):
        c = self.config
        gen = torch.Generator().manual_seed(int(c.seed))
        n = Xn.shape[0]
        m = min(c.n_inducing, n)
        idx = torch.stack([torch.randperm(n, generator=gen)[:m] for _ in range(N_OUTPUTS)])
        self._build_svgp(Xn[idx].clone())                                  # [3, m, 6]
        self.train_x = self.train_y = None
        gp, lik = self.gp, self.likelihood
        gp.train()
        lik.train()
        mll = gpytorch.mlls.VariationalELBO(lik, gp, num_data=n)
        opt = torch.optim.Adam(list(gp.parameters()) + list(lik.parameters()), lr=c.svgp_lr)
        losses = []
        for epoch in range(1, c.svgp_epochs + 1):
            perm = torch.randperm(n, generator=gen)
            total = 0.0
            for start in range(0, n, c.svgp_batch_size):
                b = perm[start:start + c.svgp_batch_size]
                opt.zero_grad()
                xb = Xn[b].unsqueeze(0).expand(N_OUTPUTS, -1, -1)
                loss = -mll(gp(xb), Yn[:, b]).sum()
                loss.backward()
                opt.step()
                total += loss.item() * len(b)
            losses.append(total / n)
            if not math.isfinite(losses[-1]):
                raise FloatingPointError(f"SVGP fit diverged at epoch {epoch}")
            if progress is not None:
                progress(epoch, losses[-1])
        self._refresh_cache()
        _LOG.info("SVGP fitted on %d points, %d inducing, %d epochs", n, m, c.svgp_epochs)
        return {"loss": losses}

    def hyperparameters(self) -> dict:
        """Fitted lengthscale [3, 6], outputscale [3], noise [3] (normalised units), as lists."""
        if self.gp is None:
            return {}
        k = self.gp.covar_module
        return {"lengthscale": k.base_kernel.lengthscale.detach().reshape(N_OUTPUTS, -1).tolist(),
                "outputscale": k.outputscale.detach().reshape(-1).tolist(),
                "noise": self.likelihood.noise.detach().reshape(-1).tolist()}

    # ------------------------------------------------------------------ prediction
    def _refresh_cache(self):
        """Eval mode, and for the exact GP the cached Cholesky quantities (module docstring)."""
        self.gp.eval()
        self.likelihood.eval()
        dt = _DTYPES[self.config.predict_dtype]
        if self.sparse:
            self._cache = None
            return
        with torch.no_grad():
            k = self.gp.covar_module
            ls = k.base_kernel.lengthscale.detach().reshape(N_OUTPUTS, 1, N_INPUTS)
            os_ = k.outputscale.detach().reshape(N_OUTPUTS, 1)
            noise = self.likelihood.noise.detach().reshape(N_OUTPUTS)
            cmean = self.gp.mean_module.constant.detach().reshape(N_OUTPUTS, 1)
            xs = self.train_x.unsqueeze(0) / ls                            # [3, n, 6]
            r2 = torch.cdist(xs, xs).square_()
            K = os_.unsqueeze(-1) * _kernel_of_r2(r2, self.config.kernel)
            K = K + noise.view(-1, 1, 1) * torch.eye(K.shape[-1], dtype=K.dtype)
            L, info = torch.linalg.cholesky_ex(K)
            jitter = 1e-8
            while bool((info > 0).any()) and jitter < 1e-2:
                L, info = torch.linalg.cholesky_ex(
                    K + jitter * torch.eye(K.shape[-1], dtype=K.dtype))
                jitter *= 10
            if bool((info > 0).any()):
                raise FloatingPointError("GP: kernel matrix is not positive definite")
            eye = torch.eye(K.shape[-1], dtype=K.dtype).expand_as(K)
            Linv = torch.linalg.solve_triangular(L, eye, upper=False)       # [3, n, n]
            alpha = torch.cholesky_solve((self.train_y - cmean).unsqueeze(-1), L)  # [3, n, 1]
            ys = self.y_std.view(N_OUTPUTS, 1)
            self._cache = {
                "inv_ls": (1.0 / ls).to(dt),                              # [3, 1, 6]
                "xs": xs.to(dt),                                          # [3, n, 6]
                "xs_sq": xs.square().sum(-1).unsqueeze(1).to(dt),         # [3, 1, n]
                # mean = (K_*x alpha) * y_std + (c * y_std + y_mean), raw units
                "alpha": (alpha * ys.unsqueeze(-1)).to(dt),               # [3, n, 1]
                "mean0": (cmean * ys + self.y_mean.view(-1, 1)).to(dt),   # [3, 1]
                "LinvT": Linv.transpose(-1, -2).contiguous().to(dt),      # [3, n, n]
                "os": os_.to(dt),                                         # [3, 1]
                "var_scale_raw": (ys ** 2).to(dt),                        # [3, 1]
                "noise_uncalibrated": (noise.view(-1, 1) * ys ** 2).to(dt),  # [3, 1]
                "x_mean": self.x_mean.to(dt), "x_std": self.x_std.to(dt),
            }
            self._calibrate_cache()

    def _calibrate_cache(self):
        """Fold the calibration's variance scale into the cached variance factors."""
        c = self._cache
        if c is None:
            return
        cal = 1.0 if self.calibration is None else \
            self.calibration.view(N_OUTPUTS, 1).to(c["var_scale_raw"].dtype)
        c["var_scale"] = c["var_scale_raw"] * cal                        # [3, 1]
        c["noise_raw"] = c["noise_uncalibrated"] * cal                   # [3, 1]

    def set_calibration(self, var_scale) -> None:
        """Multiply the latent (epistemic) and noise (aleatoric) box-frame variances by
        ``var_scale`` [3] (dx, dy, dtheta; > 0), or None for the raw GP
        (push_models.calibration)."""
        self.calibration = check_var_scale(var_scale)
        self._calibrate_cache()

    def _predict_delta_t(self, states, actions):
        """Box-frame delta mean, total var, latent var, each [3, N], in predict_dtype."""
        if self.gp is None:
            raise RuntimeError("GaussianProcessModel: not fitted (call fit or load a model file)")
        if self.sparse:
            return self._predict_svgp_t(states, actions)
        N = states.shape[0]
        if N > _CHUNK_ROWS:  # bound the [3, N, n] temporaries
            parts = [self._predict_exact_t(states[i:i + _CHUNK_ROWS], actions[i:i + _CHUNK_ROWS])
                     for i in range(0, N, _CHUNK_ROWS)]
            return tuple(torch.cat(p, 1) for p in zip(*parts))
        return self._predict_exact_t(states, actions)

    def _predict_exact_t(self, states, actions):
        c = self._cache
        dt = c["xs"].dtype
        h = (model_inputs_t(states, actions, self.config.half_extents).to(dt)
             - c["x_mean"]) / c["x_std"]
        hs = h.unsqueeze(0) * c["inv_ls"]                                  # [3, N, 8]
        # squared distances via the expansion |a|^2 + |b|^2 - 2 a.b (one batched matmul)
        r2 = torch.baddbmm(c["xs_sq"], hs, c["xs"].transpose(1, 2), alpha=-2.0)
        r2.add_(hs.square().sum(-1, keepdim=True)).clamp_min_(0.0)
        kxs = _kernel_of_r2(r2, self.config.kernel).mul_(c["os"].unsqueeze(-1))  # [3, N, n]
        mean = torch.bmm(kxs, c["alpha"]).squeeze(-1).add_(c["mean0"])     # [3, N]
        v = torch.bmm(kxs, c["LinvT"])                                     # [3, N, n]
        latent = (c["os"] - v.square_().sum(-1)).clamp_min_(0.0).mul_(c["var_scale"])
        return mean, latent + c["noise_raw"], latent

    def _predict_svgp_t(self, states, actions):
        dt = _DTYPES[self.config.predict_dtype]
        h = (model_inputs_t(states, actions, self.config.half_extents).double()
             - self.x_mean) / self.x_std
        with gpytorch.settings.fast_pred_var():
            f = self.gp(h.unsqueeze(0).expand(N_OUTPUTS, -1, -1))
            latent = f.variance
            mean = f.mean
        ys = self.y_std.view(-1, 1)
        noise = self.likelihood.noise.detach().reshape(-1, 1)
        var_scale = ys ** 2
        if self.calibration is not None:
            var_scale = var_scale * self.calibration.view(-1, 1)
        latent = latent * var_scale
        return ((mean * ys + self.y_mean.view(-1, 1)).to(dt), (latent + noise * var_scale).to(dt),
                latent.to(dt))

    def predict_delta(self, states: torch.Tensor, actions: torch.Tensor):
        """Box-frame (mean [N, 3], var [N, 3], var_epistemic [N, 3]) in predict_dtype."""
        with torch.no_grad():
            m, v, e = self._predict_delta_t(states, actions)
            return m.t(), v.t(), e.t()

    def predict(self, states: torch.Tensor, actions: torch.Tensor) -> Prediction:
        """Next states and uncertainties (ForwardModel). states, actions [N, 3]."""
        check_predict_rows(states, actions)
        with torch.no_grad():
            mean, var, epi = self._predict_delta_t(states, actions)
            st = states.to(mean.dtype)
            nxt, wvar = delta_box_to_world(st, mean.t(), var.t())
            _, wepi = delta_box_to_world(st, mean.t(), epi.t())
            sigma = wvar.sqrt()
            unc = scalar_uncertainty(sigma, self.angle_length_scale)
            dt = states.dtype
            return Prediction(nxt.to(dt), sigma.to(dt), wepi.sqrt().to(dt), unc.to(dt))

    def posterior_gpytorch(self, states: torch.Tensor, actions: torch.Tensor):
        """Reference: gpytorch's own posterior (float64), box-frame latent mean/var [3, N] raw
        units. Slow; for tests."""
        h = (model_inputs_t(states, actions, self.config.half_extents).double()
             - self.x_mean) / self.x_std
        with torch.no_grad(), self._exact_settings():
            f = self.gp(h.unsqueeze(0).expand(N_OUTPUTS, -1, -1))
            ys = self.y_std.view(-1, 1)
            return f.mean * ys + self.y_mean.view(-1, 1), f.variance * ys ** 2

    # ------------------------------------------------------------------ persistence
    def state_for_save(self):
        """(config dict, tensors dict) for push_models.io."""
        if self.gp is None:
            raise ValueError("GaussianProcessModel: nothing to save, the model is not fitted")
        tensors = {"x_mean": self.x_mean, "x_std": self.x_std, "y_mean": self.y_mean,
                   "y_std": self.y_std, "sparse": torch.tensor(int(self.sparse)),
                   "n_train": torch.tensor(int(self.n_train))}
        for k, v in self.gp.state_dict().items():
            tensors["gp." + k] = v.detach().clone()
        for k, v in self.likelihood.state_dict().items():
            tensors["lik." + k] = v.detach().clone()
        if not self.sparse:
            tensors["train_x"], tensors["train_y"] = self.train_x, self.train_y
        return self.config.to_dict(), tensors

    @classmethod
    def from_saved(cls, config: dict, tensors: dict) -> "GaussianProcessModel":
        """Inverse of :meth:`state_for_save`."""
        model = cls(GPConfig.from_dict(config))
        for name in ("x_mean", "x_std", "y_mean", "y_std"):
            setattr(model, name, tensors[name].to(torch.float64))
        model.sparse = bool(int(tensors["sparse"]))
        model.n_train = int(tensors["n_train"])
        gp_state = {k[3:]: v for k, v in tensors.items() if k.startswith("gp.")}
        lik_state = {k[4:]: v for k, v in tensors.items() if k.startswith("lik.")}
        if model.sparse:
            inducing = gp_state["variational_strategy.inducing_points"]
            model._build_svgp(inducing.to(torch.float64).clone())
        else:
            model._build_exact(tensors["train_x"].to(torch.float64),
                               tensors["train_y"].to(torch.float64))
        model.gp.load_state_dict(gp_state)
        model.likelihood.load_state_dict(lik_state)
        model._refresh_cache()
        return model

    def describe(self) -> dict:
        d = super().describe()
        d.update(config=self.config.to_dict(), metadata=self.metadata, sparse=self.sparse,
                 n_train=self.n_train, hyperparameters=self.hyperparameters())
        return d
