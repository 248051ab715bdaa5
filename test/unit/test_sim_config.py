"""The world's and the simulation's configs as data: every plain field is a described, ranged
setting; each config checks its settings and its cross-field rules, naming the class and field."""
import math

import pytest

from push_common.settings import describe, settings_of
from push_common.world_config import (
    PLANAR_SURFACE,
    FrictionPatch,
    NoiseConfig,
    PusherSpec,
    PushPlanConfig,
    Rectangle,
    SurfaceConfig,
    UnpredictableZone,
    WorldChoice,
    WorldConfig,
    world_config,
)
from push_sim.collection import CollectionConfig
from push_sim.gantry import GantryConfig
from push_sim.kinematics import KinematicsConfig, Workspace

CONFIGS = (WorldConfig, SurfaceConfig, NoiseConfig, PusherSpec, PushPlanConfig, WorldChoice,
           UnpredictableZone, FrictionPatch, CollectionConfig, KinematicsConfig, GantryConfig,
           Workspace)
# The fields that are parts (configs or values of their own), not settings.
PARTS = {"box_workspace", "pusher", "noise", "surface", "zones", "patches", "holes", "unseen",
         "region", "avoid"}


@pytest.mark.parametrize("cls", CONFIGS, ids=lambda c: c.__name__)
def test_every_plain_field_is_a_described_setting(cls):
    import dataclasses
    described = {f.name for f, _ in settings_of(cls)}
    assert {f.name for f in dataclasses.fields(cls)} - described <= PARTS
    for row in describe(cls):
        assert row["doc"].endswith((".", ")")) and len(row["doc"]) > 10, row


@pytest.mark.parametrize("make, words", [
    (lambda: PusherSpec(radius=0.0), "PusherSpec.radius must be > 0"),
    (lambda: NoiseConfig(friction_jitter=0.5), "NoiseConfig.friction_jitter must be <= 0.33"),
    (lambda: PushPlanConfig(velocity_scale=0.0), "PushPlanConfig.velocity_scale must be >= 0.05"),
    (lambda: PushPlanConfig(push_height=0.0), "PushPlanConfig.push_height must be > 0"),
    (lambda: WorldConfig(box_size=(0.1, 0.1)), "WorldConfig.box_size must have 3 entries"),
    (lambda: WorldConfig(pad_grid=(2.5, 3)), "pad_grid must be two integers"),
    (lambda: WorldConfig(floor_height=-0.1), "floor must lie below the table"),
    (lambda: UnpredictableZone(Rectangle((0, 1), (0, 1)), friction=(1.0, 0.5)),
     "UnpredictableZone.friction must be (low, high) with low <= high"),
    (lambda: Workspace(x=(0.9, 0.4)), "Workspace.x must be (low, high) with low < high"),
    (lambda: KinematicsConfig(arm="middle"), "KinematicsConfig.arm must be one of"),
    (lambda: Rectangle((0.0, math.inf), (0.0, 1.0)), "Rectangle.x must be finite"),
])
def test_a_bad_value_is_refused_with_class_and_field(make, words):
    with pytest.raises(ValueError) as info:
        make()
    assert words in str(info.value)


def test_settings_are_normalised_and_parts_follow_the_world():
    w = WorldConfig(pad_grid=(4.0, 2.0), initial_box_pose=[0.6, -0.25, 0])
    assert w.pad_grid == (4, 2) and all(isinstance(n, int) for n in w.pad_grid)
    assert w.initial_box_pose == (0.6, -0.25, 0.0)
    planar = world_config("planar")
    assert planar.surface is PLANAR_SURFACE and planar.box_workspace.contains(0.4, 0.3)
    assert not WorldConfig().box_workspace.contains(0.4, 0.3)
    # push_height None is "the box's mid-height", a value of its own, not a number.
    assert PushPlanConfig().push_height is None
    assert PushPlanConfig(push_height=0.03).push_height == 0.03


def test_collection_config_validates_its_settings_and_regions():
    bad = CollectionConfig(margin=0.6)
    with pytest.raises(ValueError, match="CollectionConfig.margin must be <= 0.49"):
        bad.validate()
    with pytest.raises(ValueError, match="theta_range must be"):
        CollectionConfig(theta_range=(1.0, -1.0)).validate()
    ok = CollectionConfig(pushes=5, start_region=[0.56, 0.70, -0.45, -0.05])
    ok.validate()
    assert ok.start_region == (0.56, 0.70, -0.45, -0.05)


def test_holes_tile_the_table_and_bad_holes_are_refused():
    """table_slabs covers the table less the holes exactly (area, and no slab reaches into a
    hole); a hole off the table or two overlapping holes are refused with the reason; a hole
    may lie inside a zone (the planar hazard world's does)."""
    from push_common.world_config import (
        PLANAR_HAZARD_SURFACE,
        Hole,
        Rectangle,
        SurfaceConfig,
        table_slabs,
    )
    table = world_config("planar").table_rectangle
    holes = [Rectangle((-0.1, 0.1), (-0.05, 0.05)), Rectangle((0.3, 0.6), (0.2, 0.5))]
    slabs = table_slabs(table, holes)

    def area(r):
        return (r.x[1] - r.x[0]) * (r.y[1] - r.y[0])
    assert sum(area(s) for s in slabs) == pytest.approx(area(table) - sum(map(area, holes)))
    assert not any(s.overlaps(h) for s in slabs for h in holes)
    assert not any(a.overlaps(b) for i, a in enumerate(slabs) for b in slabs[i + 1:])
    assert table_slabs(table, []) == [table]
    with pytest.raises(ValueError, match="hole 0 .* is not on the table"):
        world_config("planar", surface=SurfaceConfig(holes=(Hole(Rectangle((0.5, 0.7),
                                                                           (0, 0.1))),)))
    with pytest.raises(ValueError, match="hole 0 .* overlaps hole 1"):
        SurfaceConfig(holes=(Hole(holes[0]), Hole(Rectangle((0.0, 0.2), (0.0, 0.2)))))
    hazard = world_config("planar", surface=PLANAR_HAZARD_SURFACE)
    zone = hazard.surface.zones[0].region
    assert zone.contains_rectangle(hazard.surface.holes[0].region)
