"""push_planner.runs.figures: the worlds' regions drawn where they lie (the study's and the
sweeps' figures draw the hazard's hole and the region without data)."""
import matplotlib.pyplot as plt
import numpy as np
import pytest

from push_common.world_config import (
    PLANAR_HAZARD_HOLE,
    PLANAR_HAZARD_SURFACE,
    PLANAR_UNSEEN_SURFACE,
    world_config,
)
from push_planner.runs.figures import draw_surface, study_figure, surface_regions


def _rect(r):
    return (*r.x, *r.y)


@pytest.mark.parametrize("surface, kind, region", [
    (PLANAR_HAZARD_SURFACE, "hole", _rect(PLANAR_HAZARD_HOLE)),
    (PLANAR_UNSEEN_SURFACE, "unseen", _rect(PLANAR_UNSEEN_SURFACE.unseen[0].region)),
])
def test_the_hole_and_the_unseen_region_are_drawn_where_they_lie(surface, kind, region):
    cfg = world_config("planar", surface=surface)
    regions = surface_regions(cfg)
    assert (kind, region) in regions
    assert ("zone", _rect(cfg.surface.zones[0].region)) in regions
    fig, ax = plt.subplots()
    try:
        draw_surface(ax, regions)
        drawn = {(round(p.get_x(), 9), round(p.get_x() + p.get_width(), 9), round(p.get_y(), 9),
                  round(p.get_y() + p.get_height(), 9)): p.get_label() for p in ax.patches}
        x0, x1, y0, y1 = region
        label = drawn[(round(x0, 9), round(x1, 9), round(y0, 9), round(y1, 9))]
        assert label == {"hole": "hole (box lost)", "unseen": "no training data"}[kind]
        assert len(ax.patches) == len(regions)
    finally:
        plt.close(fig)


def test_the_plain_world_has_neither(tmp_path):
    kinds = {k for k, _ in surface_regions("planar")}
    assert "hole" not in kinds and "unseen" not in kinds and "zone" in kinds
    # the study's figure takes the regions and writes a PNG
    grid, xs, ys = np.ones((4, 4)), np.linspace(-0.4, 0.4, 4), np.linspace(-0.3, 0.3, 4)
    runs = {"gamma0": [{"poses": [[-0.3, 0, 0], [0.3, 0, 0]], "final_error": 0.01,
                        "success": True}]}
    out = study_figure(tmp_path / "s.png", grid, xs, ys, runs, {"gamma0": "gamma = 0"},
                       surface=surface_regions(world_config("planar",
                                                            surface=PLANAR_HAZARD_SURFACE)))
    assert out.stat().st_size > 1000 and out.read_bytes()[:4] == b"\x89PNG"
