"""The table's friction, tile by tile (pure: no pybullet, no rclpy).

A :class:`TableSurface` holds the box-table friction coefficient of every tile of the table top
(push_common.world_config.SurfaceConfig): a seeded layout, deterministic patches, and
unpredictable zones whose tiles are redrawn for every push. The simulated worlds
(push_sim.world) read it under each foot pad of the box at every physics step; figures and
benchmarks read it to draw and classify the zones.

Tile (i, j) covers x in [i, i + 1) * tile_size and y in [j, j + 1) * tile_size (world frame,
metres): the grid is aligned with the world origin, so zones and patches given in multiples of
the tile size cover whole tiles. A tile belongs to a zone or patch when its centre lies inside.

Shapes: P points [P, 2] (world x, y, m); tile arrays [I, J] (I along x, J along y).
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from push_common.world_config import Rectangle, SurfaceConfig


class TableSurface:
    """Friction of every tile of ``table`` (a Rectangle, world frame) under ``config``.

    Attributes:
        layout: [I, J] friction with every zone at its layout value (what a deterministic
            world keeps).
        friction: [I, J] the friction in force now (zones as last drawn).
        zone_masks: one [I, J] bool mask per zone.
    """

    def __init__(self, config: SurfaceConfig, table: Rectangle):
        self.config = config
        self.table = table
        ts = config.tile_size
        self.i0 = int(math.floor(table.x[0] / ts + 1e-9))
        self.j0 = int(math.floor(table.y[0] / ts + 1e-9))
        i1 = int(math.ceil(table.x[1] / ts - 1e-9))
        j1 = int(math.ceil(table.y[1] / ts - 1e-9))
        self.shape = (max(1, i1 - self.i0), max(1, j1 - self.j0))
        cx = (np.arange(self.i0, self.i0 + self.shape[0]) + 0.5) * ts
        cy = (np.arange(self.j0, self.j0 + self.shape[1]) + 0.5) * ts
        self.centres_x, self.centres_y = np.meshgrid(cx, cy, indexing="ij")   # [I, J] each
        rng = np.random.default_rng(int(config.layout_seed))
        lo, hi = config.tile_friction
        self.layout = np.exp(rng.uniform(math.log(lo), math.log(hi), self.shape))
        for patch in config.patches:
            self.layout[self._mask(patch.region)] = patch.friction
        self.zone_masks = [self._mask(z.region) for z in config.zones]
        # Per zone: the cell of every zone tile (cells of cell_size on the world grid).
        self.zone_cells = []
        for z, mask in zip(config.zones, self.zone_masks):
            ci = np.floor(self.centres_x[mask] / z.cell_size).astype(int)
            cj = np.floor(self.centres_y[mask] / z.cell_size).astype(int)
            _, inverse = np.unique(np.column_stack([ci, cj]), axis=0, return_inverse=True)
            self.zone_cells.append(inverse.reshape(-1))
        self.friction = self.layout.copy()

    def _mask(self, region: Rectangle) -> np.ndarray:
        return ((self.centres_x >= region.x[0]) & (self.centres_x <= region.x[1])
                & (self.centres_y >= region.y[0]) & (self.centres_y <= region.y[1]))

    # --- per push -----------------------------------------------------------------------------
    def redraw(self, rng: np.random.Generator) -> int:
        """Draw new friction for every zone cell (log-uniform over the zone's range), from
        ``rng``; returns the number of cells drawn."""
        n = 0
        for zone, mask, cells in zip(self.config.zones, self.zone_masks, self.zone_cells):
            lo, hi = zone.friction
            count = int(cells.max()) + 1 if cells.size else 0
            values = np.exp(rng.uniform(math.log(lo), math.log(hi), count))
            self.friction[mask] = values[cells]
            n += count
        return n

    def restore(self) -> None:
        """Every tile back at its layout friction."""
        self.friction[...] = self.layout

    # --- look-ups -----------------------------------------------------------------------------
    def tile_index(self, points) -> tuple[np.ndarray, np.ndarray]:
        """Tile indices (i [P], j [P]) of points [P, 2], clipped to the table's tiles."""
        p = np.atleast_2d(np.asarray(points, dtype=float))
        ts = self.config.tile_size
        i = np.clip(np.floor(p[:, 0] / ts).astype(int) - self.i0, 0, self.shape[0] - 1)
        j = np.clip(np.floor(p[:, 1] / ts).astype(int) - self.j0, 0, self.shape[1] - 1)
        return i, j

    def friction_at(self, points) -> np.ndarray:
        """Friction [P] in force at points [P, 2] (world x, y)."""
        i, j = self.tile_index(points)
        return self.friction[i, j]

    def layout_at(self, points) -> np.ndarray:
        """Layout friction [P] at points [P, 2]."""
        i, j = self.tile_index(points)
        return self.layout[i, j]

    def in_zone(self, points) -> np.ndarray:
        """[P] bool: the tile under each point belongs to an unpredictable zone."""
        if not self.zone_masks:
            return np.zeros(len(np.atleast_2d(points)), dtype=bool)
        i, j = self.tile_index(points)
        return np.any(np.stack([m[i, j] for m in self.zone_masks]), axis=0)

    def zone_fraction(self, poses, half_extents: Sequence[float], samples: int = 6) -> np.ndarray:
        """Fraction [N] of each box footprint (poses [N, 3], half extents (a, b)) lying on
        unpredictable-zone tiles, from a ``samples`` x ``samples`` grid of points."""
        s = np.atleast_2d(np.asarray(poses, dtype=float))
        a, b = half_extents
        u = (np.arange(samples) + 0.5) / samples * 2.0 - 1.0
        gx, gy = np.meshgrid(u * a, u * b, indexing="ij")
        local = np.column_stack([gx.ravel(), gy.ravel()])                      # [S, 2]
        c, sn = np.cos(s[:, 2]), np.sin(s[:, 2])
        wx = s[:, None, 0] + c[:, None] * local[None, :, 0] - sn[:, None] * local[None, :, 1]
        wy = s[:, None, 1] + sn[:, None] * local[None, :, 0] + c[:, None] * local[None, :, 1]
        pts = np.column_stack([wx.ravel(), wy.ravel()])
        return self.in_zone(pts).reshape(len(s), -1).mean(axis=1)

    def regions(self) -> list[tuple[str, Rectangle]]:
        """("zone" | "patch" | "hole", Rectangle) of every zone, patch and hole, for figures
        and docs."""
        return ([("zone", z.region) for z in self.config.zones]
                + [("patch", p.region) for p in self.config.patches]
                + [("hole", h.region) for h in self.config.holes])
