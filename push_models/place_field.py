"""A variance over the table: what a model's own sigma leaves unexplained at a place (pure).

A learned model's variance is a function of its whole input, the pose and the push. Where the
world is noisier in one region than elsewhere (the unpredictable zone, msg_docs/worlds.md), the
network can learn "these pushes were noisy" rather than "this place is noisy": with about 60 of
640 training pushes in the zone and eight inputs, it ties the variance to the yaw and the push
of the zone's own rows, and a new push there gets little of it (the hybrid of the planar world,
800 general pushes: sigma-hat 1.53x inside the zone at its training rows, 1.14x on the heat
map's random pushes). The place field adds, per box-frame dimension d (dx, dy, dtheta), the
variance that held-out errors show at a place beyond the model's own::

    v_d(p) = max(0, sum_i w_i(p) (e_id^2 - var_id) / (sum_i w_i(p) + k0))
    w_i(p) = exp(-|p - p_i|^2 / (2 h^2))          p, p_i: the push's start position (x, y)

over held-out rows i (out-of-fold: the model that predicted row i did not train on it), e_i
their errors (the angle wrapped) and var_i that model's raw variance. The prior weight k0 (in
rows) shrinks v to 0 where few rows are near, so away from the data the model's own epistemic
sigma speaks. The bandwidth h is the candidate with the best leave-one-out Gaussian likelihood
of the held-out errors under var_i + v_d(p_i) (row i left out of its own sum); where no
candidate beats v = 0 there is no field.

With ``lengths`` and ``powers`` (TrainingConfig.place_field_lengths; not in the paper) the field
may also grow with the push: the excess of a push of length L is taken as
``(L / L_ref)^q v_d(p)``, ``L_ref`` the rows' median length, so ``v`` is the excess of a push of
``L_ref`` and, per place, the ridge least-squares fit of the rows' excesses on their factors::

    v_d(p) = max(0, sum_i w_i(p) f_i (e_id^2 - var_id) / (sum_i w_i(p) f_i^2 + k0))
    f_i    = (L_i / L_ref)^q

(q = 0 is the formula above). The power q is chosen with the bandwidth, by the same
leave-one-out likelihood: in the planar world's zone a push spreads the box about in
proportion to its length (3.6, 8.5 and 18.5 mm for 1, 3 and 7 cm; README "Forward models"),
where the field of q = 0 adds the same at a place whatever the push.

The field is tabulated on a grid (cell h / 2 over the rows' extent plus 3 h) and read by
bilinear interpolation (torch's grid_sample), 0 outside it: a handful of tensor operations per
batch (bench/bench_mppi.py --hybrid times an MPPI step with and without it). It is aleatoric
(the world's spread at that place): a model adds it to its total variance, not to the
epistemic part; a calibration scales it with the rest.

Where the training data have no pushes, the place field is 0 and a learned model's own
epistemic sigma may still be small: an ensemble interpolates smoothly across a gap in its data
(an interior region left out of 800 planar pushes raised the E-MDN's epistemic sigma 1.1-1.2x,
README "Experiment 1"). :class:`DataCoverage` is the hybrid's doubt there, the posterior
variance of a Gaussian process over the start position with a kernel-count approximation::

    u_d(p) = s_d^2 * k_d / (W(p) + k_d)         W(p) = sum_i w_i(p) over the training rows
    s_d^2  = the analytic model's mean squared error over the training rows (what the residual
             corrects: where nothing was seen the correction learned elsewhere may not hold)
    k_d    = median_i var_id / s_d^2             (the noise-to-signal ratio of that GP)

so ``u`` is about ``s^2 k / W`` among the data (a few per cent of ``s^2``) and ``s^2`` where
none are near. It is epistemic: a model adds it to both its total and its epistemic variance;
a calibration scales it with the rest. It is tabulated as the known part ``s^2 W / (W + k)``
on a grid (cell h / 2) and read as ``s^2 - known(p)``, so that it is ``s^2`` off the grid.

Shapes: n held-out rows, N query rows, 3 dimensions.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np
import torch

from push_common.geometry import wrap_angle

#: Candidate bandwidths (m): from the size of a friction patch to a third of the table.
BANDWIDTHS = (0.03, 0.04, 0.06, 0.1, 0.15)
#: The prior weight k0, in rows.
PRIOR_ROWS = 2.0
#: L_ref of a field that does not grow with the push (m; any value > 0 reads the same there).
DEFAULT_LENGTH_REF = 0.04
#: Fewest held-out rows to fit a field from.
MIN_ROWS = 30
#: The data-coverage kernel's bandwidth (m): about the spacing of 600 pushes over the planar
#: world's workspace (3-4 cm) and half a box, so one push counts near where it started.
COVERAGE_BANDWIDTH = 0.05
#: Bounds of the noise-to-signal ratio k_d (rows).
COVERAGE_K = (0.01, 100.0)
_VAR_FLOOR = 1e-12


@dataclass
class PlaceField:
    """The tabulated field (module docstring).

    Attributes:
        origin: (x, y) of grid node [0, 0] (m, world).
        cell: grid spacing (m).
        values: [3, ny, nx] float32 box-frame variance (dx m^2, dy m^2, dtheta rad^2) at the nodes.
        bandwidth: the kernel's h (m).
        prior_rows: k0.
        length_power: q, the field's growth with the push length (0: none, a field from
            before this option).
        length_ref: L_ref (m), the push length ``values`` hold the variance of.
    """

    origin: tuple
    cell: float
    values: torch.Tensor
    bandwidth: float
    prior_rows: float = PRIOR_ROWS
    length_power: float = 0.0
    length_ref: float = DEFAULT_LENGTH_REF

    def __post_init__(self):
        self.values = torch.as_tensor(self.values, dtype=torch.float32).contiguous()
        if self.values.dim() != 3 or self.values.shape[0] != 3 or min(self.values.shape[1:]) < 2:
            raise ValueError(f"PlaceField values must be [3, ny >= 2, nx >= 2], got "
                             f"{tuple(self.values.shape)}")
        if not (self.cell > 0 and bool(torch.isfinite(self.values).all())
                and bool((self.values >= 0).all())):
            raise ValueError("PlaceField: cell must be > 0 and values finite and >= 0")
        self.origin = (float(self.origin[0]), float(self.origin[1]))
        self.cell = float(self.cell)
        self.length_power, self.length_ref = float(self.length_power), float(self.length_ref)
        if not (math.isfinite(self.length_power) and self.length_power >= 0
                and self.length_ref > 0 and math.isfinite(self.length_ref)):
            raise ValueError(f"PlaceField: length_power must be >= 0 and length_ref > 0, got "
                             f"{self.length_power}, {self.length_ref}")
        ny, nx = self.shape
        # grid_sample's coordinates (align_corners: -1 and 1 are the first and last nodes)
        self._offset = torch.tensor([self.origin[0], self.origin[1]])
        self._scale = torch.tensor([2.0 / (self.cell * (nx - 1)), 2.0 / (self.cell * (ny - 1))])
        self._grid = self.values.unsqueeze(0)                           # [1, 3, ny, nx]

    @property
    def shape(self) -> tuple:
        """(ny, nx) nodes."""
        return tuple(self.values.shape[1:])

    def scaled(self, scale) -> torch.Tensor:
        """The grid [1, 3, ny, nx] with dimension d's values times ``scale[d]`` (None: as is),
        for :meth:`sample`."""
        if scale is None:
            return self._grid
        return self._grid * torch.as_tensor(scale, dtype=torch.float32).view(1, 3, 1, 1)

    def sample(self, xy: torch.Tensor, grid: Optional[torch.Tensor] = None) -> torch.Tensor:
        """[3, N] the field at positions ``xy`` [N, >= 2] (the first two columns; world, m),
        float32: bilinear between nodes (torch's grid_sample), falling to 0 over one cell
        beyond the grid and 0 further out or at NaN. ``grid``: :meth:`scaled` (default the
        values as they are)."""
        p = torch.nan_to_num(xy[:, :2].float(), nan=1e6, posinf=1e6, neginf=-1e6)
        g = (p - self._offset).mul_(self._scale).sub_(1.0).view(1, 1, -1, 2)
        out = torch.nn.functional.grid_sample(self._grid if grid is None else grid, g,
                                              mode="bilinear", padding_mode="zeros",
                                              align_corners=True)
        return out.view(3, -1)

    def length_factor(self, lengths: torch.Tensor) -> Optional[torch.Tensor]:
        """[N] ``(L / L_ref)^q`` of push lengths ``lengths`` [N] (m; clamped at 0), float32;
        None when the field does not grow with the push (q = 0)."""
        if self.length_power == 0.0:
            return None
        return (lengths.float().clamp_min(0.0) / self.length_ref).pow_(self.length_power)

    def variance(self, xy: torch.Tensor, lengths: Optional[torch.Tensor] = None) -> torch.Tensor:
        """[N, 3] the field's variance at positions ``xy`` (:meth:`sample`, transposed), for
        pushes of ``lengths`` [N] (m; None: of L_ref)."""
        out = self.sample(xy).t()
        f = None if lengths is None else self.length_factor(torch.as_tensor(lengths))
        return out if f is None else out * f.unsqueeze(-1)

    # ------------------------------------------------------------------ persistence
    def to_dict(self) -> dict:
        """The JSON-ready part of the field (its values travel as a tensor)."""
        return {"origin": list(self.origin), "cell": self.cell, "bandwidth": self.bandwidth,
                "prior_rows": self.prior_rows, "length_power": self.length_power,
                "length_ref": self.length_ref}

    @classmethod
    def from_saved(cls, config: dict, values) -> "PlaceField":
        return cls(tuple(config["origin"]), float(config["cell"]), values,
                   float(config["bandwidth"]), float(config.get("prior_rows", PRIOR_ROWS)),
                   float(config.get("length_power", 0.0)),
                   float(config.get("length_ref", DEFAULT_LENGTH_REF)))

    def describe(self) -> dict:
        v = self.values
        return dict(self.to_dict(), nodes=list(self.shape),
                    max_var=[float(x) for x in v.amax((1, 2))],
                    median_var=[float(x) for x in v.reshape(3, -1).median(1).values])


def _kernel(a: np.ndarray, b: np.ndarray, h: float) -> np.ndarray:
    d2 = ((a[:, None, :] - b[None, :, :]) ** 2).sum(-1)
    return np.exp(-d2 / (2.0 * h * h))


def _excess(w: np.ndarray, excess: np.ndarray, k0: float) -> np.ndarray:
    return np.clip((w @ excess) / (w.sum(1, keepdims=True) + k0), 0.0, None)


def _nll(err2: np.ndarray, var: np.ndarray) -> float:
    """Mean Gaussian negative log-likelihood per row, summed over the 3 dimensions."""
    var = np.clip(var, _VAR_FLOOR, None)
    return float(np.mean(np.sum(0.5 * (np.log(2 * math.pi * var) + err2 / var), axis=1)))


def _excess_scaled(w: np.ndarray, excess: np.ndarray, f: np.ndarray, k0: float) -> np.ndarray:
    """The ridge least-squares field of excesses that grow as ``f`` [n] (module docstring)."""
    return np.clip((w @ (f[:, None] * excess)) / (w @ (f * f) + k0)[:, None], 0.0, None)


def fit_place_field(xy, errors, var, bandwidths: Sequence[float] = BANDWIDTHS,
                    prior_rows: float = PRIOR_ROWS, lengths=None,
                    powers: Sequence[float] = (0.0,)) -> tuple[Optional[PlaceField], dict]:
    """Fit the field on held-out rows (module docstring).

    Args:
        xy: [n, 2] start positions (world, m).
        errors: [n, 3] held-out box-frame errors target - mean (the angle is wrapped here).
        var: [n, 3] the predicting model's raw variance of those rows.
        bandwidths: the candidate h (m), each > 0.
        prior_rows: k0 (>= 0).
        lengths: [n] the rows' push lengths (m, > 0), needed for ``powers`` other than 0.
        powers: the candidate q of the field's growth with the push length (each >= 0).
    Returns:
        (field or None, record): the record names every candidate's leave-one-out NLL, the NLL
        with no field, the bandwidth (and power) chosen, or why there is no field.
    Raises:
        ValueError: mismatched or non-finite arrays, bad bandwidths or prior.
    """
    xy = np.asarray(xy, dtype=float)
    e = np.array(errors, dtype=float)
    var = np.asarray(var, dtype=float)
    if xy.ndim != 2 or xy.shape[1] < 2 or e.shape != (len(xy), 3) or var.shape != e.shape:
        raise ValueError(f"fit_place_field expects xy [n, 2], errors and var [n, 3], got "
                         f"{xy.shape}, {e.shape}, {var.shape}")
    xy = xy[:, :2]
    if not (np.isfinite(xy).all() and np.isfinite(e).all() and np.isfinite(var).all()):
        raise ValueError("fit_place_field: NaN or inf in the held-out rows")
    hs = [float(h) for h in bandwidths]
    if not hs or min(hs) <= 0 or not prior_rows >= 0:
        raise ValueError(f"fit_place_field: bandwidths must be > 0 and prior_rows >= 0, got "
                         f"{hs}, {prior_rows}")
    qs = [float(q) for q in powers]
    if not qs or not all(math.isfinite(q) and q >= 0 for q in qs):
        raise ValueError(f"fit_place_field: powers must be numbers >= 0, got {qs}")
    ref = DEFAULT_LENGTH_REF
    if any(q > 0 for q in qs):
        if lengths is None:
            raise ValueError("fit_place_field: powers other than 0 need the rows' lengths")
        lengths = np.asarray(lengths, dtype=float).reshape(-1)
        if lengths.shape != (len(xy),) or not (np.isfinite(lengths).all()
                                               and (lengths > 0).all()):
            raise ValueError(f"fit_place_field: lengths must be {len(xy)} finite lengths > 0, "
                             f"got shape {lengths.shape}")
        ref = float(np.median(lengths))
    n = len(xy)
    record = {"rows": int(n), "prior_rows": float(prior_rows)}
    if n < MIN_ROWS:
        record["skipped"] = f"only {n} held-out rows (need >= {MIN_ROWS})"
        return None, record
    e[:, 2] = wrap_angle(e[:, 2])
    err2 = e * e
    var = np.clip(var, _VAR_FLOOR, None)
    excess = err2 - var
    base = _nll(err2, var)
    scores = {}
    factors = {q: (lengths / ref) ** q for q in qs if q > 0}
    for h in hs:
        w = _kernel(xy, xy, h)
        np.fill_diagonal(w, 0.0)                              # leave each row out of its own sum
        for q in qs:
            if q == 0:
                scores[h, q] = _nll(err2, var + _excess(w, excess, prior_rows))
            else:
                f = factors[q]
                scores[h, q] = _nll(err2, var + f[:, None] * _excess_scaled(w, excess, f,
                                                                            prior_rows))
    best, power = min(scores, key=scores.get)
    record.update(nll_without=base, nll_loo={str(h): s for (h, q), s in scores.items()
                                             if q == qs[0]})
    if len(qs) > 1 or qs[0] != 0:
        record["nll_loo_power"] = {f"{h} m, q {q:g}": s for (h, q), s in scores.items()}
    if not scores[best, power] < base:
        record["skipped"] = (f"no bandwidth improves the held-out likelihood (best {best} m: "
                             f"{scores[best, power]:.4f} against {base:.4f} without a field)")
        return None, record
    cell = best / 2.0
    lo, hi = xy.min(0) - 3 * best, xy.max(0) + 3 * best
    nx, ny = (int(math.ceil((hi[k] - lo[k]) / cell)) + 1 for k in (0, 1))
    gx, gy = lo[0] + cell * np.arange(nx), lo[1] + cell * np.arange(ny)
    nodes = np.stack(np.meshgrid(gx, gy), -1).reshape(-1, 2)            # row-major over (y, x)
    if power == 0:
        values = _excess(_kernel(nodes, xy, best), excess, prior_rows)  # [ny * nx, 3]
    else:
        values = _excess_scaled(_kernel(nodes, xy, best), excess, factors[power], prior_rows)
    field = PlaceField((lo[0], lo[1]), cell, values.T.reshape(3, ny, nx), best, prior_rows,
                       power, ref)
    record.update(bandwidth=best, nll_with=scores[best, power], nodes=[ny, nx])
    if len(qs) > 1 or qs[0] != 0:
        record.update(length_power=power, length_ref=ref)
    return field, record


@dataclass
class DataCoverage:
    """The doubt where the training data have no pushes (module docstring).

    Attributes:
        origin: (x, y) of grid node [0, 0] (m, world).
        cell: grid spacing (m).
        known: [3, ny, nx] float32 ``s_d^2 W / (W + k_d)`` at the nodes.
        prior_var: [3] ``s_d^2`` (dx m^2, dy m^2, dtheta rad^2).
        prior_rows: [3] ``k_d``.
        bandwidth: the kernel's h (m).
    """

    origin: tuple
    cell: float
    known: torch.Tensor
    prior_var: torch.Tensor
    prior_rows: tuple
    bandwidth: float = COVERAGE_BANDWIDTH

    def __post_init__(self):
        self.known = torch.as_tensor(self.known, dtype=torch.float32).contiguous()
        self.prior_var = torch.as_tensor(self.prior_var, dtype=torch.float32).reshape(-1).clone()
        self.prior_rows = tuple(float(v) for v in self.prior_rows)
        if self.known.dim() != 3 or self.known.shape[0] != 3 or min(self.known.shape[1:]) < 2:
            raise ValueError(f"DataCoverage known must be [3, ny >= 2, nx >= 2], got "
                             f"{tuple(self.known.shape)}")
        if self.prior_var.numel() != 3 or len(self.prior_rows) != 3:
            raise ValueError("DataCoverage: prior_var and prior_rows need 3 values each")
        if not (self.cell > 0 and self.bandwidth > 0
                and bool(torch.isfinite(self.known).all())
                and bool(torch.isfinite(self.prior_var).all())
                and bool((self.prior_var >= 0).all()) and min(self.prior_rows) > 0
                and bool((self.known >= 0).all())
                and bool((self.known <= self.prior_var.view(3, 1, 1) * (1 + 1e-5) + 1e-12).all())):
            raise ValueError("DataCoverage: cell and bandwidth must be > 0, prior_var >= 0, "
                             "prior_rows > 0 and 0 <= known <= prior_var, all finite")
        self.origin = (float(self.origin[0]), float(self.origin[1]))
        self.cell = float(self.cell)
        self.bandwidth = float(self.bandwidth)
        self._field = PlaceField(self.origin, self.cell, self.known, self.bandwidth)

    @property
    def shape(self) -> tuple:
        """(ny, nx) nodes."""
        return tuple(self.known.shape[1:])

    def scaled(self, scale) -> tuple:
        """(grid [1, 3, ny, nx], prior [3, 1]) times ``scale[d]`` per dimension (None: as is),
        for :meth:`sample`."""
        prior = self.prior_var.view(3, 1)
        if scale is None:
            return self._field.scaled(None), prior
        s = torch.as_tensor(scale, dtype=torch.float32).view(3, 1)
        return self._field.scaled(scale), prior * s

    def sample(self, xy: torch.Tensor, scaled: Optional[tuple] = None) -> torch.Tensor:
        """[3, N] the doubt ``u`` at positions ``xy`` [N, >= 2] (world, m), float32: ``s^2``
        less the known part read bilinearly (0 off the grid, so ``s^2`` there), never below 0.
        ``scaled``: :meth:`scaled` (default as is)."""
        grid, prior = scaled if scaled is not None else self.scaled(None)
        return (prior - self._field.sample(xy, grid)).clamp_min_(0.0)

    def variance(self, xy: torch.Tensor, lengths=None) -> torch.Tensor:
        """[N, 3] the doubt at positions ``xy`` (:meth:`sample`, transposed), whatever the
        push (``lengths`` is read by a place field's :meth:`PlaceField.variance`, not here)."""
        return self.sample(xy).t()

    def nodes(self) -> torch.Tensor:
        """[ny * nx, 2] the grid's node positions (world, m), row-major over (y, x)."""
        ny, nx = self.shape
        gx = self.origin[0] + self.cell * torch.arange(nx, dtype=torch.float64)
        gy = self.origin[1] + self.cell * torch.arange(ny, dtype=torch.float64)
        yy, xx = torch.meshgrid(gy, gx, indexing="ij")
        return torch.stack((xx, yy), -1).reshape(-1, 2).float()

    def holds(self, place: PlaceField) -> bool:
        """Whether ``place``'s grid lies within this grid with its nodes among ours (its cell
        a whole multiple of ours): then :meth:`stacked` reproduces the field exactly."""
        ratio = place.cell / self.cell
        off = (np.subtract(place.origin, self.origin)) / self.cell
        ny, nx = self.shape
        ny_p, nx_p = place.shape
        end = off + ratio * np.array([nx_p - 1, ny_p - 1])
        whole = lambda v: np.all(np.abs(v - np.round(v)) < 1e-6)
        return bool(whole(ratio) and whole(off) and (off > -1e-6).all()
                    and end[0] < nx - 1 + 1e-6 and end[1] < ny - 1 + 1e-6)

    def stacked(self, place: Optional[PlaceField], place_grid, scaled: tuple) -> torch.Tensor:
        """[1, 3, ny, nx] one table of the place field's variance (``place_grid``, its
        :meth:`PlaceField.scaled`, read at this grid's nodes; 0 without a field) less the
        known part (``scaled``, :meth:`scaled`): ``prior + sample`` of it is the field plus
        the doubt, in one read (MPPI's path and the total variance)."""
        grid, _ = scaled
        if place is None:
            return -grid
        ny, nx = self.shape
        return place.sample(self.nodes(), place_grid).view(1, 3, ny, nx) - grid

    def sample_stacked(self, xy: torch.Tensor, stacked: torch.Tensor,
                       prior: torch.Tensor) -> torch.Tensor:
        """[3, N] ``prior`` [3, 1] plus the :meth:`stacked` table read at ``xy``, never below
        0: the place field and the doubt together."""
        return self._field.sample(xy, stacked).add_(prior).clamp_min_(0.0)

    # ------------------------------------------------------------------ persistence
    def to_dict(self) -> dict:
        """The JSON-ready part (``known`` travels as a tensor)."""
        return {"origin": list(self.origin), "cell": self.cell, "bandwidth": self.bandwidth,
                "prior_var": [float(v) for v in self.prior_var],
                "prior_rows": list(self.prior_rows)}

    @classmethod
    def from_saved(cls, config: dict, known) -> "DataCoverage":
        return cls(tuple(config["origin"]), float(config["cell"]), known,
                   config["prior_var"], tuple(config["prior_rows"]), float(config["bandwidth"]))

    def describe(self) -> dict:
        return dict(self.to_dict(), nodes=list(self.shape),
                    prior_sigma=[float(v) ** 0.5 for v in self.prior_var])


def fit_coverage(xy, physics_errors, var, bandwidth: float = COVERAGE_BANDWIDTH,
                 cover: Optional[PlaceField] = None) -> tuple[DataCoverage, dict]:
    """The doubt where the training data have no pushes (module docstring).

    Args:
        xy: [n, 2] the training rows' start positions (world, m).
        physics_errors: [n, 3] the analytic model's box-frame errors on those rows (the angle
            is wrapped here).
        var: [n, 3] the model's variance of those rows (k_d's numerator).
        bandwidth: h (m), > 0.
        cover: a place field whose grid the coverage's grid must contain (so that a model
            can read both from one table: :meth:`DataCoverage.stacked`).
    Returns:
        (coverage, record): the record names s_d, k_d, the bandwidth and the grid.
    Raises:
        ValueError: mismatched, empty or non-finite arrays, or a bad bandwidth.
    """
    xy = np.asarray(xy, dtype=float)
    e = np.array(physics_errors, dtype=float)
    var = np.asarray(var, dtype=float)
    if xy.ndim != 2 or xy.shape[1] < 2 or len(xy) < 1 or e.shape != (len(xy), 3) or \
            var.shape != e.shape:
        raise ValueError(f"fit_coverage expects xy [n >= 1, 2], physics_errors and var [n, 3], "
                         f"got {xy.shape}, {e.shape}, {var.shape}")
    xy = xy[:, :2]
    if not (np.isfinite(xy).all() and np.isfinite(e).all() and np.isfinite(var).all()):
        raise ValueError("fit_coverage: NaN or inf in the training rows")
    if not bandwidth > 0:
        raise ValueError(f"fit_coverage: bandwidth must be > 0, got {bandwidth}")
    h = float(bandwidth)
    e[:, 2] = wrap_angle(e[:, 2])
    prior = np.clip((e * e).mean(0), _VAR_FLOOR, None)                          # s_d^2
    k = np.clip(np.median(np.clip(var, 0.0, None), 0) / prior, *COVERAGE_K)     # k_d
    cell = h / 2.0
    lo, hi = xy.min(0) - 3 * h, xy.max(0) + 3 * h
    if cover is not None:
        # the field's cell split into whole parts and its nodes among ours: the field read at
        # our nodes and interpolated here is the field itself (bilinear in each of its cells)
        cell = cover.cell / math.ceil(cover.cell / cell - 1e-9)
        ny_p, nx_p = cover.shape
        o = np.asarray(cover.origin, dtype=float)
        top = o + cover.cell * np.array([nx_p - 1, ny_p - 1])
        lo = o - cell * np.ceil(np.maximum(o - lo, 0.0) / cell - 1e-9)
        hi = np.maximum(hi, top)
    nx, ny = (int(math.ceil((hi[j] - lo[j]) / cell)) + 1 for j in (0, 1))
    gx, gy = lo[0] + cell * np.arange(nx), lo[1] + cell * np.arange(ny)
    nodes = np.stack(np.meshgrid(gx, gy), -1).reshape(-1, 2)            # row-major over (y, x)
    w = np.zeros(len(nodes))
    for i in range(0, len(xy), 2000):                                   # [nodes, 2000] at most
        w += _kernel(nodes, xy[i:i + 2000], h).sum(1)
    known = prior[None, :] * w[:, None] / (w[:, None] + k[None, :])     # [ny * nx, 3]
    cov = DataCoverage((lo[0], lo[1]), cell, known.T.reshape(3, ny, nx), prior, tuple(k), h)
    record = {"rows": int(len(xy)), "bandwidth": h, "prior_sigma": np.sqrt(prior).tolist(),
              "prior_rows": k.tolist(), "nodes": [ny, nx]}
    return cov, record
