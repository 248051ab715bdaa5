"""Figures of the paper's kind (pure: matplotlib, no rclpy). All take arrays, write PNG files.

* :func:`push_sequence_figure`: box outlines at every push, the goal, sampled rollouts.
* :func:`paths_over_heatmap`: executed paths (and waypoints) over an uncertainty heat map.
* :func:`lesion_figure`: data next to the uncertainty heat map, one row per lesion.

Every top-down figure draws the world's unpredictable zones (orange hatched), friction patches
(grey hatched) and holes (black): ``surface`` is a list of ("zone" | "patch" | "hole", (x_min,
x_max, y_min, y_max)), as from :func:`surface_regions`.
"""
from __future__ import annotations

from pathlib import Path
from typing import Optional, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Circle, Polygon, Rectangle

from push_common import provenance
from push_common.geometry import box_to_world

DEFAULT_BOX = (0.16, 0.10)
_SURFACE_STYLE = {"zone": dict(fc=(1.0, 0.55, 0.1, 0.18), ec="darkorange", hatch="//",
                               label="unpredictable zone"),
                  "patch": dict(fc=(0.3, 0.3, 0.3, 0.12), ec="dimgrey", hatch="..",
                                label="friction patch"),
                  "hole": dict(fc=(0.0, 0.0, 0.0, 0.85), ec="black", hatch=None,
                               label="hole (box lost)"),
                  "unseen": dict(fc=(0.0, 0.0, 0.0, 0.0), ec="navy", hatch=None, ls="--",
                                 label="no training data")}


def _png_provenance() -> dict:
    """The PNG's Description: the provenance record of the run that draws it."""
    return provenance.png_metadata(provenance.current().record())


def surface_regions(world="baxter") -> list:
    """[("zone" | "patch" | "hole" | "unseen", (x_min, x_max, y_min, y_max))] of a world's
    table: ``world`` a name (push_common.world_config) or a WorldConfig."""
    from push_common.world_config import world_config
    cfg = (world_config(world) if isinstance(world, str) else world).surface
    return ([("zone", (*z.region.x, *z.region.y)) for z in cfg.zones]
            + [("patch", (*p.region.x, *p.region.y)) for p in cfg.patches]
            + [("hole", (*h.region.x, *h.region.y)) for h in cfg.holes]
            + [("unseen", (*u.region.x, *u.region.y)) for u in cfg.unseen])


def draw_surface(ax, surface: Optional[Sequence] = None) -> None:
    """Outline the zones and patches of ``surface`` (module docstring) on a top-down axis."""
    seen = set()
    for kind, (x0, x1, y0, y1) in surface or []:
        style = dict(_SURFACE_STYLE[kind])
        label = style.pop("label") if kind not in seen else None
        seen.add(kind)
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, lw=0.8, label=label, **style))


def box_outline(state, size=DEFAULT_BOX) -> np.ndarray:
    """[4, 2] world corners of the box at ``state`` [3]."""
    a, b = size[0] / 2.0, size[1] / 2.0
    corners = np.array([[-a, -b], [a, -b], [a, b], [-a, b]])
    s = np.repeat(np.asarray(state, float).reshape(1, 3), 4, 0)
    return box_to_world(s, corners)


def _draw_box(ax, state, size, **kw):
    ax.add_patch(Polygon(box_outline(state, size), closed=True, fill=False, **kw))
    tip = box_outline(state, size)[1:3].mean(0)  # centre of the +x face: shows orientation
    ax.plot([state[0], tip[0]], [state[1], tip[1]], color=kw.get("edgecolor", "k"), lw=0.8)


def push_sequence_figure(path, poses: np.ndarray, goal: Sequence[float],
                         rollouts: Optional[list] = None, title: str = "",
                         size=DEFAULT_BOX, table: Optional[Sequence[float]] = None,
                         uncertainty: Optional[Sequence[float]] = None,
                         surface: Optional[Sequence] = None) -> Path:
    """Red frames: start and the pose after every push; blue: the goal; thin lines: the sampled
    rollouts of each push (coloured by cost rank); circles: predicted uncertainty (m).

    Args:
        poses: [K + 1, 3] start and the pose after each of K pushes.
        goal: [3].
        rollouts: per push, an array [N, T + 1, 3] of sampled states (optional).
        uncertainty: per push, the predicted sigma-hat of the chosen action (optional).
    """
    poses = np.asarray(poses, float)
    fig, ax = plt.subplots(figsize=(6, 6))
    if table is not None:
        ax.add_patch(Rectangle((table[0], table[2]), table[1] - table[0], table[3] - table[2],
                               fill=False, ls=":", ec="grey"))
    draw_surface(ax, surface)
    cmap = plt.get_cmap("viridis")
    for roll in rollouts or []:
        roll = np.asarray(roll)
        if roll.size == 0:
            continue
        for i in range(min(len(roll), 40)):
            ax.plot(roll[i, :, 0], roll[i, :, 1], color=cmap(i / max(len(roll) - 1, 1)),
                    lw=0.4, alpha=0.5)
    for k, s in enumerate(poses):
        _draw_box(ax, s, size, edgecolor="tab:red", lw=1.6 if k == 0 else 0.9,
                  alpha=1.0 if k in (0, len(poses) - 1) else 0.6)
        if uncertainty is not None and 0 < k <= len(uncertainty):
            ax.add_patch(plt.Circle(s[:2], float(uncertainty[k - 1]), color="tab:blue",
                                    alpha=0.15))
    ax.plot(poses[:, 0], poses[:, 1], "-", color="tab:red", lw=0.8)
    if surface:
        ax.legend(loc="best", fontsize=7)
    _draw_box(ax, np.asarray(goal, float), size, edgecolor="tab:blue", lw=2.0)
    ax.set_aspect("equal")
    pad = 0.12
    allxy = np.vstack([poses[:, :2], np.asarray(goal, float)[None, :2]])
    ax.set_xlim(allxy[:, 0].min() - pad, allxy[:, 0].max() + pad)
    ax.set_ylim(allxy[:, 1].min() - pad, allxy[:, 1].max() + pad)
    ax.set_xlabel("x (m, world)")
    ax.set_ylabel("y (m, world)")
    ax.set_title(title or f"{len(poses) - 1} pushes")
    path = Path(path)
    fig.tight_layout()
    fig.savefig(path, dpi=120, metadata=_png_provenance())
    plt.close(fig)
    return path


def _heat(ax, grid, xs, ys, vmax=None):
    im = ax.imshow(grid, origin="lower", extent=(xs[0], xs[-1], ys[0], ys[-1]),
                   cmap="inferno", vmin=0.0, vmax=vmax, aspect="equal")
    return im


def paths_over_heatmap(path, grid: np.ndarray, xs: np.ndarray, ys: np.ndarray,
                       paths: dict, waypoints: Optional[np.ndarray] = None,
                       start=None, goal=None, title: str = "", size=DEFAULT_BOX,
                       surface: Optional[Sequence] = None, rollouts: Optional[dict] = None,
                       uncertainty: Optional[dict] = None, circle_scale: float = 2.0) -> Path:
    """Executed paths {label: [K, 3] poses} over the heat map grid [H, W] (axes xs [W], ys [H]).

    ``rollouts`` {label: [[N, T + 1, 3] per push]}: the planner's sampled rollouts, drawn thin
    from every fourth pose; ``uncertainty`` {label: [K] predicted sigma-hat of each push}: a
    circle of radius ``circle_scale`` sigma-hat at each push's start (the paper's Figure 4).
    """
    fig, ax = plt.subplots(figsize=(7, 6))
    im = _heat(ax, grid, xs, ys)
    draw_surface(ax, surface)
    fig.colorbar(im, ax=ax, label="mean predicted uncertainty (m)")
    colours = ["white", "cyan", "lime", "magenta"]
    for (label, poses), c in zip(paths.items(), colours):
        poses = np.asarray(poses, float)
        for k, r in enumerate((rollouts or {}).get(label, [])):
            if k % 4 == 0:
                for line in np.asarray(r)[:20]:
                    ax.plot(line[:, 0], line[:, 1], "-", color=c, lw=0.3, alpha=0.5)
        for s, u in zip(poses, (uncertainty or {}).get(label, [])):
            if np.isfinite(u) and u > 0:
                ax.add_patch(Circle((s[0], s[1]), circle_scale * u, fill=False, ec=c, lw=0.5))
        ax.plot(poses[:, 0], poses[:, 1], "-", color=c, lw=1.8, label=label)
        for s in poses[::max(1, len(poses) // 8)]:
            ax.add_patch(Polygon(box_outline(s, size), closed=True, fill=False, ec=c, lw=0.6,
                                 ls="--"))
    if waypoints is not None and len(waypoints):
        w = np.asarray(waypoints, float)
        ax.plot(w[:, 0], w[:, 1], "o", color="red", ms=4, label="waypoints (Algorithm 2)")
    if start is not None:
        ax.add_patch(Polygon(box_outline(start, size), closed=True, fc="grey", ec="k",
                             alpha=0.7))
    if goal is not None:
        ax.add_patch(Polygon(box_outline(goal, size), closed=True, fc="grey", ec="k",
                             alpha=0.7))
    ax.legend(loc="upper right", fontsize=8)
    ax.set_xlabel("x (m, world)")
    ax.set_ylabel("y (m, world)")
    ax.set_title(title)
    path = Path(path)
    fig.tight_layout()
    fig.savefig(path, dpi=120, metadata=_png_provenance())
    plt.close(fig)
    return path


def lesion_figure(path, rows: list, surface: Optional[Sequence] = None) -> Path:
    """One row per lesion: data (starts as green crosses, positions after as red crosses, the
    lesioned rectangles dashed) left, uncertainty heat map right (the paper's lesion figure).

    Each row: dict(states [N, 3], next_states [N, 3], regions [...], grid [H, W], xs, ys,
    title).
    """
    fig, axes = plt.subplots(len(rows), 2, figsize=(9, 3.6 * len(rows)), squeeze=False)
    vmax = max(float(np.nanmax(r["grid"])) for r in rows)
    for (ax_d, ax_h), r in zip(axes, rows):
        s, n = np.asarray(r["states"]), np.asarray(r["next_states"])
        ax_d.plot(s[:, 0], s[:, 1], "x", color="green", ms=3)
        ax_d.plot(n[:, 0], n[:, 1], "x", color="red", ms=3)
        for x0, x1, y0, y1 in r.get("regions", []):
            for ax in (ax_d, ax_h):
                ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, ls="--",
                                       ec="tab:blue", lw=1.2))
        for ax in (ax_d, ax_h):
            draw_surface(ax, surface)
        xs, ys = r["xs"], r["ys"]
        ax_d.set_xlim(xs[0], xs[-1])
        ax_d.set_ylim(ys[0], ys[-1])
        ax_d.set_aspect("equal")
        ax_d.set_title(f"{r.get('title', '')}: {len(s)} pushes")
        im = _heat(ax_h, r["grid"], xs, ys, vmax=vmax)
        ax_h.set_title("mean predicted uncertainty (m)")
        fig.colorbar(im, ax=ax_h)
    path = Path(path)
    fig.tight_layout()
    fig.savefig(path, dpi=110, metadata=_png_provenance())
    plt.close(fig)
    return path


def study_figure(path, grid: np.ndarray, xs: np.ndarray, ys: np.ndarray, runs: dict,
                 labels: dict, surface: Optional[Sequence] = None) -> Path:
    """The aversion study: per planner (``runs``: key -> list of dicts with ``poses`` [K + 1, 3]
    and ``final_error``) every executed path over the heat map, and the final errors side by
    side (one dot per start/goal pair, the 90th percentile marked)."""
    keys = list(runs)
    fig, axes = plt.subplots(1, len(keys) + 1, figsize=(4.2 * (len(keys) + 1), 4.0))
    vmax = float(np.nanmax(grid))
    for ax, key in zip(axes, keys):
        _heat(ax, grid, xs, ys, vmax=vmax)
        draw_surface(ax, surface)
        for r in runs[key]:
            p = np.asarray(r["poses"], float)
            ax.plot(p[:, 0], p[:, 1], "-", color="lime" if r["success"] else "cyan", lw=0.9)
            ax.plot(p[0, 0], p[0, 1], "o", color="white", ms=2.5)
            ax.plot(p[-1, 0], p[-1, 1], "x", color="white", ms=3)
        ok = sum(r["success"] for r in runs[key])
        ax.set_title(f"{labels[key]}\n{ok}/{len(runs[key])} reached (green)", fontsize=8)
        ax.set_xlabel("x (m)")
    ax = axes[-1]
    for i, key in enumerate(keys):
        e = np.maximum(1e3 * np.array([r["final_error"] for r in runs[key]]), 1.0)
        jitter = np.random.default_rng(i).uniform(-0.12, 0.12, e.size)
        ax.plot(np.full(e.size, i) + jitter, e, "o", ms=3, alpha=0.7)
        if e.size:
            ax.plot([i - 0.3, i + 0.3], [np.percentile(e, 90)] * 2, "k-", lw=1.5)
    ax.axhline(20.0, color="grey", ls="--", lw=0.8)
    ax.set_yscale("log")
    ax.set_ylim(bottom=1.0)
    ax.set_xticks(range(len(keys)), keys, rotation=30, fontsize=8)
    ax.set_ylabel("final position error (mm)")
    ax.set_title("bar: 90th percentile; dashed: 2 cm", fontsize=8)
    path = Path(path)
    fig.tight_layout()
    fig.savefig(path, dpi=110, metadata=_png_provenance())
    plt.close(fig)
    return path
