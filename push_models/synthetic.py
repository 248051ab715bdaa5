"""Synthetic push transitions with known dynamics and known noise (pure; tests and benchmarks).

The response is "linear-ish" and lives in the box frame, as the learned models' target does. A
push is ``u = [s, alpha, L]`` (push_common.geometry: the contact's perimeter coordinate, the
angle off the face's inward normal, the length)::

    delta_xy    = g(x, y) * L * d                              (d: unit push direction, box frame)
    g(x, y)     = gain * (1 + position_amplitude * sin(2 pi x / wavelength)
                               * cos(2 pi y / wavelength))  (a table whose friction varies)
    delta_theta = rot_gain * (p x d) / r     rotation="torque" (p: contact point on the box,
                                             r = half diagonal, cross in z; continuous in the
                                             push's features: the learned models' test world)
    delta_theta = rot_gain * (2 contact - 1)  rotation="linear" (linear along each face, and
                                             jumping at its corners)
    next_state  = apply_delta_box(state, delta + noise),  noise ~ N(0, diag(noise_sigma^2))

so a push through the centre translates the box and an off-centre push turns it in the sense of
the torque (contact 0 on face -x pushed along +x, point (-a, +b): clockwise, delta_theta < 0).
:meth:`SyntheticPushWorld.sample_actions` draws s uniform in [0, 4), alpha uniform in
[-max_angle, max_angle] and L uniform in ``length_range``.
Shapes: N rows; states, actions, next_states [N, 3].
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from push_common.geometry import apply_delta_box, push_contact, wrap_angle

BOX_SIZE_XY = (0.16, 0.10)


@dataclass
class SyntheticPushWorld:
    """Parameters of the synthetic dynamics (module docstring). Lengths in metres, angles rad."""

    gain: float = 0.8
    length_range: tuple = (0.03, 0.07)
    max_angle: float = 1.2
    rot_gain: float = 0.3
    noise_sigma: tuple = (0.002, 0.002, 0.02)
    box_size_xy: tuple = BOX_SIZE_XY
    rotation: str = "torque"
    position_amplitude: float = 0.0
    wavelength: float = 0.6

    def __post_init__(self):
        if self.rotation not in ("torque", "linear"):
            raise ValueError(f"rotation={self.rotation!r}: expected 'torque' or 'linear'")

    def clean_delta(self, states, actions) -> np.ndarray:
        """Noise-free box-frame delta [N, 3] for states [N, 3] and actions [N, 3] (s, alpha, L)."""
        s = np.atleast_2d(np.asarray(states, dtype=float))
        half = (self.box_size_xy[0] / 2, self.box_size_xy[1] / 2)
        c = push_contact(actions, half)
        d, length = c["direction"], c["length"]
        k = 2.0 * np.pi / self.wavelength
        g = self.gain * (1.0 + self.position_amplitude * np.sin(k * s[:, 0]) * np.cos(k * s[:, 1]))
        move = (g * length)[:, None] * d
        if self.rotation == "linear":
            return np.column_stack([move, self.rot_gain * (2.0 * c["contact"] - 1.0)])
        r = float(np.hypot(*half))
        p = c["point"]
        torque = p[:, 0] * d[:, 1] - p[:, 1] * d[:, 0]
        return np.column_stack([move, self.rot_gain * torque / r])

    def sample_actions(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """[n, 3] pushes (s, alpha, L): s ~ U[0, 4), alpha ~ U[-max_angle, max_angle],
        L ~ U[length_range]."""
        return np.column_stack([rng.uniform(0.0, 4.0, n),
                                rng.uniform(-self.max_angle, self.max_angle, n),
                                rng.uniform(*self.length_range, n)])

    def sample(self, n: int, rng: np.random.Generator, x_range=(-0.3, 0.3), y_range=(-0.3, 0.3),
               exclude=None):
        """Random transitions on a rectangle of the table.

        Args:
            n: number of transitions (>= 1).
            rng: numpy Generator (all randomness).
            x_range, y_range: (low, high) of the start positions, metres.
            exclude: optional ((x0, x1), (y0, y1)) rectangle with no start states (rejection
                sampling), to leave a region out of the data.
        Returns:
            dict of [n, 3] arrays: states, actions, next_states, deltas (noisy box-frame
            targets), clean_deltas.
        """
        if n < 1:
            raise ValueError(f"n must be >= 1, got {n}")
        xy = np.empty((0, 2))
        while len(xy) < n:
            cand = np.column_stack([rng.uniform(*x_range, 2 * n), rng.uniform(*y_range, 2 * n)])
            if exclude is not None:
                (ex0, ex1), (ey0, ey1) = exclude
                inside = (cand[:, 0] >= ex0) & (cand[:, 0] <= ex1) & \
                         (cand[:, 1] >= ey0) & (cand[:, 1] <= ey1)
                cand = cand[~inside]
            xy = np.vstack([xy, cand])
        states = np.column_stack([xy[:n], rng.uniform(-np.pi, np.pi, n)])
        states[:, 2] = wrap_angle(states[:, 2])
        actions = self.sample_actions(n, rng)
        clean = self.clean_delta(states, actions)
        deltas = clean + rng.normal(size=(n, 3)) * np.asarray(self.noise_sigma)
        return {"states": states, "actions": actions,
                "next_states": apply_delta_box(states, deltas), "deltas": deltas,
                "clean_deltas": clean}
