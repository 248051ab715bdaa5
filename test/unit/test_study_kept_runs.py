"""experiments.kept_runs: which runs of an earlier study.json a new study keeps, and the record
of where they were made (the study's markdown names them, its JSON says ``kept_from``)."""
from push_planner.runs.experiments import kept_runs

PAIRS = {"0": [[[-0.3, 0.0, 0.0], [0.3, 0.0, 0.0]]]}


def earlier(**over):
    old = {"pairs": PAIRS, "budget": 60, "holes": [], "model": "models/m.pt",
           "provenance": {"commit": "80bf12a", "dirty": False, "command": "study --planners a b",
                          "machine": {"cores": 2}},
           "runs": {"gamma0": [{"pair": 0}], "alg2": [{"pair": 0, "x": 1}]}}
    old.update(over)
    return old


def test_keeps_the_planners_not_run_again_with_where_they_were_made():
    runs, kept = kept_runs(earlier(), PAIRS, 60, [], "models/m.pt", ["alg2", "alg2_footprint"])
    assert runs == {"gamma0": [{"pair": 0}]}
    assert kept == {"gamma0": {"commit": "80bf12a", "dirty": False,
                               "command": "study --planners a b"}}


def test_a_run_kept_twice_keeps_its_origin():
    old = earlier(kept_from={"gamma0": {"commit": "c657e7d", "dirty": False, "command": "x"}})
    _, kept = kept_runs(old, PAIRS, 60, [], "models/m.pt", ["alg2"])
    assert kept["gamma0"]["commit"] == "c657e7d"


def test_nothing_kept_from_other_episodes_or_another_model_or_no_file():
    for changed in ({"pairs": {"1": PAIRS["0"]}}, {"budget": 40}, {"holes": [[0, 1, 0, 1]]},
                    {"model": "models/other.pt"}):
        assert kept_runs(earlier(**changed), PAIRS, 60, [], "models/m.pt", ["alg2"]) == ({}, {})
    assert kept_runs(None, PAIRS, 60, [], "models/m.pt", ["alg2"]) == ({}, {})


def test_nothing_kept_from_another_study_world():
    """The unmapped hazard world tells the planner no hole, as the plain planar world does: the
    same holes list, so the study world tells them apart (an old file without one: planar)."""
    old = earlier(study_world="planar")
    assert kept_runs(old, PAIRS, 60, [], "models/m.pt", ["alg2"], "hazard_unmapped") == ({}, {})
    assert kept_runs(earlier(), PAIRS, 60, [], "models/m.pt", ["alg2"], "hazard_unmapped") \
        == ({}, {})
    runs, _ = kept_runs(earlier(study_world="hazard_unmapped"), PAIRS, 60, [], "models/m.pt",
                        ["alg2"], "hazard_unmapped")
    assert runs == {"gamma0": [{"pair": 0}]}


def test_the_unmapped_hazard_world_has_the_hole_in_the_sim_and_none_on_the_planners_map():
    from push_common.world_config import PLANAR_HAZARD_HOLE
    from push_planner.runs.experiments import study_world
    _, sim, told = study_world("hazard")
    _, sim_unmapped, told_unmapped = study_world("hazard_unmapped")
    hole = [PLANAR_HAZARD_HOLE.x[0], PLANAR_HAZARD_HOLE.x[1], PLANAR_HAZARD_HOLE.y[0],
            PLANAR_HAZARD_HOLE.y[1]]
    assert sim == sim_unmapped and sim["holes"] == told == hole
    assert told_unmapped == []
    assert study_world("unseen")[1:] == ({}, [])
